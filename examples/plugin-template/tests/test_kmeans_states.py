"""The template plugin against the h4lo.testing contract and on its own terms."""

import json

import pytest

from h4lo.errors import H4loError
from h4lo.params import make_params
from h4lo.plugins import load_plugin
from h4lo.testing import check_states_plugin


def test_meets_the_states_contract(h4lo_session_with_poses, tmp_path):
    plugin = load_plugin("states", "kmeans")
    result = check_states_plugin(plugin, h4lo_session_with_poses, tmp_path, plugin.Params(k=8))
    states = json.loads(result.files["states.json"])["states"]
    assert len(states) == 8
    unlabelled = json.loads(result.files["states.json"])["unlabelled"]
    assert sum(s["n_samples"] for s in states) + unlabelled == len(h4lo_session_with_poses.read_table("rss")["t"])
    assert unlabelled < 0.05 * len(h4lo_session_with_poses.read_table("rss")["t"])  # poses cover the walk


def test_rejects_too_few_states():
    plugin = load_plugin("states", "kmeans")
    with pytest.raises(H4loError, match="expected k >= 2"):
        make_params(plugin, {"k": "1"}, "--set states")


def test_labels_are_on_the_session_clock_in_the_building_frame_at_the_tag(h4lo_session_with_poses, tmp_path):
    """What h4lo.states.inputs does for every plugin: an RSS stream on the wearable's unknown clock,
    a session registered to a building frame, a tag worn away from the helmet."""
    import numpy as np

    from h4lo.frame import to_building
    from h4lo.geometry import interpolate_poses
    from h4lo.lever_arm import apply_lever_arm, tag_lever_arm
    from h4lo.tables import format_csv_table, read_csv_table

    s = h4lo_session_with_poses
    offset = s.manifest["clocks"]["wrist"]["offset_s"]
    rss = s.read_table("rss")
    (s.path / "streams" / "rss.csv").write_text(format_csv_table({**rss, "t": np.round(rss["t"] - offset, 6)}))
    streams = dict(s.streams())
    streams["rss"] = {**streams["rss"], "clock": "wrist"}
    s.update_manifest(streams=streams, clocks={"wrist": {"offset_s": 0.0, "drift_ppm": 0.0, "known": False}},
                      frame={"x": 10.0, "y": -5.0, "yaw_deg": 90.0, "reference": "Building 7"})
    plugin = load_plugin("states", "kmeans")
    result = check_states_plugin(plugin, s, tmp_path, plugin.Params(k=8, lever_x=0.3, lever_y=-0.25))
    assert json.loads(result.files["states.json"])["frame"] == "Building 7"
    labels = read_csv_table(tmp_path / "states" / "labels.csv", strings=("ap", "tag"))
    np.testing.assert_allclose(labels["t"], rss["t"], atol=0.05)  # the wearable's clock recovered
    truth = s.read_trajectory("ground_truth")
    at, valid = interpolate_poses(truth.t, truth.poses, rss["t"], 1.0)
    lever = tag_lever_arm(s, 0.3, -0.25)  # the wrist, forward and to the right of the helmet
    expected = apply_lever_arm(to_building(s, at[valid]), lever)
    placed = np.column_stack([labels["x"], labels["y"]])[valid]
    assert np.nanmedian(np.linalg.norm(placed - expected, axis=1)) < 0.05

"""What the workbench's session page is sent: everything in the building frame, strict JSON (no NaN),
the parts fetched on demand (loops, localisation, streams) apart from what the map draws first."""
import json

import numpy as np
import pytest

from h4lo.evaluate.checkpoints import add_checkpoint
from h4lo.frame import set_frame
from h4lo.geometry import transform_points
from h4lo.pipeline import run_pipeline
from h4lo.serve.views import coverage, localisation_view, loops_view, session_view, state_detail, streams_health
from h4lo.session import Session
from h4lo.stage import StageResult, no_progress
from h4lo.tables import format_csv_table
from tests.slam.test_loops import with_graph

FRAME = np.array([3.0, -2.0, np.radians(40.0)])


def strict(doc) -> dict:
    """The document as the server sends it (Starlette refuses NaN)."""
    return json.loads(json.dumps(doc, allow_nan=False))


@pytest.fixture
def labelled(h4lo_session_with_poses):
    s = h4lo_session_with_poses
    set_frame(s, FRAME, "house", "transform")
    run_pipeline(Session.open(s.path), {"poses": "reference"}, {}, {}, None, lambda _: no_progress, ("poses", "states"))
    return Session.open(s.path)


def test_the_first_view_is_in_the_building_frame_and_leaves_the_lazy_parts_out(labelled):
    view = strict(session_view(labelled))
    truth = labelled.poses()
    placed = transform_points(FRAME, truth.xy)
    drawn = np.column_stack([view["path"]["x"], view["path"]["y"]])
    assert np.abs(drawn - placed[np.searchsorted(truth.t, view["path"]["t"])]).max() < 2e-3
    centres = np.array([[s["x"], s["y"]] for s in view["states"]["states"]])
    assert np.min(np.abs(centres[:, None, :] - placed[None, ::5, :]).max(axis=2), axis=1).max() < 0.6
    assert view["has_graph"] is False and view["localisation_stage"] is None
    assert not {"loops", "localisation", "checkpoints", "streams"} & set(view)


def test_the_localisation_view_keeps_only_placed_estimates_and_scores_checkpoints(labelled):
    t = np.arange(0.0, 20.0, 0.5)
    x = np.where(np.arange(len(t)) % 4 == 0, np.nan, t)  # unexplained samples have no position
    est = {"t": t, "x": x, "y": np.zeros(len(t)), "floor": np.zeros(len(t)), "state": np.zeros(len(t)),
           "p": np.where(np.isnan(x), 0.0, 0.8)}
    labelled.write_derived("localisation", StageResult({"estimates.csv": format_csv_table(est)}), {"plugin": "test"})
    add_checkpoint(labelled.path / "checkpoints.csv", 5.5, 5.5, 2.0, 0)
    view = strict(localisation_view(labelled))
    loc = view["localisation"]
    assert loc["stage"] == "localisation" and len(loc["t"]) == int(np.isfinite(x).sum())
    assert set(loc["p"]) == {0.8}
    assert view["checkpoints"]["checkpoints"][0]["error"] == pytest.approx(2.0)
    assert session_view(labelled)["localisation_stage"] == "localisation"


def test_loop_ends_are_in_the_building_frame(h4lo_session):
    s = with_graph(h4lo_session)
    set_frame(s, FRAME, "house", "transform")
    view = strict(loops_view(Session.open(s.path)))
    ends = np.array([[lp["x_from"], lp["y_from"], lp["x_to"], lp["y_to"]] for lp in view["loops"]])
    np.testing.assert_allclose(ends[:, :2], transform_points(FRAME, np.array([[0.0, 0.0], [1.0, 0.0]])), atol=1e-9)
    np.testing.assert_allclose(ends[:, 2:], transform_points(FRAME, np.array([[4.0, 0.0], [5.0, 0.0]])), atol=1e-9)
    assert view["rejected"] == []


def test_streams_health_counts_what_the_streams_hold(labelled):
    rows = {r["name"]: r for r in strict(streams_health(labelled))}
    assert rows["rss"]["n"] == len(labelled.read_table("rss")["t"])
    assert rows["lidar"]["n"] == len(labelled.read_scans())
    assert rows["ground_truth"]["reference"] is True


def test_a_state_and_the_coverage_come_from_the_labels(labelled):
    labels = np.genfromtxt(labelled.derived_dir("states") / "labels.csv", delimiter=",", names=True, dtype=None,
                           encoding="utf-8")
    busiest = int(np.bincount(labels["state"][labels["state"] >= 0]).argmax())
    detail = strict(state_detail(labelled, busiest))
    assert detail["n_samples"] == int(np.sum(labels["state"] == busiest))
    ap = detail["per_ap"][0]["ap"]
    mine = labels["rssi"][(labels["state"] == busiest) & (labels["ap"] == ap)]
    assert detail["per_ap"][0]["mean"] == pytest.approx(mine.mean(), abs=0.01)
    cov = strict(coverage(labelled, ap))
    assert sum(c["n"] for c in cov["cells"]) == int(np.sum((labels["ap"] == ap) & np.isfinite(labels["x"])))

"""Clock models, SE(2) interpolation with a maximum gap, lever arm, clock-offset recovery."""
import numpy as np
import pytest

from h4lo.clocks import ClockModel, estimate_clock_offset
from h4lo.geometry import interpolate_poses
from h4lo.lever_arm import apply_lever_arm
from h4lo.errors import H4loError


def test_clock_fit_recovers_offset_and_drift():
    rng = np.random.default_rng(0)
    t_dev = np.sort(rng.uniform(0, 3600, 200))
    truth = ClockModel(offset_s=12.345, drift_ppm=-37.0)
    fitted = ClockModel.fit(t_dev, truth.to_session(t_dev) + rng.normal(0, 1e-4, 200))
    assert abs(fitted.offset_s - 12.345) < 1e-3 and abs(fitted.drift_ppm + 37.0) < 0.5
    np.testing.assert_allclose(truth.to_device(truth.to_session(t_dev)), t_dev)
    manifest = {"clocks": {"wrist": {"offset_s": 2.0, "drift_ppm": 0.0, "known": False}}}
    assert ClockModel.from_manifest(manifest, "wrist").to_session(np.array([1.0]))[0] == 3.0
    with pytest.raises(H4loError, match="not defined"):
        ClockModel.from_manifest(manifest, "phone")


def test_interpolation_along_shortest_yaw_arc_and_max_gap():
    t = np.array([0.0, 1.0, 2.0, 10.0])
    poses = np.array([[0, 0, np.deg2rad(170)], [1, 0, np.deg2rad(-170)], [1, 1, 0], [5, 1, 0]])
    at, ok = interpolate_poses(t, poses, np.array([0.5, 1.5, 5.0, -1.0, 10.0]), max_gap=1.0)
    assert ok.tolist() == [True, True, False, False, True]
    np.testing.assert_allclose(at[0], [0.5, 0, np.pi], atol=1e-12)  # through 180°, not through 0°
    np.testing.assert_allclose(at[1, :2], [1, 0.5])
    assert np.isnan(at[2]).all()


def test_lever_arm_rotates_with_the_pose():
    xy = apply_lever_arm(np.array([[1.0, 2.0, np.pi / 2]]), (-0.14, 0.01))
    np.testing.assert_allclose(xy, [[1.0 - 0.01, 2.0 - 0.14]], atol=1e-12)


def test_wrist_clock_offset_recovered_from_simulated_streams(h4lo_session):
    imu = h4lo_session.read_table("imu")
    wrist = h4lo_session.read_table("wrist_acc")
    true_offset = h4lo_session.manifest["clocks"]["wrist"]["offset_s"]
    est = estimate_clock_offset(imu["t"], np.column_stack([imu["ax"], imu["ay"], imu["az"]]),
                                wrist["t"], np.column_stack([wrist["ax"], wrist["ay"], wrist["az"]]),
                                max_offset_s=8.0)
    assert abs(est.offset_s - true_offset) < 0.05
    assert est.confidence > 0.3 and est.correlation > 0.8


def test_offset_confidence_is_low_for_unrelated_streams():
    rng = np.random.default_rng(3)
    t = np.arange(0, 60, 0.01)
    a = np.column_stack([np.zeros_like(t), np.zeros_like(t), 9.81 + rng.normal(0, 1, t.size)])
    b = np.column_stack([np.zeros_like(t), np.zeros_like(t), 9.81 + rng.normal(0, 1, t.size)])
    assert estimate_clock_offset(t, a, t, b, max_offset_s=10.0).confidence < 0.2


def test_states_stage_estimates_an_unknown_wearable_clock(h4lo_session_with_poses):
    import json

    from h4lo.states.buffer import BufferStates
    from h4lo.tables import format_csv_table

    s = h4lo_session_with_poses
    true_offset = s.manifest["clocks"]["wrist"]["offset_s"]
    rss = s.read_table("rss")
    on_wrist = {**rss, "t": np.round(rss["t"] - true_offset, 6)}  # what the wearable would log
    (s.path / "streams" / "rss.csv").write_text(format_csv_table(on_wrist))
    streams = dict(s.streams())
    streams["rss"] = {**streams["rss"], "clock": "wrist"}
    s.update_manifest(streams=streams, clocks={"wrist": {"offset_s": 0.0, "drift_ppm": 0.0, "known": False}})
    res = BufferStates().run(s, BufferStates.Params())
    clock = json.loads(res.files["states.json"])["rss_clock"]
    assert clock["method"] == "motion-energy cross-correlation"
    assert abs(clock["estimated_offset_s"] - true_offset) < 0.05 and clock["confidence"] > 0.3
    labelled_t = np.array([float(line.split(",")[0]) for line in res.files["labels.csv"].splitlines()[1:]])
    np.testing.assert_allclose(labelled_t, rss["t"], atol=0.05)

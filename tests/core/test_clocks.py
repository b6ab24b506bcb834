"""Clock models and a wearable's clock offset recovered from accelerometer motion energy."""
import numpy as np
import pytest

from h4lo.clocks import ClockModel, estimate_clock_offset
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

"""KISS-ICP odometry on simulated helmet walks with known truth."""

from __future__ import annotations

import numpy as np
import pytest

from h4lo.geometry import compose, relative
from h4lo.simulate import simulate_walk

from h4lo_kiss_icp import priors
from h4lo_kiss_icp.odometry import matrix_to_se2, point_times, run_odometry, scale_motion, se2_to_matrix
from h4lo_kiss_icp.params import Params


@pytest.fixture(scope="module")
def walk():
    """A one-minute simulated walk: scans with point_dt, BNO055 quaternions and the truth."""
    sim = simulate_walk(seed=3, minutes=1.0)
    scans = sim.scans
    truth = priors.poses_at(scans.t, sim.truth.t, sim.truth.poses)
    yaw = priors.imu_yaw(sim.imu, scans.t, "imu")
    return scans, truth, yaw


def position_errors(truth: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Distance of each estimated pose from the truth, the estimate anchored at the first true pose."""
    est = compose(truth[0], poses)
    return np.hypot(est[:, 0] - truth[:, 0], est[:, 1] - truth[:, 1])


def test_tracks_truth_with_imu_yaw(walk):
    scans, truth, yaw = walk
    odo = run_odometry(scans.t, scans.offsets, scans.angle, scans.range, scans.point_dt, Params(), yaw=yaw)
    err = position_errors(truth, odo.poses)
    walked = np.sum(np.hypot(*np.diff(truth[:, :2], axis=0).T))
    assert walked > 20
    assert odo.registered.all()
    assert err.mean() < 0.08 and err.max() < 0.2, (err.mean(), err.max())
    yaw_err = np.abs(relative(compose(truth[0], odo.poses), truth)[:, 2])
    assert np.degrees(yaw_err.max()) < 5


def test_point_times_from_revolution_match_recorded_times(walk):
    """Without point_dt, each point's time comes from its place in the revolution."""
    scans, truth, yaw = walk
    derived = point_times(scans.t, scans.offsets, scans.angle, None, 0.0)
    recorded = scans.point_dt.astype(float)
    inner = np.arange(scans.offsets[-2])  # the last scan's duration is only estimated
    assert np.median(np.abs(derived[inner] - recorded[inner])) < 0.005
    odo = run_odometry(scans.t, scans.offsets, scans.angle, scans.range, None, Params(), yaw=yaw)
    assert position_errors(truth, odo.poses).mean() < 0.08


def test_deskew_matters_on_a_spinning_lidar(walk):
    scans, truth, yaw = walk
    on = run_odometry(scans.t, scans.offsets, scans.angle, scans.range, scans.point_dt, Params(), yaw=yaw)
    off = run_odometry(scans.t, scans.offsets, scans.angle, scans.range, scans.point_dt, Params(deskew=False), yaw=yaw)
    assert position_errors(truth, on.poses).mean() * 3 < position_errors(truth, off.poses).mean()


def test_odometry_prior_replaces_constant_velocity(walk):
    """A wheel-odometry prior equal to the truth keeps the estimate on the truth."""
    scans, truth, _ = walk
    odo = run_odometry(scans.t, scans.offsets, scans.angle, scans.range, scans.point_dt, Params(), prior=truth)
    assert position_errors(truth, odo.poses).mean() < 0.08


def test_second_guess_escapes_a_prior_that_slips_in_turns(walk):
    """A wheel odometry that turns three times too far (MIT CSAIL's slips by 15-40 degrees in a
    scan) drags KISS-ICP into wrong minima; registering from the constant-velocity guess as well,
    and keeping the better fit, cuts the error severalfold."""
    scans, truth, _ = walk
    steps = relative(truth[:-1], truth[1:])
    turning = np.abs(steps[:, 2]) > np.radians(2)
    steps[turning, 2] *= 3.0
    slipping = [truth[0]]
    for step in steps:
        slipping.append(compose(slipping[-1], step))
    errors = {}
    for degrees in (0.0, 3.0):
        odo = run_odometry(scans.t, scans.offsets, scans.angle, scans.range, scans.point_dt,
                           Params(second_guess_deg=degrees), prior=np.array(slipping))
        errors[degrees] = position_errors(truth, odo.poses).mean()
    assert turning.sum() > 100
    assert errors[3.0] * 3 < errors[0.0], errors


def test_progress_is_monotone_and_complete(walk):
    scans, _, yaw = walk
    n = 40
    calls = []
    m = scans.offsets[n]
    run_odometry(scans.t[:n], scans.offsets[: n + 1], scans.angle[:m], scans.range[:m], None, Params(), yaw=yaw[:n],
                 progress=lambda done, total: calls.append((done, total)))
    assert calls[-1] == (n, n) and [d for d, _ in calls] == sorted(d for d, _ in calls)


def test_empty_scans_keep_the_prediction():
    """Scans without returns are carried by the motion model, not registered."""
    t = np.arange(5) * 0.1
    offsets = np.zeros(6, dtype=np.int64)
    odo = run_odometry(t, offsets, np.zeros(0), np.zeros(0), None, Params())
    assert not odo.registered.any() and np.allclose(odo.poses, 0)


@pytest.mark.parametrize("delta", [(0.3, -0.1, 0.4), (0.2, 0.0, 0.0), (-0.05, 0.2, -1.2)])
def test_scaled_motion_composes_back(delta):
    delta = np.array(delta)
    half = scale_motion(delta, 0.5)
    assert np.allclose(compose(half, half), delta)
    assert np.allclose(scale_motion(delta, 1.0), delta)
    assert np.allclose(matrix_to_se2(se2_to_matrix(delta)), delta)


def test_partial_scans_without_timing_are_not_deskewed():
    """A 180-degree scanner (SICK) without point_dt: no timing is invented unless scan_duration is set."""
    t = np.arange(3) * 0.2
    offsets = np.arange(4) * 181
    angle = np.tile(np.radians(np.linspace(-90, 90, 181)), 3)
    assert point_times(t, offsets, angle, None, 0.0) is None
    times = point_times(t, offsets, angle, None, 0.013)
    assert times[0] == 0 and np.isclose(times[180], 180 / 181 * 0.013) and times[181] == 0

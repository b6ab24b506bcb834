"""A correlative match far from the odometry is weighed against the odometry's prior: the scan's
evidence counts only points on cells observed under both poses, with the standard error of
correlated points, and is set against the Mahalanobis penalty of the farther motion."""

import numpy as np

from h4lo.geometry import compose, transform_points
from h4lo.slam.evidence import effective_size, match_evidence
from h4lo.slam.grid import ProbabilityGrid
from h4lo.slam.local import _posterior_gain
from tests.slam.conftest import scan_at


def test_correlated_values_count_as_fewer():
    rng = np.random.default_rng(3)
    white = rng.normal(size=2000)
    blocks = np.repeat(rng.normal(size=200), 10)  # every value ten times in a row
    assert 1500 < effective_size(white) < 2600
    assert 10 < effective_size(blocks) < 400


def _mapped(room, pose, keep=lambda pts: np.ones(len(pts), bool)):
    grid = ProbabilityGrid(0.05, unknown=0.5)
    rng = np.random.default_rng(0)
    for _ in range(5):
        pts = scan_at(room, pose, noise=0.01, rng=rng)
        grid.insert(pose[:2], transform_points(pose, pts[keep(pts)]), 2.0)
    return grid


def test_the_scan_favours_the_pose_it_was_seen_from(room):
    pose = np.array([5.0, 4.0, 0.3])
    grid = _mapped(room, pose)
    pts = scan_at(room, pose, noise=0.01, rng=np.random.default_rng(1))
    off = compose(pose, np.array([0.15, -0.1, 0.05]))
    assert match_evidence(grid, pts, off, pose) > 2.0
    assert match_evidence(grid, pts, pose, off) < -2.0
    assert abs(match_evidence(grid, pts, pose, pose)) == 0.0


def test_points_on_never_observed_cells_are_no_evidence(room):
    pose = np.array([5.0, 4.0, 0.0])
    grid = _mapped(room, pose, keep=lambda pts: pts[:, 0] > 0)  # only the half ahead was seen
    pts = scan_at(room, pose)
    behind = pts[pts[:, 0] < -1.0]  # their cells were never observed from either pose
    assert match_evidence(grid, behind, pose, compose(pose, np.array([0.0, 0.0, 0.5]))) == 0.0


def test_a_far_match_needs_more_evidence_the_less_the_odometry_s_noise_allows(room):
    truth = np.array([[4.0, 4.0, 0.0], [4.0, 4.0, 0.6]])  # a turn on the spot
    grid = _mapped(room, truth[0])
    pts = scan_at(room, truth[1], noise=0.01, rng=np.random.default_rng(2))
    near = compose(truth[1], np.array([0.0, 0.0, np.radians(4.0)]))  # where the odometry put it
    odometry = np.array([truth[0], near])
    assert match_evidence(grid, pts, near, truth[1]) > 0  # the search's pose fits better
    for odometry_arg, imu in ((odometry, None), (None, np.array([0.0, near[2]]))):  # odometry, or the IMU's yaw
        loose = _posterior_gain(1, 0, grid, pts, near, truth[1], truth, odometry_arg, imu, (0.03, np.radians(10.0)))
        tight = _posterior_gain(1, 0, grid, pts, near, truth[1], truth, odometry_arg, imu, (0.03, np.radians(1.0)))
        assert loose > 0 > tight, (loose, tight)  # 0.4 or 4 standard deviations of the turn off

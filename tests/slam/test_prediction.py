"""Which prediction the front end keeps: by score alone (the default, ``local.guess_margin`` 0:
MIT CSAIL's odometry stalls and then jumps), or the odometry's unless the constant-velocity guess
matches clearly better."""

import numpy as np

from h4lo.slam.local import LocalParams, fuse_with_odometry, match_information, run_local_slam
from h4lo.slam.submaps import SubmapParams

from tests.slam.conftest import boxes, scan_at


def _corridor_walk():
    """A robot that stands for 4 s in a long corridor (seen 4 m far), then drives 0.3 m per scan;
    the odometry is exact. Along the corridor the scans cannot tell where the robot is."""
    walls = boxes((-50, 0, 50, 2))
    x = np.r_[np.zeros(8), 0.3 * np.arange(1, 23)]
    truth = np.column_stack([x, np.ones(len(x)), np.zeros(len(x))])
    return 0.5 * np.arange(len(x)), [scan_at(walls, p, max_range=4.0) for p in truth], truth


def test_with_a_margin_the_odometry_s_guess_holds_where_the_scans_cannot_tell():
    t, scans, truth = _corridor_walk()
    local = run_local_slam(t, scans, LocalParams(guess_margin=0.1), SubmapParams(), truth.copy())
    assert abs(local.poses[-1, 0] - truth[-1, 0]) < 0.05


def test_by_score_alone_standing_still_wins_in_the_corridor():
    """The guess of the robot standing still keeps its points in cells the submap saw, so it
    scores better than moving on into unseen cells: chosen by score alone, the track stalls."""
    t, scans, truth = _corridor_walk()
    local = run_local_slam(t, scans, LocalParams(), SubmapParams(), truth.copy())
    assert abs(local.poses[-1, 0]) < 0.05


def test_commanded_odometry_is_the_only_guess():
    """Odometry that integrates the robot's commands does not stall: the constant-velocity guess
    (which catches stalls) is not tried, so the robot that starts to drive is followed."""
    t, scans, truth = _corridor_walk()
    local = run_local_slam(t, scans, LocalParams(), SubmapParams(), truth.copy(), commanded=True)
    assert abs(local.poses[-1, 0] - truth[-1, 0]) < 0.05


def test_fused_with_the_odometry_the_track_follows_it_along_the_corridor():
    """Weighed by its information, the match says nothing along the corridor: the pose kept there
    is the odometry's, while across it (where the walls constrain it) it stays the match's."""
    t, scans, truth = _corridor_walk()
    local = run_local_slam(t, scans, LocalParams(fuse_odometry=True), SubmapParams(), truth.copy())
    assert abs(local.poses[-1, 0] - truth[-1, 0]) < 0.05
    assert np.abs(local.poses[:, 1]).max() < 0.05  # the first scan's pose is the origin


def test_a_match_the_odometry_contradicts_beyond_both_noises_is_kept():
    """A room's walls fix the pose in every direction: within the noises the odometry moves it a
    little, a stalled odometry (0.3 m behind, ten times its noise) not at all."""
    points = scan_at(boxes((-4, -3, 5, 4)), np.zeros(3))
    matched = np.array([0.3, 0.0, 0.0])
    information = match_information(points, matched, 0.05)
    assert np.all(np.linalg.eigvalsh(information) > 1e3)
    near, agreed = fuse_with_odometry(matched, np.array([0.28, 0.0, 0.0]), information, (0.03, 0.02))
    assert agreed and 0.28 < near[0] < 0.3
    kept, agreed = fuse_with_odometry(matched, np.zeros(3), information, (0.03, 0.02))
    assert not agreed and np.array_equal(kept, matched)


def test_a_corridor_s_match_knows_nothing_along_it():
    points = scan_at(boxes((-50, 0, 50, 2)), np.array([0.0, 1.0, 0.0]), max_range=4.0)
    information = match_information(points, np.zeros(3), 0.05)
    assert information[0, 0] < 1e-6 * information[1, 1]

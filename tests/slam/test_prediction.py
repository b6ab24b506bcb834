"""Which prediction the front end keeps: by score alone (the default, ``local.guess_margin`` 0:
MIT CSAIL's odometry stalls and then jumps), or the odometry's unless the constant-velocity guess
matches clearly better."""

import numpy as np

from h4lo.slam.local import LocalParams, run_local_slam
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

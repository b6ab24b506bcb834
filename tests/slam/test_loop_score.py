"""Loop search's score over the cells a submap observed: a long-range scan at the right pose is
not held against the space the submap never saw, a scan off the submap's part is refused, and
neighbouring submaps merge into one search map. A wide-search loop is checked by the scan after
it and by how well its match pins the position down (a featureless corridor does not)."""

import numpy as np

from h4lo.geometry import relative, transform_points
from h4lo.slam.backend import BackendParams, _follow_up, _isotropy, _LoopMap, _match_loop, _Tentative, consistent
from h4lo.slam.grid import adaptive_voxel_filter
from h4lo.slam.submaps import SubmapBuilder
from h4lo.slam.uncertainty import Uncertainty
from tests.slam.conftest import boxes, scan_at

# a 30 x 8 m hall with pillars and cupboards: the submaps see only its left end (4 m scans)
HALL = np.vstack([boxes((0, 0, 30, 8), (3, 3, 3.5, 3.5), (6, 5, 7, 5.4), (9, 1, 9.6, 1.8), (14, 6, 15, 8),
                        (18, 2, 18.5, 2.5), (22, 0, 23, 1.2), (26, 4, 26.6, 4.6))])


# a 40 x 2 m corridor with nothing along its walls
CORRIDOR = boxes((0, 0, 40, 2))


def _submaps(xs: list[np.ndarray], walls: np.ndarray = HALL, y: float = 4.0) -> list:
    """Finished submaps of short-range scans along each list of x positions (at ``y``)."""
    builder = SubmapBuilder(0.05, 1000)
    subs = []
    for part in xs:
        for k, x in enumerate(part):
            pose = np.array([x, y, 0.0])
            builder.insert(k, pose, transform_points(pose, scan_at(walls, pose, max_range=4.0)))
        subs += builder.finish_all()
    return subs


def test_a_long_scan_at_the_right_pose_scores_on_the_observed_cells_only():
    sub = _submaps([np.linspace(1.0, 8.0, 15)])[0]
    truth = np.array([4.0, 3.0, 0.2])
    scan = scan_at(HALL, truth, max_range=6.0)  # sees farther than the submap's scans did
    pts = adaptive_voxel_filter(scan, 0.1, 150)
    guess = truth + np.array([1.0, -0.6, np.radians(5)])
    known = BackendParams(loop_score_known=True, loop_min_known=0.3)
    known_map = _LoopMap.build([sub], 7, known)
    score, fraction = known_map.score(transform_points(truth, scan))
    assert score >= known.loop_min_score and fraction < 0.8
    old = BackendParams(loop_score_known=False)
    assert _LoopMap.build([sub], 7, old).score(transform_points(truth, scan))[0] < old.loop_min_score
    assert _match_loop(_LoopMap.build([sub], 7, old), pts, scan, guess, 4.0, old, np.radians(30)) is None
    found = _match_loop(known_map, pts, scan, guess, 4.0, known, np.radians(30))
    assert found is not None
    assert np.hypot(*(found[0][:2] - truth[:2])) < 0.1 and abs(found[0][2] - truth[2]) < np.radians(1)
    # too little of the scan on what the submap saw: refused, however well that part fits
    strict = BackendParams(loop_score_known=True, loop_min_known=0.95)
    assert _match_loop(_LoopMap.build([sub], 7, strict), pts, scan, guess, 4.0, strict, np.radians(30)) is None


def test_a_scan_beyond_the_submap_is_refused():
    sub = _submaps([np.linspace(1.0, 8.0, 15)])[0]
    far = np.array([25.0, 3.0, 0.0])  # the hall's right end, never seen by the submap
    scan = scan_at(HALL, far, max_range=4.0)
    params = BackendParams(loop_score_known=True)
    found = _match_loop(_LoopMap.build([sub], 7, params), adaptive_voxel_filter(scan, 0.1, 150), scan,
                        np.array([9.0, 4.0, 0.0]), 4.0, params, np.radians(30))
    assert found is None


def test_neighbouring_submaps_merge_into_one_search_map():
    left, right = _submaps([np.linspace(1.0, 8.0, 15), np.linspace(8.0, 15.0, 15)])
    scan = transform_points(np.array([8.0, 4.0, 0.0]), scan_at(HALL, np.array([8.0, 4.0, 0.0]), max_range=8.0))
    params = BackendParams(loop_score_known=True)
    fractions = [_LoopMap.build(group, 7, params).score(scan)[1] for group in ([left], [right], [left, right])]
    assert fractions[2] > max(fractions[:2]) + 0.05
    merged = _LoopMap.build([left, right], 7, params)
    assert merged.known.sum() > max(left.known.sum(), right.known.sum())


def test_a_wide_loop_is_confirmed_by_the_next_scan_only_where_it_puts_that_scan():
    """The revisit scan and the one 3 m further on: at the right pose the second scan's best match
    lies where the loop carries it; a loop slid 1 m puts it there 1 m off, and is refused."""
    xs = np.linspace(1.0, 8.0, 15)
    sub = _submaps([xs])[0]
    revisit, further = np.array([3.5, 4.2, 0.05]), np.array([6.5, 4.2, 0.05])
    poses = np.vstack([np.column_stack([xs, np.full(15, 4.0), np.zeros(15)]), revisit, further])
    scans = [scan_at(HALL, p, max_range=4.0) for p in poses]
    path = np.r_[0.0, np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))]
    params = BackendParams()
    loop_map = _LoopMap.build([sub], 7, params)
    unc = Uncertainty(poses, poses, params.drift_xy, np.radians(params.drift_yaw_deg), params.drift_turn,
                      np.zeros(0, int), np.zeros((0, 3)))
    for slide, agrees in ((0.0, True), (1.0, False)):
        pose = revisit + np.array([slide, 0.0, 0.0])
        loop = _Tentative(sub, 15, relative(poses[sub.anchor], pose), 0.8)
        follow = _follow_up(loop, pose, loop_map, poses, scans, path, np.zeros(0, int), params)
        assert follow is not None and follow.k == 16
        assert consistent(loop, follow, poses, poses, unc, params) is agrees


def test_a_match_in_a_featureless_corridor_does_not_pin_its_position_down():
    """Along a bare corridor the match cannot tell where it is (isotropy near 0, below
    ``wide_min_isotropy``), in the hall with pillars and cupboards it can."""
    params = BackendParams()
    for walls, y, xs, pinned in ((CORRIDOR, 1.0, np.linspace(5.0, 30.0, 50), False),
                                 (HALL, 4.0, np.linspace(1.0, 8.0, 15), True)):
        sub = _submaps([xs], walls, y)[0]
        loop_map = _LoopMap.build([sub], 7, params)
        truth = np.array([xs[len(xs) // 2], y, 0.1])
        scan = scan_at(walls, truth, max_range=4.0)
        found = _match_loop(loop_map, adaptive_voxel_filter(scan, 0.1, 150), scan, truth + np.array([3.0, 0.3, 0.05]),
                            6.0, params, np.radians(30))
        assert found is not None
        assert (_isotropy(loop_map, scan, found[0]) >= params.wide_min_isotropy) is pinned
        if pinned:
            assert np.hypot(*(found[0][:2] - truth[:2])) < 0.1

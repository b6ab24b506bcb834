"""Loop closure after a slip or after drift, on a real excerpt: MIT CSAIL scans 650–1050, where
the robot passes scan 712's place again at scans 1017–1023 (relations of the dataset, 300 s apart).

A slip is injected after scan 800 (the rest of the excerpt is moved by 4.9 m and turned by 8°, as
a front end that took a wrong turn would carry it on). Told the break and its uncertainty, the
back end re-attaches the segment by a wide search, a lone loop confirmed by the scan after it. A front end that drifts instead (a yaw bias on
every step) is re-attached by the uncertainty its path accumulates, with no break told. Wrong
loops among the candidates beyond the drift gate are refused by pairwise consistency.
"""

from pathlib import Path

import numpy as np
import pytest

from h4lo.evaluate.slam import relation_errors
from h4lo.geometry import Trajectory, compose, relative, transform_points
from h4lo.importers.carmen import CarmenImporter, CarmenParams
from h4lo.slam.backend import BackendParams, _Tentative, _verify, close_loops_and_optimise
from h4lo.slam.uncertainty import Uncertainty
from h4lo.slam.local import LocalParams, run_local_slam
from h4lo.slam.plugin import scan_points
from h4lo.slam.submaps import SubmapBuilder, SubmapParams

FIRST, LAST, BREAK = 650, 1050, 150  # the excerpt's scans and the slip (excerpt index)
SLIP = np.array([4.5, -2.0, np.radians(8.0)])


@pytest.fixture(scope="module")
def excerpt(datasets_dir: Path, tmp_path_factory):
    src = datasets_dir / "slam-2d"
    lines = (src / "mit-csail.clf").read_text().splitlines(keepends=True)
    header = [ln for ln in lines[:10] if ln.startswith("#")]
    body = [ln for ln in lines if ln.startswith("FLASER")][FIRST:LAST]
    clf = tmp_path_factory.mktemp("mit") / "excerpt.clf"
    clf.write_text("".join(header + body))
    session = CarmenImporter().import_session(clf, clf.parent / "s", CarmenParams())
    scans = session.read_scans("lidar")
    points = scan_points(scans, 0.1, 30.0)
    odometry = session.read_trajectory("odometry").poses
    local = run_local_slam(scans.t, points, LocalParams(slip_sigmas=0), SubmapParams(), odometry)
    rel = np.loadtxt(src / "mit-csail.relations")
    inside = (rel[:, 0] >= scans.t[0] - 1e-3) & (rel[:, 1] <= scans.t[-1] + 1e-3)
    revisit = rel[inside & (rel[:, 1] - rel[:, 0] > 60)]
    assert len(revisit) >= 3
    return scans.t, local.poses, points, revisit


def _slipped(poses: np.ndarray) -> np.ndarray:
    out = poses.copy()
    out[BREAK:] = compose(compose(poses[BREAK - 1], SLIP), relative(poses[BREAK - 1], poses[BREAK:]))
    return out


def _revisit_error(t, poses, revisit) -> float:
    return relation_errors(Trajectory(t, poses), revisit, 1e-3)["trans_mean"]


def test_a_revisit_after_a_slip_of_metres_closes(excerpt):
    t, poses, points, revisit = excerpt
    assert _revisit_error(t, poses, revisit) < 0.3  # the front end alone drifts a little
    slipped = _slipped(poses)
    assert _revisit_error(t, slipped, revisit) > 2.0
    sigma = np.array([[1.5, 1.5, np.radians(5.0)]])
    # no partner can confirm a loop (wide_agree 99): the lone wide-search loop within the break's
    # uncertainty enters because the scan 2 m further on matches where it puts it
    told = close_loops_and_optimise(t, slipped, points, BackendParams(wide_agree=99), breaks=[BREAK],
                                    break_sigma=sigma)
    assert told.stats["confirmed_loops"] >= 1 and told.stats["verified_loops"] == 0
    assert told.graph["segments"] == [0, BREAK]
    assert _revisit_error(t, told.poses, revisit) < 0.25


def test_a_revisit_after_metres_of_drift_closes_without_a_break(excerpt):
    """A yaw bias of 0.07° per scan puts the revisit 4.4 m off; the defaults close it, and with a
    usual window of only 1 m the uncertainty propagated along the path (no break told) opens the
    wider search that finds it, while a search bounded to a tenth of a sigma never does."""
    t, poses, points, revisit = excerpt
    steps = relative(poses[:-1], poses[1:])
    steps[:, 2] += np.radians(0.07)
    drifted = [poses[0]]
    for d in steps:
        drifted.append(compose(drifted[-1], d))
    drifted = np.array(drifted)
    assert _revisit_error(t, drifted, revisit) > 4.0
    assert _revisit_error(t, close_loops_and_optimise(t, drifted, points, BackendParams()).poses, revisit) < 0.25
    wide = close_loops_and_optimise(t, drifted, points, BackendParams(loop_linear_window=1.0))
    assert wide.stats["wide_searches"] >= 1 and wide.stats["wide_loops"] >= 1
    assert _revisit_error(t, wide.poses, revisit) < 0.25
    narrow = close_loops_and_optimise(t, drifted, points, BackendParams(loop_linear_window=1.0, search_sigmas=0.1))
    assert narrow.stats["wide_searches"] == 0 and _revisit_error(t, narrow.poses, revisit) > 1.0


def test_wide_search_loops_that_disagree_are_refused(excerpt):
    """Right loops of one revisit agree with each other once they are confirm_distance of path
    apart (two scans of one moment are one view, not two); loops slid 2 m along the corridor or
    turned 8° (a look-alike place) agree with none and never enter the graph."""
    t, poses, points, _ = excerpt
    builder = SubmapBuilder(0.05, 60)
    for k in range(0, 120):
        builder.insert(k, poses[k], transform_points(poses[k], points[k]))
    sub = builder.finish_all()[0]
    path = np.r_[0.0, np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))]
    est = poses.copy()
    params = BackendParams(wide_agree=2)
    unc = Uncertainty(poses, est, params.drift_xy, np.radians(params.drift_yaw_deg), params.drift_turn,
                      np.zeros(0, int), np.zeros((0, 3)))

    def loop(k: int, wrong: np.ndarray | None = None) -> _Tentative:
        z = relative(poses[sub.anchor], poses[k])
        return _Tentative(sub, k, z if wrong is None else compose(z, wrong), 0.7)

    pool: list[_Tentative] = []
    wrong = [loop(300, np.array([2.0, 0.0, 0.0])), loop(305, np.array([0.0, 0.0, np.radians(8.0)])),
             loop(310, np.array([-2.0, 0.3, 0.0]))]
    for cand in wrong:
        assert _verify(cand, pool, est, poses, path, unc, params) == []
    accepted = _verify(loop(315), pool, est, poses, path, unc, params)
    assert accepted == []  # a right loop alone waits for another
    near = int(np.searchsorted(path, path[315] + 0.5 * params.confirm_distance))
    assert near > 315 and _verify(loop(near), pool, est, poses, path, unc, params) == []  # the same view again
    far = int(np.searchsorted(path, path[315] + params.confirm_distance))
    accepted = _verify(loop(far), pool, est, poses, path, unc, params)
    assert sorted(c.k for c in accepted) == [315, far]
    assert all(c.k in (300, 305, 310, near) for c in pool)


def test_a_revisit_seeing_far_beyond_its_submaps_closes_only_with_a_partner(excerpt):
    """Submaps built from the scans cut to 4 m (what they observed is a strip along the path) and
    revisit scans of up to 30 m: the right match has less of its scan on observed cells than
    ``loop_min_known``. Kept as weak evidence (``wide_min_known``) it enters the graph once the
    scan 2 m further on agrees and a second weak match agrees with it, never alone (no partner
    possible: ``wide_agree`` 99); held to ``loop_min_known`` the revisit is never closed."""
    t, poses, points, revisit = excerpt
    slipped = _slipped(poses)
    short = [p[np.hypot(p[:, 0], p[:, 1]) <= 4.0] for p in points]
    builder = SubmapBuilder(0.05, 60)
    for k, (pose, pts) in enumerate(zip(slipped, short)):
        if k == BREAK:
            builder.restart()
        builder.insert(k, pose, transform_points(pose, pts))
    builder.finish_all()
    sigma = np.array([[1.5, 1.5, np.radians(5.0)]])

    def run(**kw):
        return close_loops_and_optimise(t, slipped, points, BackendParams(**kw), submaps=builder.submaps,
                                        breaks=[BREAK], break_sigma=sigma)

    weak = run()
    assert weak.stats["weak_loops"] >= 2 and weak.stats["verified_loops"] >= 2
    assert _revisit_error(t, weak.poses, revisit) < 0.25
    alone = run(wide_agree=99)
    assert alone.stats["weak_loops"] >= 1 and alone.stats["wide_loops"] == 0
    assert _revisit_error(t, alone.poses, revisit) > 1.0
    strict = run(wide_min_known=BackendParams().loop_min_known)
    assert strict.stats["weak_loops"] == 0 and strict.stats["wide_loops"] == 0
    assert _revisit_error(t, strict.poses, revisit) > 1.0

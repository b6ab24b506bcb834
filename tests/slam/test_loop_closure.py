"""Loop closure on a simulated corridor loop: drifted front-end poses are pulled back onto the truth."""

import numpy as np
import pytest

from h4lo.geometry import fit_se2
from h4lo.geometry import compose, relative
from h4lo.slam.backend import BackendParams, _drift_path, _Edges, close_loops_and_optimise
from h4lo.slam.submaps import SubmapBuilder, SubmapParams
from tests.slam.conftest import scan_at


def _ate(est, truth):
    T = fit_se2(est[:, :2], truth[:, :2])
    c, s = np.cos(T[2]), np.sin(T[2])
    xy = est[:, :2] @ np.array([[c, s], [-s, c]]) + T[:2]
    return float(np.sqrt(np.mean(np.sum((xy - truth[:, :2]) ** 2, axis=1))))


def _drifted_corridor(corridor_loop):
    """Times, front-end poses with a yaw bias of 0.08 deg per step, scans and truth of the loop."""
    walls, truth = corridor_loop
    rng = np.random.default_rng(5)
    scans = [scan_at(walls, p, noise=0.01, rng=rng) for p in truth]
    steps = relative(truth[:-1], truth[1:])
    steps[:, 2] += np.radians(0.08)
    drifted = [truth[0]]
    for d in steps:
        drifted.append(compose(drifted[-1], d))
    return np.arange(len(truth)) * 0.5, np.array(drifted), scans, truth


@pytest.mark.parametrize("kiss_gates", [False, True], ids=["grid-gates", "kiss-icp-gates"])
def test_loop_closure_removes_the_drift_of_a_loop(corridor_loop, kiss_gates):
    """Also with kiss-icp's gates: the drift measured through kept loops, the search window only
    as wide as that drift allows."""
    t, drifted, scans, truth = _drifted_corridor(corridor_loop)
    end_gap = np.hypot(*(drifted[-1, :2] - truth[-1, :2]))
    assert end_gap > 1.0  # the front end ends far from where it started
    params = BackendParams(loop_every=3, loop_max_distance=15.0,
                           drift_through_loops=kiss_gates, window_from_drift=kiss_gates)
    result = close_loops_and_optimise(t, drifted, scans, params, submap_params=SubmapParams(scans=20))
    assert result.graph["loop_closures"] >= 3
    assert _ate(result.poses, truth) < 0.2 * _ate(drifted, truth)
    assert _ate(result.poses, truth) < 0.1
    kinds = {e["kind"] for e in result.graph["edges"]}
    assert {"odometry", "loop"} <= kinds <= {"odometry", "loop", "pruned_loop"}
    assert len(result.graph["nodes"]) == len(truth)
    occ = result.occupancy
    assert occ.known.any() and (occ.probability[occ.known] > 0.65).any()


def test_loops_per_scan_are_capped(corridor_loop):
    t, drifted, scans, truth = _drifted_corridor(corridor_loop)
    per_node = {}
    for cap in (0, 1):
        params = BackendParams(loop_every=3, loop_max_distance=15.0, loop_recheck_distance=0.0,
                               loop_max_per_query=cap)
        result = close_loops_and_optimise(t, drifted, scans, params, submap_params=SubmapParams(scans=10))
        loops = [e["to"] for e in result.graph["edges"] if e["kind"] in ("loop", "pruned_loop")]
        per_node[cap] = np.bincount(loops).max()
        assert _ate(result.poses, truth) < 0.1
    assert per_node[0] > 1 and per_node[1] == 1


def test_the_key_node_graph_gives_the_poses_of_the_full_graph(corridor_loop):
    t, drifted, scans, truth = _drifted_corridor(corridor_loop)
    twenty = SubmapParams(scans=20)
    full = close_loops_and_optimise(t, drifted, scans, BackendParams(loop_every=3, graph_stride=1), submap_params=twenty)
    keyed = close_loops_and_optimise(t, drifted, scans, BackendParams(loop_every=3, graph_stride=10), submap_params=twenty)
    assert full.graph["loop_closures"] >= 3
    # the summed chain variance ignores the lever arm of yaw noise, so the two least-squares
    # solutions differ a little along the loop (here < 0.1 m of a 0.8 m correction), not in accuracy
    correction = np.hypot(*(full.poses[:, :2] - drifted[:, :2]).T).max()
    gap = np.hypot(*(full.poses[:, :2] - keyed.poses[:, :2]).T).max()
    assert gap < 0.15 * correction
    assert abs(_ate(keyed.poses, truth) - _ate(full.poses, truth)) < 0.005


def test_the_drift_a_loop_may_correct_runs_through_a_kept_loop():
    """A node 61 m of path after a submap, but 10 m after a kept loop that tied a node to that
    submap's part of the path, can only have drifted over those 10 m (plus the way to the anchor)."""
    builder = SubmapBuilder(0.1, 10)
    for k in range(100):
        builder.insert(k, np.array([k, 0.0, 0.0]), np.array([[k, 1.0]]))
    builder.finish_all()
    sub = next(s for s in builder.submaps if s.nodes[0] == 10)
    path = np.arange(100.0)
    loops = _Edges()
    assert _drift_path(90, sub, loops, path) == 90 - sub.nodes[-1]
    loops.add(50, 85, np.zeros(3), 0.7)       # anchored 50 - 29 = 21 m beyond the submap: 21 + 5
    assert _drift_path(90, sub, loops, path) == 26
    loops.add(15, 80, np.zeros(3), 0.7)       # anchored inside the submap's path: 0 + 10
    assert _drift_path(90, sub, loops, path) == 10
    loops.active[-1] = False                  # a pruned loop ties nothing
    assert _drift_path(90, sub, loops, path) == 26


def test_a_rejected_loop_stays_rejected_when_run_again(corridor_loop):
    """Rejecting a loop by its two times removes it (and the same submap's loops to the scans
    around it) on every re-run, and only those: the run is reproducible."""
    t, drifted, scans, truth = _drifted_corridor(corridor_loop)
    twenty = SubmapParams(scans=20)
    params = BackendParams(loop_every=6, loop_max_distance=15.0)
    before = close_loops_and_optimise(t, drifted, scans, params, submap_params=twenty)
    node_t = {n["id"]: n["t"] for n in before.graph["nodes"]}
    loops = [(node_t[e["from"]], node_t[e["to"]]) for e in before.graph["edges"] if e["kind"] == "loop"]
    assert len(loops) >= 3
    ta, tb = loops[len(loops) // 2]
    rejecting = BackendParams(loop_every=6, loop_max_distance=15.0, rejected_loops=[[ta, tb]])
    runs = [close_loops_and_optimise(t, drifted, scans, rejecting, submap_params=twenty) for _ in range(2)]
    assert runs[0].graph == runs[1].graph
    after = [(node_t[e["from"]], node_t[e["to"]]) for e in runs[0].graph["edges"] if e["kind"] != "odometry"]
    assert not [p for p in after if p[0] == ta and abs(p[1] - tb) <= 2.0]
    kept = [p for p in loops if not (p[0] == ta and abs(p[1] - tb) <= 2.0)]
    assert len(after) >= len(kept) // 2  # the other loops still close
    with pytest.raises(ValueError, match="rejected_loops"):
        BackendParams(rejected_loops=[[1.0, 2.0, 3.0]])

"""SLAM on several floors: submaps of one floor, loops only within a floor, one map per floor.

Two floors of the same corridor loop (floor 1 has a pillar floor 0 lacks) walked one after the
other: every place of floor 1 matches floor 0 as well as itself, so only the floor gate keeps
the loops apart."""

import numpy as np

from h4lo.slam.backend import BackendParams, close_loops_and_optimise
from h4lo.slam.local import LocalParams, rebuild, run_local_slam
from h4lo.slam.mapping import floor_map_files
from h4lo.slam.submaps import SubmapParams
from tests.slam.conftest import boxes, scan_at


def _two_floors(corridor_loop):
    """Times, poses, scans and floors of the loop walked on floor 0, then again on floor 1."""
    walls, truth = corridor_loop
    truth = truth[::2]  # a scan every 0.5 m
    upper = np.vstack([walls, boxes((15.0, 1.55, 15.6, 1.9))])  # a pillar in floor 1's corridor
    rng = np.random.default_rng(3)
    scans = [scan_at(walls, p, noise=0.01, rng=rng) for p in truth] + \
            [scan_at(upper, p, noise=0.01, rng=rng) for p in truth]
    poses = np.vstack([truth, truth])
    floors = np.r_[np.zeros(len(truth), np.int64), np.ones(len(truth), np.int64)]
    return np.arange(len(poses)) * 0.5, poses, scans, floors


def _loop_ends(graph):
    return [(e["from"], e["to"]) for e in graph["edges"] if e["kind"] == "loop"]


def test_loops_close_within_a_floor_never_across(corridor_loop):
    t, poses, scans, floors = _two_floors(corridor_loop)
    params = BackendParams(loop_every=3, loop_linear_window=1.0, loop_angular_window_deg=10.0)
    sub = SubmapParams(scans=10)
    result = close_loops_and_optimise(t, poses, scans, params, submap_params=sub, floors=floors)
    node_floor = {n["id"]: n["floor"] for n in result.graph["nodes"]}
    loops = _loop_ends(result.graph)
    assert loops and all(node_floor[i] == node_floor[j] for i, j in loops)
    assert any(node_floor[j] == 1 for _, j in loops)  # floor 1's second pass rejoins floor 1's graph
    assert result.graph["floors"] == [0, 1]
    # the same walk without floors: floor 1's nodes close loops onto floor 0's submaps
    flat = close_loops_and_optimise(t, poses, scans, params, submap_params=sub)
    half = len(poses) // 2
    assert any(i < half <= j for i, j in _loop_ends(flat.graph))


def test_each_floor_has_its_own_map(corridor_loop):
    t, poses, scans, floors = _two_floors(corridor_loop)
    result = close_loops_and_optimise(t, poses, scans, BackendParams(close_loops=False), floors=floors)
    assert set(result.floor_maps) == {0, 1}

    def occupied_near(occupancy, xy):
        """Whether a cell within one cell of ``xy`` is occupied."""
        cx, cy = np.floor((np.asarray(xy) - occupancy.origin) / occupancy.resolution).astype(int)
        near = (slice(cy - 1, cy + 2), slice(cx - 1, cx + 2))
        return bool((occupancy.known[near] & (occupancy.probability[near] > 0.65)).any())

    pillar_face = (15.3, 1.55)  # the face the walker passes
    assert occupied_near(result.floor_maps[1], pillar_face)
    assert not occupied_near(result.floor_maps[0], pillar_face)
    assert occupied_near(result.floor_maps[0], (10.0, 0.0)) and occupied_near(result.floor_maps[1], (10.0, 0.0))
    files = floor_map_files(result.floor_maps)
    assert set(files) == {"map.pgm", "map.yaml", "map_floor0.pgm", "map_floor0.yaml", "map_floor1.pgm",
                          "map_floor1.yaml"}
    assert files["map.pgm"] == files["map_floor0.pgm"]
    assert set(floor_map_files({0: result.floor_maps[0]})) == {"map.pgm", "map.yaml"}


def test_local_slam_starts_a_floors_own_submaps(room):
    """A walk across the room, the second half on another floor: no submap holds scans of both;
    the rebuild from the cache restarts submaps at the floor change and at a segment break alike."""
    xy = np.column_stack([np.linspace(2, 8, 60), np.full(60, 4.0)])
    truth = np.column_stack([xy, np.zeros(60)])
    scans = [scan_at(room, p) for p in truth]
    floors = np.r_[np.zeros(30, np.int64), np.full(30, 2)]
    odometry = truth.copy()
    odometry[:, 0] = 2 + (truth[:, 0] - 2) * 1.05  # 5 % too long: 0.3 m off by the end
    t = np.arange(60) * 0.1
    local = run_local_slam(t, scans, LocalParams(), SubmapParams(scans=8), odometry, floors=floors)
    assert {s.floor for s in local.submaps} == {0, 2}
    assert all((floors[s.nodes] == s.floor).all() for s in local.submaps)
    moved = local.poses[:, :2] - local.poses[0, :2]
    assert np.max(np.hypot(*(moved - (truth[:, :2] - truth[0, :2])).T)) < 0.1  # one trajectory through the change
    # the cached front end rebuilds the same submaps: cut by floor as well as at segment breaks
    arrays = {**local.arrays(), "breaks": np.array([12]), "break_sigma": np.full((1, 3), 0.1)}
    again = rebuild(arrays, t, scans, LocalParams(), SubmapParams(scans=8), odometry, floors=floors)
    starts = [s.nodes[0] for s in again.submaps]
    assert 12 in starts and 30 in starts
    assert all((floors[s.nodes] == s.floor).all() and not (s.nodes[0] < 12 <= s.nodes[-1]) for s in again.submaps)
    plain = rebuild(local.arrays(), t, scans, LocalParams(), SubmapParams(scans=8), odometry, floors=floors)
    assert [s.nodes for s in plain.submaps] == [s.nodes for s in local.submaps]

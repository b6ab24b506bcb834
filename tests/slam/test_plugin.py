"""The ``grid`` poses plugin on simulated sessions: contract, accuracy against ground truth, bad input."""

import json

import numpy as np

from h4lo.mapfiles import read_map
import pytest

from h4lo.errors import H4loError
from h4lo.evaluate.slam import ate
from h4lo.geometry import read_tum
from h4lo.plugins import load_plugin
from h4lo.session import Scans, Session
from h4lo.slam.backend import BackendParams
from h4lo.slam.local import LocalParams
from h4lo.slam.plugin import GridSlam, GridSlamParams
from h4lo.slam.submaps import SubmapParams
from h4lo.stage import no_progress
from h4lo.testing import check_poses_plugin
from tests.slam.conftest import scan_at


def test_grid_plugin_meets_the_poses_contract_and_follows_the_truth(h4lo_session, tmp_path):
    plugin = load_plugin("poses", "grid")
    result = check_poses_plugin(plugin, h4lo_session, tmp_path)
    traj = read_tum(tmp_path / "poses" / "trajectory.tum")
    scans = h4lo_session.read_scans()
    assert len(traj) == len(scans) and np.allclose(traj.t, scans.t, rtol=0, atol=1e-6)  # TUM keeps µs
    err = ate(traj, h4lo_session.read_trajectory("ground_truth"))
    assert err["rmse"] < 0.15, err
    graph = json.loads(result.files["graph.json"])
    assert len(graph["nodes"]) == len(scans) and graph["submaps"] >= 1
    pgm = result.files["map.pgm"]
    w, h = (int(v) for v in pgm.split(b"\n")[2].split())
    assert len(pgm) - pgm.index(b"255\n") - 4 == w * h
    assert result.summary["poses"] == len(scans)
    # the map files read back (one module writes and reads them) as the map they were written from
    occ = read_map(tmp_path / "poses" / "map.yaml")
    assert occ.image.shape == (h, w) and set(np.unique(occ.image)) <= {0, 205, 254}
    assert (occ.image == 0).sum() > 100 and (occ.image == 254).sum() > (occ.image == 0).sum()


def _room_session(path, room, times, empty=()):
    rng = np.random.default_rng(4)
    angles, ranges = [], []
    for k, _ in enumerate(times):
        pose = np.array([3.0 + 0.05 * k, 3.0 + 0.02 * k, 0.01 * k])
        pts = scan_at(room, pose, noise=0.01, rng=rng)
        r = np.hypot(pts[:, 0], pts[:, 1])
        if k in empty:
            r[:] = 0.0  # no return at all
        angles.append(np.arctan2(pts[:, 1], pts[:, 0]))
        ranges.append(r)
    sizes = [len(r) for r in ranges]
    scans = Scans(t=np.array(times, float), offsets=np.concatenate([[0], np.cumsum(sizes)]),
                  angle=np.concatenate(angles), range=np.concatenate(ranges), quality=np.zeros(sum(sizes)))
    session = Session.create(path, "room")
    session.write_scans("lidar", scans, clock="session")
    return session


def test_grid_plugin_skips_repeated_times_and_empty_scans_and_says_how_many(room, tmp_path):
    times = [0.0, 0.1, 0.2, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]
    session = _room_session(tmp_path / "s", room, times, empty=(5, 6, 9))
    result = GridSlam().run(session, GridSlamParams(), no_progress)
    assert result.summary["skipped_duplicate_time"] == 1
    assert result.summary["empty_scans"] == 3
    lines = [ln for ln in result.files["trajectory.tum"].splitlines() if not ln.startswith("#")]
    assert len(lines) == len(times) - 1


def test_grid_plugin_rejects_sessions_it_cannot_use(room, tmp_path):
    empty = Session.create(tmp_path / "none", "none")
    with pytest.raises(H4loError, match="no scans stream 'lidar'"):
        GridSlam().run(empty, GridSlamParams(), no_progress)
    dark = _room_session(tmp_path / "dark", room, [0.0, 0.1, 0.2], empty=(0, 1, 2))
    with pytest.raises(H4loError, match="no scan of 'lidar' has valid returns"):
        GridSlam().run(dark, GridSlamParams(), no_progress)
    with pytest.raises(ValueError, match="expected resolution > 0"):
        SubmapParams(resolution=0)
    with pytest.raises(ValueError, match="min_range < max_range"):
        GridSlamParams(min_range=5, max_range=4)


def test_a_back_end_re_run_reuses_the_front_end_and_gives_what_a_full_run_gives(room, tmp_path):
    session = _room_session(tmp_path / "s", room, [0.1 * k for k in range(40)])
    first = GridSlam().run(session, GridSlamParams(), no_progress)
    assert first.summary["frontend_reused"] is False
    session.write_derived("poses", first, {"plugin": "grid"})
    back_end_only = GridSlamParams(backend=BackendParams(loop_min_score=0.7, rejected_loops=[[0.0, 3.0]]))
    again = GridSlam().run(session, back_end_only, no_progress)
    assert again.summary["frontend_reused"] is True
    (session.derived_dir("poses") / "frontend.npz").unlink()
    full = GridSlam().run(session, back_end_only, no_progress)
    assert full.summary["frontend_reused"] is False
    assert again.files == full.files  # the same poses, graph, map and front end
    session.write_derived("poses", full, {"plugin": "grid"})
    assert GridSlam().run(session, GridSlamParams(local=LocalParams(voxel=0.08)), no_progress).summary["frontend_reused"] is False
    (session.derived_dir("poses") / "frontend.npz").write_bytes(b"PK\x03\x04 damaged")
    assert GridSlam().run(session, back_end_only, no_progress).summary["frontend_reused"] is False


def test_the_saved_front_end_rebuilds_its_segments_and_compensated_scans(room):
    """A front end with a segment break and point delays: ``rebuild`` from its saved arrays gives
    the same breaks, the same motion-compensated scans and the same submaps as the run itself."""
    from h4lo.slam.local import rebuild, run_local_slam

    rng = np.random.default_rng(2)
    t = 0.2 * np.arange(40)
    poses = np.column_stack([2.0 + 0.08 * np.arange(40), 3.0 + 0.02 * np.arange(40), 0.02 * np.arange(40)])
    points = [scan_at(room, p, noise=0.01, rng=rng) for p in poses]
    delays = [np.linspace(-0.1, 0.0, len(p)) for p in points]
    odometry = poses.copy()
    odometry[25:, 2] += 0.3  # the wheels slip by 17 deg: the scans do not turn with them
    local, submaps = LocalParams(), SubmapParams(scans=10)
    run = run_local_slam(t, points, local, submaps, odometry, point_dt=delays)
    assert run.breaks and len(run.break_sigma) == len(run.breaks)
    again = rebuild(run.arrays(), t, points, local, submaps, odometry, point_dt=delays)
    assert again.breaks == run.breaks and np.array_equal(again.break_sigma, run.break_sigma)
    assert all(np.array_equal(a, b) for a, b in zip(again.scans, run.scans))
    assert [s.nodes for s in again.submaps] == [s.nodes for s in run.submaps]
    assert all(np.array_equal(a.grid.prob, b.grid.prob) for a, b in zip(again.submaps, run.submaps))

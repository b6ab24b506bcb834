"""The ``grid`` poses plugin: local SLAM on probability-grid submaps, then loop closure and pose-graph
optimisation (``h4lo.slam.backend``); writes ``trajectory.tum``, ``map.pgm``/``map.yaml`` and
``graph.json`` in ``derived/poses/``."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import time
import zipfile
from dataclasses import dataclass, fields

import numpy as np

from h4lo.errors import H4loError
from h4lo.params import param
from h4lo.geometry import Trajectory, format_tum, quaternion_to_yaw
from h4lo.stage import API_VERSION, Progress, StageResult, no_progress
from h4lo.session import Scans, Session
from h4lo.slam.backend import BackendParams, close_loops_and_optimise
from h4lo import __version__
from h4lo.slam.local import LocalParams, rebuild, run_local_slam
from h4lo.slam.mapping import map_files
from h4lo.slam.memory import check_grid_memory


@dataclass
class GridSlamParams:
    """Parameters of the ``grid`` plugin (``--set poses.<name>=value``)."""

    scan_stream: str = param("lidar", "scans stream to use")
    resolution: float = param(0.05, "submap cell size (m)")
    submap_scans: int = param(60, "scans per submap (each submap holds twice as many)")
    min_range: float = param(0.1, "readings closer than this are ignored (m)")
    max_range: float = param(30.0, "readings farther than this are ignored (m)")
    voxel: float = param(0.05, "voxel filter of the points inserted into submaps (m)")
    match_voxel: float = param(0.05, "voxel filter of the points used for matching (m)")
    translation_weight: float = param(5.0, "pull of the matcher towards the predicted position")
    rotation_weight: float = param(1.0, "pull of the matcher towards the predicted yaw")
    fallback_score: float = param(0.5, "below this match score, run the correlative search")
    search_linear_window: float = param(0.5, "half-size of that search (m)")
    search_angular_window_deg: float = param(30.0, "half-size of that search (deg)")
    use_odometry: bool = param(True, "predict from the odometry stream when present")
    use_imu_yaw: bool = param(True, "predict yaw from the imu stream's orientation when present")
    loop_closure: bool = param(True, "search loop closures and optimise the pose graph")
    loop_every: int = param(10, "loop-closure search for every n-th scan")
    loop_linear_window: float = param(4.0, "half-size of the loop-closure search window (m)")
    loop_angular_window_deg: float = param(30.0, "half-size of its angular window (deg)")
    loop_min_score: float = param(0.6, "minimum score of a loop closure")
    loop_max_distance: float = param(3.0, "only submaps built along a path this close to the scan's estimate (m)")
    loop_max_per_query: int = param(3, "at most this many loops per searched scan, nearest submaps first (0: all)")
    loop_max_correction: float = param(0.5, "a loop may move its scan at most this far (m) ...")
    loop_drift: float = param(0.08, "... plus this fraction of the path since the submap")
    loop_recheck_distance: float = param(2.5, "after a loop to a submap, search it again only this much path later (m)")
    loop_prune: float = param(4.0, "drop loops whose residual after optimisation exceeds this (sigmas; 0: none)")
    optimise_every: int = param(90, "scans between optimisations when there are new loops")
    huber: float = param(2.0, "Huber threshold of loop edges (in standard deviations)")
    map_resolution: float = param(0.05, "cell size of map.pgm (m)")
    rejected_loops: list[list[float]] = param([], "loops a user rejected: [t_submap, t_scan] pairs of graph.json times")

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in ("float", float) and not (isinstance(value, (int, float)) and np.isfinite(value)):
                raise ValueError(f"expected {f.name} to be a finite number, got {value!r}")
        positive = ["resolution", "max_range", "voxel", "match_voxel", "search_linear_window",
                    "search_angular_window_deg", "loop_linear_window", "loop_angular_window_deg",
                    "loop_max_distance", "huber", "map_resolution", "loop_max_correction"]
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"expected {name} > 0, got {getattr(self, name)!r}")
        if self.loop_prune < 0 or self.loop_recheck_distance < 0 or self.loop_max_per_query < 0:
            raise ValueError("expected loop_prune, loop_recheck_distance and loop_max_per_query >= 0")
        for name in ("submap_scans", "loop_every", "optimise_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"expected {name} >= 1, got {getattr(self, name)!r}")
        if not 0 <= self.min_range < self.max_range:
            raise ValueError(f"expected 0 <= min_range < max_range, got {self.min_range!r}, {self.max_range!r}")
        if self.translation_weight < 0 or self.rotation_weight < 0:
            raise ValueError("expected translation_weight and rotation_weight >= 0")
        if not 0 <= self.fallback_score <= 1.01 or not 0 < self.loop_min_score < 1:
            raise ValueError("expected 0 <= fallback_score <= 1 and 0 < loop_min_score < 1")
        BackendParams.shared_with(self)  # the loop-closure fields, checked by the back end's own rules


def scan_points(scans: Scans, min_range: float, max_range: float) -> list[np.ndarray]:
    """Sensor-frame (K, 2) points of every scan with ranges in [min_range, max_range]."""
    r = scans.range.astype(np.float64)
    a = scans.angle.astype(np.float64)
    ok = np.isfinite(r) & (r >= max(min_range, 1e-6)) & (r <= max_range)
    xy = np.column_stack([r * np.cos(a), r * np.sin(a)])
    scan_of = np.repeat(np.arange(len(scans)), np.diff(scans.offsets))
    counts = np.bincount(scan_of[ok], minlength=len(scans))
    return np.split(xy[ok], np.cumsum(counts)[:-1])


FRONTEND = "frontend.npz"  # the local SLAM's result, reused when only the back end's inputs change


def frontend(session: Session, t: np.ndarray, points: list[np.ndarray], params: LocalParams,
             odometry: np.ndarray | None, imu_yaw: np.ndarray | None, progress: Progress):
    """The local SLAM of these scans: the previous run's (``derived/poses/frontend.npz``) when it
    had the same inputs and parameters (a rejected loop only re-runs the back end), else run now.
    Returns the result, the key of its inputs and whether it was reused."""
    digest = hashlib.sha256(json.dumps([__version__, dataclasses.asdict(params)], sort_keys=True).encode())
    for a in (t, np.concatenate(points) if points else np.zeros((0, 2)), np.array([len(p) for p in points]),
              odometry, imu_yaw):
        digest.update(b"-" if a is None else np.ascontiguousarray(a, np.float64).tobytes())
    key = digest.hexdigest()
    arrays = _read_frontend(session.derived_dir("poses") / FRONTEND, len(t))
    if arrays is not None and str(arrays["key"]) == key:
        return rebuild(arrays, points, params), key, True
    return run_local_slam(t, points, params, odometry, imu_yaw, progress), key, False


def _read_frontend(path, n: int) -> dict[str, np.ndarray] | None:
    """A saved front end of ``n`` scans, None when absent or not of that shape (then it runs again)."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as saved:
            arrays = {k: saved[k] for k in ("key", "poses", "scores", "searches", "inserted")}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        return None
    ok = (arrays["poses"].shape == (n, 3) and np.isfinite(arrays["poses"]).all() and arrays["scores"].shape == (n,)
          and arrays["inserted"].shape == (n,) and arrays["inserted"].dtype == bool and arrays["searches"].shape == ())
    return arrays if ok else None


def _npz(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def imu_yaw_at(imu: dict[str, np.ndarray], t: np.ndarray) -> np.ndarray | None:
    """The imu stream's yaw at times ``t`` from the rows whose orientation is given (rows the
    format allows without one are left out); None when fewer than two rows have one."""
    if not all(k in imu for k in ("qw", "qx", "qy", "qz")):
        return None
    q = np.column_stack([imu["qx"], imu["qy"], imu["qz"], imu["qw"]])
    ok = np.all(np.isfinite(q), axis=1) & (np.linalg.norm(q, axis=1) > 0)
    if ok.sum() < 2:
        return None
    return np.interp(t, imu["t"][ok], np.unwrap(quaternion_to_yaw(q[ok])))


def _interp_poses(t: np.ndarray, traj: Trajectory) -> np.ndarray:
    yaw = np.unwrap(traj.poses[:, 2])
    return np.column_stack([np.interp(t, traj.t, traj.poses[:, 0]), np.interp(t, traj.t, traj.poses[:, 1]),
                            np.interp(t, traj.t, yaw)])


class GridSlam:
    """Built-in 2D LiDAR SLAM (Cartographer-style submaps, branch-and-bound loop closure)."""

    name = "grid"
    needs = ("lidar",)
    priority = 20
    api_version = API_VERSION
    Params = GridSlamParams

    def run(self, session: Session, params: GridSlamParams, progress: Progress = no_progress) -> StageResult:
        """Poses of every scan of ``params.scan_stream``, the occupancy map and the pose graph."""
        started = time.perf_counter()
        if not session.has_stream(params.scan_stream):
            raise H4loError(f"{session.path}: no scans stream {params.scan_stream!r}; the grid plugin needs LiDAR scans")
        scans = session.read_scans(params.scan_stream)
        if len(scans) == 0:
            raise H4loError(f"{session.path}: stream {params.scan_stream!r} has no scans")
        keep = np.concatenate([[True], np.diff(scans.t) > 0])  # drop scans repeating a timestamp
        duplicates = int((~keep).sum())
        t = scans.t[keep]
        points = [p for p, k in zip(scan_points(scans, params.min_range, params.max_range), keep) if k]
        empty = sum(1 for p in points if len(p) < 3)
        points = [p if len(p) >= 3 else p[:0] for p in points]
        if empty == len(points):
            raise H4loError(f"{session.path}: no scan of {params.scan_stream!r} has valid returns within "
                            f"{params.min_range}-{params.max_range} m")
        odometry = None
        if params.use_odometry and session.has_stream("odometry"):
            odometry = _interp_poses(t, session.read_trajectory("odometry"))
        imu_yaw = None
        if params.use_imu_yaw and session.has_stream("imu"):
            imu_yaw = imu_yaw_at(session.read_table("imu"), t)
        check_grid_memory(scans, {"resolution": params.resolution, "map_resolution": params.map_resolution},
                          params.min_range, params.max_range)
        n = len(t)
        local_params = LocalParams(
            resolution=params.resolution, submap_scans=params.submap_scans, voxel=params.voxel,
            match_voxel=params.match_voxel, translation_weight=params.translation_weight,
            rotation_weight=params.rotation_weight, fallback_score=params.fallback_score,
            search_linear_window=params.search_linear_window,
            search_angular_window_deg=params.search_angular_window_deg)
        local, key, reused = frontend(session, t, points, local_params, odometry, imu_yaw,
                                      lambda d, _: progress(d // 2, n))
        backend_params = BackendParams.shared_with(params, close_loops=params.loop_closure)
        result = close_loops_and_optimise(t, local.poses, points, backend_params,
                                          lambda d, _: progress(n // 2 + d // 2, n), submaps=local.submaps)
        progress(n, n)
        files: dict[str, bytes | str] = {"trajectory.tum": format_tum(Trajectory(t, result.poses))}
        files.update(map_files(result.occupancy))
        files["graph.json"] = json.dumps(result.graph)
        files[FRONTEND] = _npz({**local.arrays(), "key": np.array(key)})
        elapsed = time.perf_counter() - started
        summary = {"scans": int(len(scans)), "poses": n, "skipped_duplicate_time": duplicates,
                   "empty_scans": empty, "submaps": result.graph["submaps"],
                   "loop_closures": result.graph["loop_closures"], "correlative_searches": local.searches,
                   "odometry": odometry is not None, "imu_yaw": imu_yaw is not None, "frontend_reused": reused,
                   "seconds": round(elapsed, 2), "scans_per_s": round(n / elapsed, 1)}
        return StageResult(files=files, summary=summary)

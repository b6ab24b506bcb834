"""The ``grid`` poses plugin: local SLAM on probability-grid submaps, then loop closure and pose-graph
optimisation (``h4lo.slam.backend``); writes ``trajectory.tum``, ``map.pgm``/``map.yaml`` and
``graph.json`` in ``derived/poses/``.

On a multi-floor walk the floor changes found in the IMU (:mod:`h4lo.floors`) cut the scans by
floor: each floor has its own submaps, loops close only within a floor, the poses' z is the
floor's height, and every floor gets its map (``map_floor<k>.pgm``/``.yaml``; ``map.*`` = floor 0) beside
``floor_changes.csv`` and ``floors.json``."""

from __future__ import annotations

import hashlib
import io
import json
import time
import zipfile
from dataclasses import dataclass

import numpy as np

from h4lo.errors import H4loError
from h4lo.floors import FloorParams, session_floor_tracker
from h4lo.floors.files import session_floor_files
from h4lo.geometry import Trajectory, compose, format_tum, quaternion_to_yaw
from h4lo.params import Params, group, param, params_dict
from h4lo.stage import API_VERSION, Progress, StageResult, no_progress
from h4lo.session import Scans, Session
from h4lo.slam.backend import BackendParams, close_loops_and_optimise
from h4lo.slam.climbs import floors_by_scans
from h4lo import __version__
from h4lo.slam.local import LocalParams, rebuild, run_local_slam
from h4lo.slam.mapping import floor_map_files
from h4lo.slam.memory import check_grid_memory
from h4lo.slam.submaps import SubmapParams


@dataclass
class GridSlamParams(Params):
    """Parameters of the ``grid`` plugin (``--set poses.<name>=value``, groups with dots:
    ``poses.backend.loop_every=5``)."""

    scan_stream: str = param("lidar", "scans stream to use")
    min_range: float = param(0.1, "readings closer than this are ignored (m)", ge=0)
    max_range: float = param(30.0, "readings farther than this are ignored (m)", gt=0)
    use_odometry: bool = param(True, "predict from the odometry stream when present")
    use_imu_yaw: bool = param(True, "predict yaw from the imu stream's orientation when present")
    submaps: SubmapParams = group(SubmapParams, "how submaps are cut (front end and loop closure)")
    local: LocalParams = group(LocalParams, "local SLAM: scan-to-submap matching and slip detection")
    backend: BackendParams = group(BackendParams, "loop closure and pose graph")
    floors: FloorParams = group(FloorParams, "floor changes from the IMU (one map per floor)")

    def check(self) -> None:
        if not self.min_range < self.max_range:
            raise ValueError(f"expected min_range < max_range, got {self.min_range!r}, {self.max_range!r}")


def scan_points(scans: Scans, min_range: float, max_range: float) -> list[np.ndarray]:
    """Sensor-frame (K, 2) points of every scan with ranges in [min_range, max_range]."""
    return _per_scan(scans, min_range, max_range, lambda r, a: np.column_stack([r * np.cos(a), r * np.sin(a)]))


def scan_point_delays(scans: Scans, min_range: float, max_range: float) -> list[np.ndarray] | None:
    """Each kept point's delay after its scan's time (``point_dt``), None when the stream has none."""
    if scans.point_dt is None:
        return None
    return _per_scan(scans, min_range, max_range, lambda r, a: scans.point_dt.astype(np.float64))


def _per_scan(scans: Scans, min_range: float, max_range: float, value) -> list[np.ndarray]:
    r = scans.range.astype(np.float64)
    a = scans.angle.astype(np.float64)
    ok = np.isfinite(r) & (r >= max(min_range, 1e-6)) & (r <= max_range)
    scan_of = np.repeat(np.arange(len(scans)), np.diff(scans.offsets))
    counts = np.bincount(scan_of[ok], minlength=len(scans))
    return np.split(value(r, a)[ok], np.cumsum(counts)[:-1])


def sensor_mount(session: Session, stream: str) -> np.ndarray:
    """Pose [x, y, yaw] of the device of ``stream`` on the robot whose odometry the session holds
    (the device's ``mount`` in the manifest), zeros when none is given."""
    device = session.streams().get(stream, {}).get("device")
    for d in session.manifest.get("devices", []):
        if d.get("id") == device and "mount" in d:
            mount = np.asarray(d["mount"], float)
            if mount.shape != (3,) or not np.all(np.isfinite(mount)):
                raise H4loError(f"{session.path}: device {device!r} mount must be [x, y, yaw], got {d['mount']!r}")
            return mount
    return np.zeros(3)


FRONTEND = "frontend.npz"  # the local SLAM's result, reused when only the back end's inputs change


def frontend(session: Session, t: np.ndarray, points: list[np.ndarray], delays: list[np.ndarray] | None,
             params: GridSlamParams, odometry: np.ndarray | None, imu_yaw: np.ndarray | None, floors: np.ndarray,
             progress: Progress, commanded: bool = False):
    """The local SLAM of these scans on these floors: the previous run's
    (``derived/poses/frontend.npz``) when it had the same inputs (scans, point delays, odometry
    through the mount and whether it is commanded, IMU yaw, the scans' floors) and front-end parameters (``local``,
    ``submaps``; a rejected loop only re-runs the back end), else run now. Returns the result, the
    key of its inputs and whether it was reused."""
    settings = [__version__, params_dict(params.local), params_dict(params.submaps), commanded]
    digest = hashlib.sha256(json.dumps(settings, sort_keys=True, default=str).encode())
    for a in (t, np.concatenate(points) if points else np.zeros((0, 2)), np.array([len(p) for p in points]),
              None if delays is None else (np.concatenate(delays) if delays else np.zeros(0)), odometry, imu_yaw,
              floors):
        digest.update(b"-" if a is None else np.ascontiguousarray(a, np.float64).tobytes())
    key = digest.hexdigest()
    arrays = _read_frontend(session.derived_dir("poses") / FRONTEND, len(t))
    if arrays is not None and str(arrays["key"]) == key:
        return rebuild(arrays, t, points, params.local, params.submaps, odometry, imu_yaw, delays, floors), key, True
    return run_local_slam(t, points, params.local, params.submaps, odometry, imu_yaw, progress, delays,
                          floors, commanded), key, False


def _read_frontend(path, n: int) -> dict[str, np.ndarray] | None:
    """A saved front end of ``n`` scans, None when absent or not of that shape (then it runs again)."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as saved:
            arrays = {k: saved[k] for k in ("key", "poses", "scores", "searches", "inserted", "breaks", "break_sigma")}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        return None
    ok = (arrays["poses"].shape == (n, 3) and np.isfinite(arrays["poses"]).all() and arrays["scores"].shape == (n,)
          and arrays["inserted"].shape == (n,) and arrays["inserted"].dtype == bool and arrays["searches"].shape == ()
          and arrays["breaks"].ndim == 1 and arrays["break_sigma"].shape == (len(arrays["breaks"]), 3)
          and bool(np.all((arrays["breaks"] >= 1) & (arrays["breaks"] < n))))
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
        delays = scan_point_delays(scans, params.min_range, params.max_range)
        delays = None if delays is None else [d for d, k in zip(delays, keep) if k]
        empty = sum(1 for p in points if len(p) < 3)
        points = [p if len(p) >= 3 else p[:0] for p in points]
        if delays is not None:
            delays = [d if len(d) >= 3 else d[:0] for d in delays]
        if empty == len(points):
            raise H4loError(f"{session.path}: no scan of {params.scan_stream!r} has valid returns within "
                            f"{params.min_range}-{params.max_range} m")
        odometry, commanded = None, False
        if params.use_odometry and session.has_stream("odometry"):
            commanded = session.streams()["odometry"].get("motion") == "commanded"
            # the odometry moves the robot; the scans' own pose is the robot's composed with the mount
            odometry = compose(_interp_poses(t, session.read_trajectory("odometry")),
                               sensor_mount(session, params.scan_stream))
        imu_yaw = None
        if params.use_imu_yaw and session.has_stream("imu"):
            imu_yaw = imu_yaw_at(session.read_table("imu"), t)
        check_grid_memory(scans, {"submaps.resolution": params.submaps.resolution,
                                  "backend.map_resolution": params.backend.map_resolution},
                          params.min_range, params.max_range)
        n = len(t)
        track_of = session_floor_tracker(session, params.floors)
        floor = track_of(None).floor_at(t)
        local, key, reused = frontend(session, t, points, delays, params, odometry, imu_yaw, floor,
                                      lambda d, _: progress(d // 2, n), commanded)
        track, _ = floors_by_scans(track_of, t, local.poses, local.scans, params.submaps.resolution)
        if not np.array_equal(track.floor_at(t), floor):  # the scans decided a climb: the submaps follow the floors
            floor = track.floor_at(t)
            local, key, reused = frontend(session, t, points, delays, params, odometry, imu_yaw, floor,
                                          no_progress, commanded)  # progress already stands at the front end's end
        result = close_loops_and_optimise(t, local.poses, local.scans, params.backend,
                                          lambda d, _: progress(n // 2 + d // 2, n), submaps=local.submaps,
                                          submap_params=params.submaps, breaks=local.breaks,
                                          break_sigma=local.break_sigma, floors=floor)
        progress(n, n)
        files: dict[str, bytes | str] = {"trajectory.tum": format_tum(Trajectory(t, result.poses, track.z_at(t)))}
        files.update(floor_map_files(result.floor_maps))
        files.update(session_floor_files(session, track))
        files["graph.json"] = json.dumps(result.graph)
        files[FRONTEND] = _npz({**local.arrays(), "key": np.array(key)})
        elapsed = time.perf_counter() - started
        summary = {"scans": int(len(scans)), "poses": n, "skipped_duplicate_time": duplicates,
                   "empty_scans": empty, "submaps": result.graph["submaps"],
                   "loop_closures": result.graph["loop_closures"], "correlative_searches": local.searches,
                   "segments": len(local.breaks) + 1, "floors": len(result.floor_maps),
                   "floor_changes": len(track.transitions), "frontend_reused": reused,
                   "odometry": odometry is not None, "commanded_odometry": commanded, "imu_yaw": imu_yaw is not None,
                   "seconds": round(elapsed, 2), "scans_per_s": round(n / elapsed, 1)}
        return StageResult(files=files, summary=summary)

"""The ``kiss-icp`` poses plugin: KISS-ICP odometry, then h4lo's loop closure and pose graph.

On a multi-floor walk the floor changes found in the IMU (:mod:`h4lo.floors`) give every scan its
floor (an ambiguous climb decided by the scans, :mod:`h4lo.slam.climbs`, as in ``grid``): loops
close only within a floor, every floor gets its map (``map_floor<k>``), the poses'
z is the floor's height, and ``floor_changes.csv``/``floors.json`` are written as by ``grid``."""

from __future__ import annotations

import json

import numpy as np

from h4lo.errors import H4loError
from h4lo.floors import session_floor_tracker
from h4lo.floors.files import session_floor_files
from h4lo.geometry import Trajectory, compose, format_tum, relative
from h4lo.stage import API_VERSION, Progress, StageResult
from h4lo.session import Scans, Session
from h4lo.slam import build_map, close_loops_and_optimise, floor_map_files, floors_by_scans, sensor_mount

from h4lo_kiss_icp import __version__, kiss, priors
from h4lo_kiss_icp.odometry import run_odometry
from h4lo_kiss_icp.params import Params


class KissIcpPoses:
    """Poses of a 2D LiDAR walk by KISS-ICP, made globally consistent by h4lo's back end."""

    name = "kiss-icp"
    needs = ("lidar",)
    priority = 10
    api_version = API_VERSION
    version = __version__
    Params = Params

    def __init__(self) -> None:
        kiss.check_version(kiss.installed_version())

    def run(self, session: Session, params: Params, progress: Progress) -> StageResult:
        """trajectory.tum, map.pgm/map.yaml and graph.json from the session's scans."""
        scans = _read_scans(session, params.scans)
        n = len(scans)
        stages = 2 if params.backend.close_loops else 1
        yaw = _imu_yaw(session, params, scans.t)
        prior = _odometry(session, params, scans.t)
        commanded = prior is not None and session.streams()[params.odometry].get("motion") == "commanded"
        odo = run_odometry(
            scans.t, scans.offsets, scans.angle, scans.range, scans.point_dt, params,
            yaw=yaw, prior=prior, progress=lambda done, total: progress(done, stages * n), commanded=commanded,
        )
        scans_xy = odo.frames  # deskewed: the loop search and the maps see the shapes the odometry matched
        track, _ = floors_by_scans(session_floor_tracker(session, params.floors), scans.t, odo.poses, scans_xy,
                                   params.submaps.resolution)  # the scans decide ambiguous climbs
        floor = track.floor_at(scans.t)
        if params.backend.close_loops:
            result = close_loops_and_optimise(
                scans.t, odo.poses, scans_xy, params.backend, lambda done, total: progress(n + done, 2 * n),
                submap_params=params.submaps, floors=floor,
            )
            poses, graph, maps = result.poses, result.graph, result.floor_maps
        else:
            poses, graph = odo.poses, odometry_graph(scans.t, odo.poses, floor)
            maps = {int(f): build_map(poses[floor == f], [p for p, on in zip(scans_xy, floor == f) if on],
                                      params.backend.map_resolution) for f in np.unique(floor)}
        files: dict[str, bytes | str] = {
            "trajectory.tum": format_tum(Trajectory(scans.t, poses, track.z_at(scans.t))),
            "graph.json": json.dumps(graph),
            **floor_map_files(maps),
            **session_floor_files(session, track),
        }
        summary = {
            "scans": n,
            "registered": int(odo.registered.sum()),
            "odometry_scans_per_second": round(odo.scans_per_second, 1),
            "odometry_scans_per_cpu_second": round(odo.scans_per_cpu_second, 1),
            "loop_closure": params.backend.close_loops,
            "loop_closures": int(graph["loop_closures"]),
            "submaps": int(graph["submaps"]),
            "floors": len(maps),
            "floor_changes": len(track.transitions),
            "deskewed": odo.deskewed,
            "imu_yaw": yaw is not None,
            "odometry_prior": prior is not None,
            "commanded_odometry": commanded,
            "fused": odo.fused,
            "refused": odo.refused,
            "kiss_icp": kiss.installed_version(),
        }
        return StageResult(files=files, summary=summary)


def odometry_graph(t: np.ndarray, poses: np.ndarray, floors: np.ndarray) -> dict:
    """graph.json of an odometry-only run: one node per scan (with its floor), odometry edges, no loops."""
    nodes = [{"id": k, "t": float(t[k]), "x": float(p[0]), "y": float(p[1]), "yaw": float(p[2]), "floor": int(f)}
             for k, (p, f) in enumerate(zip(poses, floors))]
    edges = [{"from": k, "to": k + 1, "kind": "odometry", "dx": float(z[0]), "dy": float(z[1]),
              "dyaw": float(z[2]), "score": None}
             for k, z in enumerate(relative(poses[:-1], poses[1:]))]
    return {"nodes": nodes, "edges": edges, "loop_closures": 0, "submaps": 0,
            "floors": sorted({int(f) for f in floors})}


def _read_scans(session: Session, name: str) -> Scans:
    if not session.has_stream(name):
        raise H4loError(f"{session.path}: poses plugin kiss-icp needs a scans stream {name!r}; "
                        f"the session has {', '.join(session.streams()) or 'no streams'}")
    scans = session.read_scans(name)
    problems = scans.problems()
    if problems:
        raise H4loError(f"{session.path}: stream {name!r}: {problems[0]}")
    if len(scans) < 2:
        raise H4loError(f"{session.path}: stream {name!r} has {len(scans)} scan(s), expected at least 2")
    return scans


def _imu_yaw(session: Session, params: Params, t: np.ndarray) -> np.ndarray | None:
    if not params.imu_yaw or not session.has_stream(params.imu):
        return None
    yaw = priors.imu_yaw(session.read_table(params.imu), t, f"{session.path}: stream {params.imu!r}")
    return yaw if yaw is not None and np.isfinite(yaw).any() else None


def _odometry(session: Session, params: Params, t: np.ndarray) -> np.ndarray | None:
    if not params.use_odometry or not session.has_stream(params.odometry):
        return None
    traj = session.read_trajectory(params.odometry)
    # the odometry moves the robot; the LiDAR rides on it at its mount
    prior = compose(priors.poses_at(t, traj.t, traj.poses), sensor_mount(session, params.scans))
    return prior if np.isfinite(prior).all(axis=1).any() else None

"""Poses plugin ``reference``: a reference trajectory of the session (e.g. ground truth) as its poses.

Researchers use it to separate fingerprinting error from pose error: train on perfect labels, or on
labels perturbed by a known amount of pose noise. Its floors are the reference's own: the
manifest's floors and the heights where the reference dwells that the manifest lacks, and a change
of floor wherever its height moves from one floor to another (``floor_changes.csv``,
``floors.json``, as every poses plugin writes them). A session with LiDAR scans also gets each
floor's occupancy map, the scans laid at the reference poses (``map.pgm``, ``map_floor<k>.pgm``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.geometry import interpolate_poses
from h4lo.errors import H4loError
from h4lo.floors.detect import levels_from_heights, track_from_heights
from h4lo.floors.files import session_floor_files
from h4lo.geometry import Trajectory, format_tum, transform_points, wrap_angle
from h4lo.mapfiles import FREE, OCCUPIED, UNKNOWN, OccupancyMap, map_files
from h4lo.params import Params, param
from h4lo.stage import API_VERSION, Progress, StageResult
from h4lo.session import Session


@dataclass
class ReferenceParams(Params):
    """Parameters of the reference poses plugin."""

    stream: str = param("ground_truth", "trajectory stream to use")
    rate_hz: float = param(10.0, "resample to this rate (Hz); 0 keeps every pose", ge=0)
    noise_m: float = param(0.0, "standard deviation of added position noise (m)", ge=0)
    noise_deg: float = param(0.0, "standard deviation of added heading noise (deg)", ge=0)
    seed: int = param(0, "seed of the added noise")


def resample(traj: Trajectory, rate_hz: float) -> Trajectory:
    """Interpolate the trajectory at a fixed rate (SE(2) interpolation of h4lo.geometry)."""
    if rate_hz == 0 or len(traj) < 2:
        return traj
    t = np.arange(traj.t[0], traj.t[-1], 1.0 / rate_hz)
    poses, _ = interpolate_poses(traj.t, traj.poses, t, max_gap=np.inf)
    return Trajectory(t, poses, np.interp(t, traj.t, traj.z))


SCAN_STREAM = "lidar"   # the scans the maps are made of (the grid plugin's default stream)
MAP_RESOLUTION = 0.05   # m per cell of the maps
MAX_RANGE = 30.0        # m: farther returns are left out
MIN_MOVE = 0.2          # m: a scan within this of the last one laid (and turned less than 5 degrees) is skipped
RAYS = 1 << 21          # ray samples per block of the free-space count (bounds the temporaries)


def reference_maps(session: Session, traj: Trajectory, track) -> dict[str, bytes | str]:
    """The map files of every floor (``map.*`` for floor 0, ``map_floor<k>.*`` for every floor
    of a walk on several): the session's scans (``SCAN_STREAM``) laid at the trajectory's poses
    (taken as the LiDAR's), each on the floor ``track`` gives at its time (:func:`scan_map`);
    none without scans."""
    if not session.has_stream(SCAN_STREAM) or len(traj) < 2:
        return {}
    scans = session.read_scans(SCAN_STREAM)
    poses, valid = interpolate_poses(traj.t, traj.poses, scans.t, max_gap=np.inf)
    floor = track.floor_at(scans.t)
    floors = np.unique(floor[valid]).tolist()
    files: dict[str, bytes | str] = {}
    for f in floors:
        on = moved_scans(poses, valid & (floor == f))
        occ = scan_map(poses[on], [scans.points(i, MAX_RANGE) for i in on])
        for stem in (["map"] if f == 0 else []) + ([f"map_floor{f}"] if floors != [0] else []):
            files.update(map_files(occ, stem))
    return files


def moved_scans(poses: np.ndarray, keep: np.ndarray) -> list[int]:
    """The scans among ``keep`` that moved ``MIN_MOVE`` or turned 5 degrees since the last one taken."""
    out: list[int] = []
    for i in np.flatnonzero(keep).tolist():
        if out:
            d = poses[i] - poses[out[-1]]
            if np.hypot(d[0], d[1]) < MIN_MOVE and abs(wrap_angle(d[2])) < np.radians(5.0):
                continue
        out.append(i)
    return out


def scan_map(poses: np.ndarray, points: list[np.ndarray]) -> OccupancyMap:
    """The occupancy grid (``MAP_RESOLUTION`` cells) of sensor-frame ``points`` laid at ``poses``:
    a cell is occupied where returns fall in it more often than rays pass through it, free where
    only rays pass, unknown where neither."""
    ends = [transform_points(p, pts) for p, pts in zip(poses, points)]
    xy = np.concatenate(ends + [poses[:, :2]])
    lo = np.floor(xy.min(axis=0) / MAP_RESOLUTION) - 1
    w, h = (np.floor(xy.max(axis=0) / MAP_RESOLUTION) - lo + 2).astype(np.int64)

    def cells(q: np.ndarray) -> np.ndarray:
        c = (np.floor(q / MAP_RESOLUTION) - lo).astype(np.int64)
        return c[:, 1] * w + c[:, 0]

    hits = np.bincount(cells(np.concatenate(ends)), minlength=w * h)
    origin = np.concatenate([np.repeat(p[None, :2], len(e), axis=0) for p, e in zip(poses, ends)])
    end = np.concatenate(ends)
    steps = np.maximum(np.floor(np.linalg.norm(end - origin, axis=1) / MAP_RESOLUTION).astype(np.int64) - 1, 0)
    passes = np.zeros(w * h, np.int64)
    bounds = np.r_[0, np.cumsum(steps)]
    per_block = max(1, RAYS // max(int(steps.mean()), 1)) if len(steps) else 1
    for lo_ray in range(0, len(steps), per_block):
        hi_ray = min(len(steps), lo_ray + per_block)
        k = steps[lo_ray:hi_ray]
        ray = np.repeat(np.arange(lo_ray, hi_ray), k)
        frac = (np.arange(bounds[lo_ray], bounds[hi_ray]) - np.repeat(bounds[lo_ray:hi_ray], k) + 0.5) * MAP_RESOLUTION
        u = end[ray] - origin[ray]
        q = origin[ray] + u * (frac / np.linalg.norm(u, axis=1))[:, None]
        passes += np.bincount(cells(q), minlength=w * h)
    image = np.full(w * h, UNKNOWN, np.uint8)
    image[passes > 0] = FREE
    image[hits > passes] = OCCUPIED
    return OccupancyMap(image.reshape(h, w)[::-1].copy(), MAP_RESOLUTION,
                        (float(lo[0] * MAP_RESOLUTION), float(lo[1] * MAP_RESOLUTION)))


class ReferencePoses:
    """Use a reference trajectory stream of the session as its poses."""

    name = "reference"
    needs = ("ground_truth",)
    priority = 0
    api_version = API_VERSION
    Params = ReferenceParams

    def run(self, session: Session, params: ReferenceParams, progress: Progress) -> StageResult:
        """Resample the reference stream and optionally perturb it."""
        if not session.has_stream(params.stream):
            raise H4loError(f"{session.path}: no reference stream {params.stream!r} for the reference poses plugin")
        traj = resample(session.read_trajectory(params.stream), params.rate_hz)
        rng = np.random.default_rng(params.seed)
        noise = rng.normal(size=(len(traj), 3)) * [params.noise_m, params.noise_m, np.radians(params.noise_deg)]
        poses = traj.poses + noise
        poses[:, 2] = wrap_angle(poses[:, 2])
        progress(1, 1)
        out = Trajectory(traj.t, poses, traj.z)
        floors = session.floors()
        known = {int(f.get("index", i)): float(f.get("height", 0.0)) for i, f in enumerate(floors)}
        heights = levels_from_heights(traj.t, traj.z, known)
        track = track_from_heights(traj.t, traj.z, traj.poses[:, :2], heights)
        return StageResult({"trajectory.tum": format_tum(out), **session_floor_files(session, track),
                            **reference_maps(session, out, track)},
                           {"poses": len(out), "distance_m": round(out.distance(), 1),
                            "floor_changes": len(track.transitions)})

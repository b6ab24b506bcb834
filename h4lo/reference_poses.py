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
from h4lo.geometry import Trajectory, format_tum, wrap_angle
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


def reference_maps(session: Session, traj: Trajectory, track) -> dict[str, bytes | str]:
    """The map files of every floor: the session's scans (``SCAN_STREAM``, through the LiDAR's
    mount) inserted at the trajectory's poses, each on the floor ``track`` gives at its time;
    none without scans."""
    if not session.has_stream(SCAN_STREAM) or len(traj) < 2:
        return {}
    from h4lo.geometry import compose
    from h4lo.slam.mapping import build_map, floor_map_files
    from h4lo.slam.plugin import scan_points, sensor_mount

    scans = session.read_scans(SCAN_STREAM)
    poses, valid = interpolate_poses(traj.t, traj.poses, scans.t, max_gap=np.inf)
    if not valid.any():
        return {}
    poses = compose(poses, np.broadcast_to(sensor_mount(session, SCAN_STREAM), poses.shape))
    points = scan_points(scans, 0.1, 30.0)
    floor = track.floor_at(scans.t)
    maps = {int(f): build_map(poses[valid & (floor == f)],
                              [p for p, on in zip(points, valid & (floor == f)) if on])
            for f in np.unique(floor[valid])}
    return floor_map_files(maps)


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

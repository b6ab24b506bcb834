"""Local SLAM: every scan is matched against the active submap and inserted into it.

The initial guess of each scan comes from odometry when given, else from a constant-velocity model
(optionally with the yaw change of an IMU). Gauss-Newton refinement runs on the submap's grids,
coarse to fine; when its score stays below ``fallback_score`` a correlative branch-and-bound search
in a window around the guess recovers from a bad guess before refining again.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from h4lo.geometry import compose, relative, transform_points, wrap_angle
from h4lo.slam.grid import voxel_filter
from h4lo.slam.matcher import Pyramid, refine, search
from h4lo.slam.submaps import Submap, SubmapBuilder


@dataclass
class LocalParams:
    """Parameters of the local SLAM (see ``GridSlam.Params`` for their meaning)."""

    resolution: float = 0.05
    submap_scans: int = 60
    levels: tuple[int, ...] = (2, 1)
    smoothing: float = 0.5
    refresh_every: int = 4
    iterations: int = 6
    coarse_iterations: int = 3
    voxel: float = 0.05
    match_voxel: float = 0.05
    translation_weight: float = 5.0
    rotation_weight: float = 1.0
    fallback_score: float = 0.35
    fallback_margin: float = 0.05
    search_linear_window: float = 0.5
    search_angular_window_deg: float = 30.0


@dataclass
class LocalResult:
    poses: np.ndarray
    scores: np.ndarray
    submaps: list[Submap]
    searches: int
    inserted: np.ndarray  # (N,) bool: the scans inserted into the submaps (at their pose)

    def arrays(self) -> dict[str, np.ndarray]:
        """Everything but the submaps, which :func:`rebuild` makes again from these exactly."""
        return {"poses": self.poses, "scores": self.scores, "searches": np.array(self.searches),
                "inserted": self.inserted}


def rebuild(arrays: dict[str, np.ndarray], scans_xy: list[np.ndarray], params: LocalParams) -> LocalResult:
    """The local SLAM's result from its :meth:`LocalResult.arrays` and the same scans: the
    submaps are built by the same insertions the matching made."""
    builder = SubmapBuilder(params.resolution, params.submap_scans)
    poses = np.asarray(arrays["poses"], float)
    for k in np.flatnonzero(arrays["inserted"]):
        _insert(builder, int(k), poses[k], scans_xy[k], params)
    builder.finish_all()
    return LocalResult(poses, np.asarray(arrays["scores"], float), builder.submaps, int(arrays["searches"]),
                       np.asarray(arrays["inserted"], bool))


def _insert(builder: SubmapBuilder, k: int, pose: np.ndarray, scan: np.ndarray, params: LocalParams) -> None:
    builder.insert(k, pose, transform_points(pose, voxel_filter(scan, params.voxel)))


def run_local_slam(
    t: np.ndarray,
    scans_xy: list[np.ndarray],
    params: LocalParams,
    odometry: np.ndarray | None = None,
    imu_yaw: np.ndarray | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> LocalResult:
    """Poses (N, 3) of sensor-frame scans by scan-to-submap matching; empty scans are carried."""
    n = len(scans_xy)
    poses = np.zeros((n, 3))
    scores = np.zeros(n)
    inserted = np.zeros(n, bool)
    builder = SubmapBuilder(params.resolution, params.submap_scans)
    win = int(np.ceil(params.search_linear_window / params.resolution))
    depth = max(int(np.ceil(np.log2(2 * win + 1))) - 1, 0)
    ang = np.radians(params.search_angular_window_deg)
    searches = 0
    prev = -1  # index of the last scan with a pose from matching
    for k in range(n):
        scan = scans_xy[k]
        guesses = _predict(k, prev, t, poses, odometry, imu_yaw)
        sub = builder.matching()
        if len(scan) == 0 or (sub is None and prev >= 0):
            poses[k] = guesses[0]
            continue
        if sub is None:
            pose, score = guesses[0], 1.0
        else:
            pts = voxel_filter(scan, params.match_voxel)
            levels = sub.matching_levels(params.levels, params.smoothing, params.refresh_every)
            pose, score = guesses[0], -1.0
            for guess in guesses:
                cand, _ = refine(levels, pts, guess, guess, params.translation_weight, params.rotation_weight,
                                 params.iterations, coarse_iterations=params.coarse_iterations)
                cand_score = sub.grid.score(transform_points(cand, pts))
                if cand_score > score:
                    pose, score = cand, cand_score
            if score < params.fallback_score:
                searches += 1
                found = search(Pyramid.build(sub.grid, depth), pts, pose, params.search_linear_window, ang, 0.0)
                if found is not None:
                    p2, _ = refine(levels[-1:], pts, found[0], found[0], params.translation_weight,
                                   params.rotation_weight)
                    s2 = sub.grid.score(transform_points(p2, pts))
                    if s2 > score + params.fallback_margin:
                        pose, score = p2, s2
        poses[k], scores[k] = pose, score
        prev = k
        _insert(builder, k, pose, scan, params)
        inserted[k] = True
        if progress is not None and k % 100 == 0:
            progress(k, n)
    builder.finish_all()
    return LocalResult(poses, scores, builder.submaps, searches, inserted)


def _predict(k: int, prev: int, t: np.ndarray, poses: np.ndarray, odometry: np.ndarray | None,
             imu_yaw: np.ndarray | None) -> list[np.ndarray]:
    """Initial guesses of scan k from the last matched scan ``prev``: from odometry when given,
    and from constant velocity (kept as a second guess only when it differs from the first, which
    catches odometry that stalls and then jumps)."""
    if prev < 0:
        return [np.zeros(3)]
    guesses = []
    if odometry is not None:
        guesses.append(compose(poses[prev], relative(odometry[prev], odometry[k])))
    cv = poses[prev].copy()
    before = prev - 1
    if before >= 0 and t[prev] > t[before]:
        v = relative(poses[before], poses[prev]) * min((t[k] - t[prev]) / (t[prev] - t[before]), 3.0)
        v[2] = wrap_angle(v[2])
        cv = compose(poses[prev], v)
    if imu_yaw is not None:
        for g in guesses + [cv]:
            g[2] = wrap_angle(poses[prev][2] + wrap_angle(imu_yaw[k] - imu_yaw[prev]))
    if not guesses or np.hypot(*(cv[:2] - guesses[0][:2])) > 0.05 or abs(wrap_angle(cv[2] - guesses[0][2])) > 0.035:
        guesses.append(cv)
    return guesses

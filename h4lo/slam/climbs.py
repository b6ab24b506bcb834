"""The LiDAR's say on an ambiguous climb (of the floor track, :mod:`h4lo.floors`): did the walker
reach another floor?

A climb of about half a storey (``AMBIGUOUS`` storeys: a ramp, a mezzanine, or stairs the IMU
under-measured) is undecided by the IMU. When both floors it could end on have been scanned
before it, the scans of the ``PROBE_S`` after it decide: each is matched (a search around its
pose) in a map of the floor it left and in a map of the other floor, both built the same way from
that floor's earlier scans near where the probes are; the climb changed floor when the other
floor's map matches better (the median of the probes' score differences). A floor scanned for the
first time has no map to match, so the IMU's reading stands (``decided_by = imu``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from h4lo.floors.detect import AMBIGUOUS, FloorTrack
from h4lo.geometry import transform_points
from h4lo.slam.grid import ProbabilityGrid
from h4lo.slam.matcher import Pyramid, search

PROBE_S = 10.0        # s of scans after a climb that decide it
PROBES = 20           # scans of those matched
NEAR_M = 8.0          # m: a floor's map holds its scans within this of the first probe's pose
MAP_SCANS = 120       # scans at most per map (evenly picked)
SEARCH_M, SEARCH_RAD = 1.0, 0.3   # the probes' search window (the poses' drift between visits)
PYRAMID_DEPTH = 5


@dataclass
class Undecided:
    """An ambiguous climb: its start and end (s), the floor it leaves, the floor it would reach."""

    t: float
    t_end: float
    leaves: int
    reaches: int


def undecided(track: FloorTrack, decided: set[float]) -> list[Undecided]:
    """The ambiguous climbs of ``track`` not in ``decided`` (start times), counted or refused, in
    time order; a refused one reaches the nearest floor its way (none there: left out)."""
    out = [Undecided(tr.t, tr.t_end, tr.from_floor, tr.to_floor) for tr in track.transitions
           if tr.ambiguous and tr.t not in decided]
    if np.isfinite(track.storey):
        for c in track.refused:
            if c.t in decided or not AMBIGUOUS[0] <= abs(c.rise) / track.storey <= AMBIGUOUS[1]:
                continue
            leaves = int(track.floor_at(np.array([c.t]))[0])
            way = np.sign(c.rise)
            ahead = [f for f, h in track.heights.items() if way * (h - track.heights[leaves]) > 0]
            if ahead:
                reaches = min(ahead, key=lambda f: abs(track.heights[f] - track.heights[leaves]))
                out.append(Undecided(c.t, c.t_end, leaves, reaches))
    return sorted(out, key=lambda u: u.t)


def lidar_verdicts(retrack: Callable[[dict[float, bool]], FloorTrack], t: np.ndarray, poses: np.ndarray,
                   scans: list[np.ndarray], resolution: float) -> dict[float, bool]:
    """Whether each ambiguous climb changed floor, by the scans (see the module): ``retrack``
    gives the floor track for verdicts so far (climb start time -> changed floor), ``t``, ``poses``
    (N, 3) and sensor-frame ``scans`` the front end's. Decided in time order, each verdict applied
    before the next climb is looked at (it moves the floors of the scans after it)."""
    verdicts: dict[float, bool] = {}
    looked: set[float] = set()
    while True:
        track = retrack(verdicts)
        pending = undecided(track, looked)
        if not pending:
            return verdicts
        u = pending[0]
        looked.add(u.t)
        changed = changes_floor(u, track.floor_at(t), t, poses, scans, resolution)
        if changed is not None:
            verdicts[u.t] = changed


def floors_by_scans(track_of: Callable[[dict[float, bool]], FloorTrack], t: np.ndarray, poses: np.ndarray,
                    scans: list[np.ndarray], resolution: float) -> tuple[FloorTrack, dict[float, bool]]:
    """The floor track (``track_of``: :func:`h4lo.floors.session_floor_tracker`'s, the IMU read
    and cut into climbs once) with its ambiguous climbs decided by the scans at ``poses`` (see
    :func:`lidar_verdicts`), and those verdicts."""
    verdicts = lidar_verdicts(track_of, t, poses, scans, resolution)
    return track_of(verdicts), verdicts


def changes_floor(u: Undecided, floor: np.ndarray, t: np.ndarray, poses: np.ndarray, scans: list[np.ndarray],
                  resolution: float) -> bool | None:
    """Whether the probes after climb ``u`` match the floor it would reach better than the one it
    leaves (``floor``: each scan's floor as the track has it); None when either floor has no scan
    before the climb near the probes, or no scan follows it."""
    probes = np.flatnonzero((t >= u.t_end) & (t < u.t_end + PROBE_S))
    probes = probes[[len(scans[k]) >= 3 for k in probes]] if len(probes) else probes
    if not len(probes):
        return None
    probes = probes[np.linspace(0, len(probes) - 1, min(PROBES, len(probes))).astype(int)]
    near = np.hypot(*(poses[:, :2] - poses[probes[0], :2]).T) < NEAR_M
    maps = [floor_map(np.flatnonzero(near & (floor == f) & (t < u.t)), poses, scans, resolution)
            for f in (u.leaves, u.reaches)]
    if any(m is None for m in maps):
        return None
    left, other = (np.array([match_score(m, scans[k], poses[k]) for k in probes]) for m in maps)
    return bool(np.median(other - left) > 0)


def floor_map(index: np.ndarray, poses: np.ndarray, scans: list[np.ndarray], resolution: float) -> Pyramid | None:
    """An occupancy grid's matching pyramid of the scans ``index`` at their poses (at most
    ``MAP_SCANS``, evenly picked); None without any."""
    index = np.asarray([k for k in index if len(scans[k]) >= 3], np.int64)
    if not len(index):
        return None
    grid = ProbabilityGrid(resolution)
    for k in index[np.linspace(0, len(index) - 1, min(MAP_SCANS, len(index))).astype(int)]:
        grid.insert(poses[k, :2], transform_points(poses[k], scans[k]))
    return Pyramid.build(grid, PYRAMID_DEPTH)


def match_score(pyramid: Pyramid, points: np.ndarray, pose: np.ndarray) -> float:
    """The best score (mean cell probability) of a scan in a map within the search window around
    ``pose``."""
    found = search(pyramid, np.asarray(points, float), np.asarray(pose, float), SEARCH_M, SEARCH_RAD, 0.0)
    return 0.0 if found is None else float(found[1])

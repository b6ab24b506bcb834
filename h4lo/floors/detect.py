"""Floor changes from the helmet's vertical motion: where the height climbs, by how much, by stairs
or by lift, and which floor the walker is on at every moment.

A climb is a stretch of sustained vertical velocity (:mod:`h4lo.floors.vertical`); its rise is the
height after it minus the height before. The storey height is learnt from the walk's own climbs
(the median rise per storey), so nothing assumes 3 m; a climb is a change of floor when it rises
at least half a storey, and it goes to the floor (known from the manifest or met earlier in the
walk) whose height it reaches, else to a new one. A climb while the body is still (no step energy)
is a lift, otherwise stairs. A rise near half a storey is ambiguous (a mezzanine, a ramp): it counts
when it rises more than half a storey, and is marked so.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from h4lo.floors.vertical import VerticalMotion

STILL = 0.3  # m/s^2: step energy below this (std above 1 Hz) is a body standing still
LANDING_S = 3.0  # s: climbs of one way with a shorter pause between them (a landing) are one
AMBIGUOUS = (0.35, 0.65)  # storeys: a rise between these is ambiguous


@dataclass
class Transition:
    """One change of floor: ``t`` .. ``t_end`` (s), ``kind`` (stairs, lift), the floors, the rise
    (m), whether it was ambiguous and what decided it (``imu``; ``lidar``: the scans after an
    ambiguous climb; or ``reference``: a reference trajectory's heights)."""

    t: float
    t_end: float
    kind: str
    from_floor: int
    to_floor: int
    rise: float
    ambiguous: bool = False
    decided_by: str = "imu"


@dataclass
class Climb:
    """A stretch of sustained vertical motion (a candidate change of floor)."""

    t: float
    t_end: float
    rise: float
    still: bool


@dataclass
class FloorTrack:
    """The floor at every moment of a walk: its transitions, the height of every floor it visits
    (index -> m), the storey height learnt from it (m; NaN without a climb) and the refused
    climbs (rises that changed no floor)."""

    start_floor: int
    heights: dict[int, float]
    transitions: list[Transition] = field(default_factory=list)
    storey: float = float("nan")
    refused: list[Climb] = field(default_factory=list)
    motion: VerticalMotion | None = None

    def floor_at(self, t: np.ndarray) -> np.ndarray:
        """Floor index at times ``t``: within a transition, the floor whose height is nearer the
        walker's (the height measured along the climb, scaled to end on the floor it reaches)."""
        return self._at(np.atleast_1d(np.asarray(t, float)))[0]

    def z_at(self, t: np.ndarray) -> np.ndarray:
        """Height (m) at times ``t``: the floor's height, continuous through each transition."""
        return self._at(np.atleast_1d(np.asarray(t, float)))[1]

    def _at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        floor = np.full(len(t), self.start_floor, np.int64)
        for tr in self.transitions:
            floor[t >= tr.t_end] = tr.to_floor
        z = np.array([self.heights[int(f)] for f in floor], float).reshape(-1)
        for tr in self.transitions:
            on = (t >= tr.t) & (t < tr.t_end)
            if not on.any():
                continue
            h0, h1 = self.heights[tr.from_floor], self.heights[tr.to_floor]
            frac = np.clip((t[on] - tr.t) / max(tr.t_end - tr.t, 1e-9), 0.0, 1.0)
            if self.motion is not None and abs(tr.rise) > 1e-6:
                m0, m1 = self.motion.at(np.array([tr.t, tr.t_end]))
                frac = np.clip((self.motion.at(t[on]) - m0) / (m1 - m0 if abs(m1 - m0) > 1e-6 else 1.0), 0, 1)
            z[on] = h0 + frac * (h1 - h0)
            floor[on] = np.where(frac < 0.5, tr.from_floor, tr.to_floor)
        return floor, z

    @property
    def floors(self) -> list[int]:
        """The floors the walk visits, lowest first."""
        return sorted(self.heights)


def climbs(motion: VerticalMotion, min_rise: float, merge_s: float = LANDING_S, settle_speed: float = 0.04,
           level_s: float = 1.0) -> list[Climb]:
    """Stretches where the height climbs (or descends) by at least ``min_rise`` m: runs of
    ``motion.climbing`` of one sign, joined across pauses shorter than ``merge_s`` (a landing),
    widened until the speed falls below ``settle_speed``; the rise is the median height of the
    ``level_s`` after minus that of the ``level_s`` before. A stretch that the recording's start or
    end cuts (less than ``level_s`` of level on a side) has no rise to measure and is left out."""
    v, t = motion.velocity, motion.t
    sign = np.where(motion.climbing, np.sign(v), 0).astype(np.int64)
    runs = _runs(sign)
    merged: list[list[int]] = []
    for lo, hi, s in runs:
        if merged and merged[-1][2] == s and t[lo] - t[merged[-1][1] - 1] <= merge_s:
            merged[-1][1] = hi
        else:
            merged.append([lo, hi, s])
    out = []
    for lo, hi, s in merged:
        while lo > 0 and s * v[lo - 1] > settle_speed:
            lo -= 1
        while hi < len(v) and s * v[hi] > settle_speed:
            hi += 1
        if t[lo] - t[0] < level_s or t[-1] - t[min(hi, len(t) - 1)] < level_s:
            continue
        before = motion.height[(t >= t[lo] - level_s) & (t <= t[lo])]
        after = motion.height[(t >= t[hi]) & (t <= t[hi] + level_s)]
        rise = float(np.median(after) - np.median(before))
        if abs(rise) >= min_rise:
            still = bool(np.median(motion.shaking[lo:hi]) < STILL)
            out.append(Climb(float(t[lo]), float(t[hi]), rise, still))
    return out


def _runs(sign: np.ndarray) -> list[tuple[int, int, int]]:
    """(start, end, sign) of the runs of equal non-zero values."""
    edges = np.flatnonzero(np.diff(np.r_[0, sign, 0]) != 0)
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        if sign[lo] != 0:
            out.append((int(lo), int(hi), int(sign[lo])))
    return out


def storey_height(rises: np.ndarray, min_storey: float) -> float:
    """The walk's storey height (m), from its climbs of at least half ``min_storey``: of the
    storeys each climb would be if it passed one, two or three floors (a lift may pass several;
    none below ``min_storey``), the one that explains all climbs best as whole storeys (each
    climb's misfit capped at half a storey; the tallest of equally good ones, so that half a storey
    never explains whole ones), refined to the median rise per storey of the climbs it fits; NaN
    without such a climb."""
    r = np.abs(np.asarray(rises, float))
    r = r[r >= min_storey / 2]
    if not len(r):
        return float("nan")
    candidates = np.unique(np.concatenate([r / k for k in (1, 2, 3)]))
    candidates = candidates[candidates >= min_storey]
    if not len(candidates):
        return float(min_storey)

    def misfit(h: float) -> float:
        return float(np.sum(np.minimum(np.abs(r - np.maximum(np.round(r / h), 1) * h), h / 2)) / h)

    cost = np.array([misfit(h) for h in candidates])
    h = float(candidates[cost <= cost.min() + 0.05 * len(r)].max())
    n = np.maximum(np.round(r / h), 1)
    fits = np.abs(r - n * h) < h / 4
    return max(float(np.median((r / n)[fits])) if fits.any() else h, min_storey)


def assign_floors(found: list[Climb], start_floor: int, known: dict[int, float], min_storey: float,
                  motion: VerticalMotion | None = None, verdicts: dict[float, bool] | None = None) -> FloorTrack:
    """Floors from the climbs in time order: a climb of at least half a storey moves the walker to
    the floor (known from the manifest, ``known``, or met earlier) that its rise reaches within
    half a storey, else to a new floor as many storeys away as it rose. A climb whose rise is
    ambiguous (``AMBIGUOUS`` storeys) counts from half a storey (to the next floor its way), or as
    ``verdicts`` (climb start time -> whether it changed floor, e.g. by the LiDAR:
    :mod:`h4lo.slam.climbs`) say, and does not enter the heights' least squares."""
    verdicts = verdicts or {}
    heights = dict(known)
    heights.setdefault(start_floor, 0.0)
    storey = storey_height(np.array([c.rise for c in found]), min_storey)
    known_steps = np.diff(sorted(heights.values()))
    if not np.isfinite(storey) and len(known_steps):
        storey = float(np.median(known_steps))
    track = FloorTrack(start_floor, heights, storey=storey, motion=motion)
    if not np.isfinite(storey):
        track.refused = list(found)
        return track
    floor = start_floor
    for c in found:
        storeys = abs(c.rise) / storey
        ambiguous = AMBIGUOUS[0] <= storeys <= AMBIGUOUS[1]
        verdict = verdicts.get(c.t) if ambiguous else None
        if (storeys < 0.5 if verdict is None else not verdict):
            track.refused.append(c)
            continue
        way = 1 if c.rise > 0 else -1
        moved = max(1, int(np.floor(storeys + 0.5)))
        target = heights[floor] + (way * moved * storey if ambiguous else c.rise)
        ahead = {f: h for f, h in heights.items() if way * (h - heights[floor]) > 0}
        to = min(ahead, key=lambda f: abs(ahead[f] - target)) if ahead else None
        if to is None or abs(ahead[to] - target) >= storey / 2:
            to = floor + way * moved
            while to in heights:  # that index is already a floor at another height: the next one out
                to += way
            heights[to] = float(target)
        track.transitions.append(Transition(c.t, c.t_end, "lift" if c.still else "stairs", floor, to, c.rise,
                                            ambiguous, "imu" if verdict is None else "lidar"))
        floor = to
    track.heights = _refined_heights(heights, [tr for tr in track.transitions if not tr.ambiguous], known,
                                     start_floor)
    return track


def _refined_heights(heights: dict[int, float], transitions: list[Transition], known: dict[int, float],
                     start_floor: int) -> dict[int, float]:
    """Heights of the floors found in the walk, by least squares over all its transitions (each
    says ``h[to] - h[from] = rise``), the known heights held; known floors keep theirs."""
    free = sorted(f for f in heights if f not in known and f != start_floor)
    if not free or not transitions:
        return heights
    fixed = {**{start_floor: heights[start_floor]}, **known}
    col = {f: i for i, f in enumerate(free)}
    rows, rhs = [], []
    for tr in transitions:
        row = np.zeros(len(free))
        b = tr.rise
        for f, sign in ((tr.to_floor, 1.0), (tr.from_floor, -1.0)):
            if f in col:
                row[col[f]] += sign
            else:
                b -= sign * fixed[f]
        if row.any():
            rows.append(row)
            rhs.append(b)
    if not rows:
        return heights
    solved, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
    out = dict(heights)
    for f, i in col.items():
        out[f] = round(float(solved[i]), 3)
    return out


def track_from_heights(t: np.ndarray, z: np.ndarray, xy: np.ndarray, heights: dict[int, float],
                       start_floor: int | None = None, tol: float = 0.1, settle_s: float = 1.0) -> FloorTrack:
    """The floor track of a trajectory whose heights are known (a reference, e.g. ground truth):
    a change of floor wherever ``z`` leaves one floor's height (by more than ``tol``) and settles
    on another's for ``settle_s`` (a lift passing a floor does not stop there); a lift when the
    position hardly moves meanwhile (median speed under 0.2 m/s)."""
    t, z = np.asarray(t, float), np.asarray(z, float)
    floors = np.array(sorted(heights))
    levels = np.array([heights[int(f)] for f in floors])
    near = np.abs(z[:, None] - levels[None, :])
    on = near.min(axis=1) <= tol
    for lo, hi, _ in _runs(on.astype(np.int64)):
        if 0 < lo and hi < len(t) and t[hi - 1] - t[lo] < settle_s:
            on[lo:hi] = False
    which = floors[np.argmin(near, axis=1)]
    start = int(which[np.argmax(on)]) if on.any() else (start_floor if start_floor is not None else int(floors[0]))
    track = FloorTrack(start, dict(heights))
    current = start
    for lo, hi, _ in _runs((~on).astype(np.int64)):
        if lo == 0 or hi >= len(t):
            continue
        to = int(which[hi])
        if to == current:
            continue
        speed = np.hypot(*np.diff(xy[lo - 1:hi + 1], axis=0).T) / np.maximum(np.diff(t[lo - 1:hi + 1]), 1e-9)
        kind = "lift" if np.median(speed) < 0.2 else "stairs"
        track.transitions.append(Transition(float(t[lo - 1]), float(t[hi]), kind, current, to,
                                            float(heights[to] - heights[current]), decided_by="reference"))
        current = to
    return track



def levels_from_heights(t: np.ndarray, z: np.ndarray, known: dict[int, float], min_storey: float = 2.5,
                        dwell_s: float = 10.0, tol: float = 0.1) -> dict[int, float]:
    """The floors of a trajectory whose heights are known: the ``known`` floors (index -> height)
    and every further height where it dwells ``dwell_s`` in all (within ``tol``) at least half a
    storey from every other floor (a landing passed on the stairs is not), numbered on from the
    known floors: upwards above the highest, downwards below the lowest."""
    t, z = np.asarray(t, float), np.asarray(z, float)
    heights = dict(known)
    if len(t) < 2:
        return heights
    dt = float(np.median(np.diff(t)))
    bins = np.round(z / (2 * tol)).astype(np.int64)
    values, counts = np.unique(bins, return_counts=True)
    for b in values[np.argsort(-counts)]:
        dwell = counts[values == b][0] * dt
        if dwell < dwell_s:
            break
        level = float(np.median(z[bins == b]))
        if any(abs(level - h) < min_storey / 2 for h in heights.values()):
            continue
        above = level > max(heights.values(), default=-np.inf)
        below = level < min(heights.values(), default=np.inf)
        index = (max(heights, default=-1) + 1) if above or not below else min(heights) - 1
        heights[index] = round(level, 3)
    return heights

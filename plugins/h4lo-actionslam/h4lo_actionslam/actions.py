"""Location-related actions recognised on the stance phases of a step sequence.

Labels: ``""`` (plain step), ``"still"`` (standing still), ``"sit"`` (sitting), ``"stair_low"`` /
``"stair_high"`` (the lower / upper end of a flight of stairs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.params import Params, param

from .steps import Steps
from .zupt import runs

ACTION_TYPES = ("still", "sit", "stair_low", "stair_high")


@dataclass(frozen=True)
class ActionParams(Params):
    """Thresholds of the action recognition (see docs/actionslam.md)."""

    still_min_s: float = param(2.0, "standing still: a stance at least this long (the gait interrupted), s", gt=0)
    sit_angle_deg: float = param(60.0, "sitting: thigh inclination from vertical above this, deg", gt=0)
    sit_min_s: float = param(2.0, "... for at least this long, s", gt=0)
    stair_window_s: float = param(3.0, "ΔT: window of the altitude variance, s", gt=0)
    stair_var_m2: float = param(0.04, "h0: altitude variance above which the wearer is on stairs, m²", gt=0)
    stair_min_s: float = param(2.0, "τ0: ... for at least this long, s", gt=0)
    stair_end_tol_m: float = param(0.15, "a flight's end is the last/first step within this of its end height, m", gt=0)
    stair_min_rise_m: float = param(0.8, "a flight climbs or descends at least this, m", gt=0)
    stair_max_step_m: float = param(1.0, "... with a median horizontal stride no longer than this, m", gt=0)


def altitude_variance(t: np.ndarray, z: np.ndarray, window_s: float) -> np.ndarray:
    """Variance of ``z`` over the steps within ±window_s/2 of each step (vectorised via prefix sums)."""
    lo = np.searchsorted(t, t - window_s / 2, side="left")
    hi = np.searchsorted(t, t + window_s / 2, side="right")
    c1 = np.concatenate([[0.0], np.cumsum(z)])
    c2 = np.concatenate([[0.0], np.cumsum(z * z)])
    n = hi - lo
    mean = (c1[hi] - c1[lo]) / n
    return np.maximum((c2[hi] - c2[lo]) / n - mean * mean, 0.0)


def stair_flights(steps: Steps, params: ActionParams) -> list[tuple[int, int]]:
    """(low step, high step) index pairs, one per flight of stairs."""
    if len(steps) < 2:
        return []
    z = steps.position[:, 2]
    var = altitude_variance(steps.t, z, params.stair_window_s)
    starts, ends = runs(var > params.stair_var_m2)
    flights = []
    half = params.stair_window_s / 2
    for s, e in zip(starts, ends):  # one iteration per flight
        if steps.t[e - 1] - steps.t[s] < params.stair_min_s:
            continue
        s = int(np.searchsorted(steps.t, steps.t[s] - half))
        e = int(np.searchsorted(steps.t, steps.t[e - 1] + half, side="right"))
        seg = z[s:e]
        zmin, zmax = seg.min(), seg.max()
        near_low = np.flatnonzero(seg < zmin + params.stair_end_tol_m) + s
        near_high = np.flatnonzero(seg > zmax - params.stair_end_tol_m) + s
        if z[e - 1] >= z[s]:  # going up: leave the bottom last, reach the top first
            low, high = near_low[near_low < near_high[0]], near_high[:1]
            low = low[-1:] if len(low) else near_low[:1]
        else:  # going down: leave the top last, reach the bottom first
            high, low = near_high[near_high < near_low[0]], near_low[:1]
            high = high[-1:] if len(high) else near_high[:1]
        low, high = int(low[0]), int(high[0])
        a, b = min(low, high), max(low, high)
        if (b > a and z[high] - z[low] >= params.stair_min_rise_m
                and np.median(steps.length[a + 1:b + 1]) <= params.stair_max_step_m):
            flights.append((low, high))
    return flights


def recognise(steps: Steps, params: ActionParams = ActionParams(),
              thigh_inclination: np.ndarray | None = None) -> np.ndarray:
    """One action label per step (object array of str).

    ``thigh_inclination`` (S,) is the thigh angle from vertical during each stance, in degrees, when a
    thigh sensor exists; without it sitting cannot be told from standing.
    """
    labels = np.full(len(steps), "", dtype=object)
    long_stance = steps.stance >= params.still_min_s
    labels[long_stance] = "still"
    if thigh_inclination is not None:
        sit = (np.asarray(thigh_inclination) > params.sit_angle_deg) & (steps.stance >= params.sit_min_s)
        labels[sit] = "sit"
    for low, high in stair_flights(steps, params):
        labels[low] = "stair_low"
        labels[high] = "stair_high"
    return labels

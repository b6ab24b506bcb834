"""Zero-velocity (stance) and rest detection for a foot-mounted IMU, relative to each recording's own levels.

All functions take ``acc`` (N, 3) in m/s² and ``gyro`` (N, 3) in rad/s and are vectorised. The
detector statistic (SHOE/GLRT or ARED) spans several decades between a foot at rest and a swing; no
threshold here is an absolute level of it (those differ between sensors, wearers and gaits):

The recording's **stance floor** is the median of the statistic's minima over the windows of
``span_s`` that hold a swing (each also holds a stance; a swing is above Otsu's split of the log
statistic, so standing still does not lower the floor); the **zero-velocity level** is
``zupt_factor`` × that floor.

1. **Stance phases** (one per step): the statistic below ``phase_fraction`` of the way, on a log
   scale, from its local minimum to its local maximum over ``span_s`` (stance and swing of the
   surrounding strides), and always below the zero-velocity level (so standing still with no swing
   nearby stays one stance); gaps shorter than ``min_swing_s`` are closed (a foot does not
   swing in less).
2. **Zero-velocity samples** (the ZUPTs) inside the stance phases: below the zero-velocity level,
   raised where the local levels are higher (``zupt_fraction`` of the local log range, up to 10× the
   level: running).
3. **Rest** (ZARU, and ZUPT too): where the gyroscope's windowed σ is within ``rest_factor`` × its
   own noise floor (the recording's quietest 0.5 %), inside stances of at least ``rest_min_s``.
   Such quiet samples are stance too: standing still is one stance whatever the statistic's noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d, uniform_filter1d

from h4lo.params import Params, param

GRAVITY = 9.8


def _window_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Centred moving mean along axis 0 (edges use the nearest value)."""
    return uniform_filter1d(np.asarray(x, float), size=window, axis=0, mode="nearest")


def shoe(acc: np.ndarray, gyro: np.ndarray, window: int = 3, sigma_a: float = 0.01,
         sigma_g: float = 0.1 * np.pi / 180, g: float = GRAVITY) -> np.ndarray:
    """SHOE (stance hypothesis optimal) GLRT statistic of Skog et al. per sample (lower = stiller).

    T_k = 1/W Σ_window ( ||a_j − g·ā/||ā|| ||² / σ_a² + ||ω_j||² / σ_g² ), over a centred window.
    """
    acc = np.asarray(acc, float)
    gyro = np.asarray(gyro, float)
    mean_a = _window_mean(acc, window)
    mean_sq = _window_mean(np.einsum("ij,ij->i", acc, acc), window)
    # 1/W Σ ||a_j − g u||² = mean||a||² − 2 g |ā| + g²  (u = ā/|ā|)
    acc_term = mean_sq - 2.0 * g * np.linalg.norm(mean_a, axis=1) + g * g
    gyro_term = _window_mean(np.einsum("ij,ij->i", gyro, gyro), window)
    return np.maximum(acc_term, 0.0) / sigma_a**2 + np.maximum(gyro_term, 0.0) / sigma_g**2


def ared(gyro: np.ndarray, window: int = 3) -> np.ndarray:
    """ARED (angular rate energy) statistic: the windowed mean of ||ω||² in (rad/s)²."""
    gyro = np.asarray(gyro, float)
    return np.maximum(_window_mean(np.einsum("ij,ij->i", gyro, gyro), window), 0.0)


def adaptive_threshold(stat: np.ndarray, rate_hz: float, span_s: float, fraction: float,
                       low: float | np.ndarray, high: float | np.ndarray = np.inf) -> np.ndarray:
    """``fraction`` of the way, on a log scale, from the local minimum to the local maximum of
    ``stat`` over a centred window of ``span_s`` seconds, clipped to [low, high]."""
    size = max(3, int(round(span_s * rate_hz)))
    log_stat = np.log(np.maximum(stat, 1e-300))
    lo = minimum_filter1d(log_stat, size=size, mode="nearest")
    hi = maximum_filter1d(log_stat, size=size, mode="nearest")
    return np.clip(np.exp(lo + fraction * (hi - lo)), low, high)


def otsu_split(stat: np.ndarray, bins: int = 256) -> float:
    """The level between the low and the high mode of ``stat`` (Otsu's threshold of its logarithm)."""
    counts, edges = np.histogram(np.log(np.maximum(stat, 1e-300)), bins)
    centres = 0.5 * (edges[1:] + edges[:-1])
    w0 = np.cumsum(counts)[:-1].astype(float)
    w1 = counts.sum() - w0
    s0 = np.cumsum(counts * centres)[:-1]
    m0 = s0 / np.maximum(w0, 1)
    m1 = (np.sum(counts * centres) - s0) / np.maximum(w1, 1)
    return float(np.exp(edges[1:-1][int(np.argmax(w0 * w1 * (m0 - m1) ** 2))]))


def stance_floor(stat: np.ndarray, rate_hz: float, span_s: float) -> float:
    """The recording's typical stance level while walking: the median of the statistic's minima over
    the windows of ``span_s`` that hold a swing (their maximum above Otsu's split of the statistic);
    standing still does not count, unless the recording never swings."""
    size = max(3, int(round(span_s * rate_hz)))
    stat = np.asarray(stat, float)
    lo = minimum_filter1d(stat, size=size, mode="nearest")
    walking = maximum_filter1d(stat, size=size, mode="nearest") > otsu_split(stat)
    return float(np.median(lo[walking] if walking.any() else lo))


def runs(flags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start (inclusive) and end (exclusive) indices of the runs of True in ``flags``."""
    f = np.concatenate([[False], np.asarray(flags, bool), [False]])
    d = np.diff(f.astype(np.int8))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def close_gaps(flags: np.ndarray, min_gap: int) -> np.ndarray:
    """``flags`` with every gap shorter than ``min_gap`` samples between two runs filled."""
    out = np.array(flags, bool)
    starts, ends = runs(out)
    short = (starts[1:] - ends[:-1]) < min_gap
    for a, b in zip(ends[:-1][short], starts[1:][short]):  # one iteration per filled gap
        out[a:b] = True
    return out


def moving_std(x: np.ndarray, window: int) -> np.ndarray:
    """Per-sample standard deviation of (N, 3) ``x`` over a centred window (RMS over the axes)."""
    mean = _window_mean(x, window)
    var = _window_mean(x * x, window) - mean * mean
    return np.sqrt(np.maximum(var, 0.0).mean(axis=1))


@dataclass(frozen=True)
class DetectorParams(Params):
    """Stance, zero-velocity and rest detection (all levels relative to the recording's own)."""

    statistic: str = param("shoe", "shoe (GLRT) or ared (angular rate energy)", choices=("shoe", "ared"))
    window: int = param(9, "statistic window, samples", ge=1)
    sigma_a: float = param(0.01, "SHOE accelerometer weight σ_a, m/s² (only its ratio to σ_g matters)", gt=0)
    sigma_g_deg: float = param(0.1, "SHOE gyroscope weight σ_g, deg/s", gt=0)
    span_s: float = param(1.5, "local window of the stance and swing levels, s", gt=0)
    phase_fraction: float = param(0.4, "stance phases: below this far (log scale) from the local stance to swing level",
                                  gt=0, lt=1)
    min_swing_s: float = param(0.4, "a gap in a stance shorter than this is no swing, s", ge=0)
    zupt_factor: float = param(1.5, "zero velocity: below this × the recording's stance floor", gt=0)
    zupt_fraction: float = param(0.1, "... or this far (log scale) from the local stance to swing level, if higher",
                                 gt=0, lt=1)
    rest_min_s: float = param(1.0, "rest (zero angular rate): stances at least this long, s", gt=0)
    rest_factor: float = param(1.5, "... where the gyroscope's σ is below this × its noise floor", gt=0)


def statistic(acc: np.ndarray, gyro: np.ndarray, params: DetectorParams = DetectorParams()) -> np.ndarray:
    """The detector statistic of ``params`` per sample (lower = stiller)."""
    if params.statistic == "shoe":
        return shoe(acc, gyro, params.window, params.sigma_a, np.radians(params.sigma_g_deg))
    return ared(gyro, params.window)


@dataclass
class Detection:
    """Per-sample flags of one recording (see the module docstring)."""

    zv: np.ndarray        # zero velocity (the ZUPT samples; every rest sample is one)
    stance: np.ndarray    # stance phases, one run per step
    rest: np.ndarray      # at rest (the ZARU samples)
    gyro_noise: float     # the gyroscope's noise σ at rest, rad/s


def detect(acc: np.ndarray, gyro: np.ndarray, rate_hz: float, params: DetectorParams = DetectorParams()) -> Detection:
    """Zero velocity, stance phases and rest of a recording."""
    p = params
    stat = statistic(acc, gyro, p)
    quiet, noise = quiet_gyro(gyro, rate_hz, p.rest_factor)
    level = p.zupt_factor * stance_floor(stat, rate_hz, p.span_s)
    phase_thr = adaptive_threshold(stat, rate_hz, p.span_s, p.phase_fraction, level)
    stance = close_gaps((stat < phase_thr) | quiet, int(round(p.min_swing_s * rate_hz)))
    starts, ends = runs(stance)
    long_runs = (ends - starts) >= p.rest_min_s * rate_hz
    rest = quiet & _in_runs(starts[long_runs], ends[long_runs], len(stat))
    zupt_thr = adaptive_threshold(stat, rate_hz, p.span_s, p.zupt_fraction, level, 10.0 * level)
    return Detection(stance & (stat <= zupt_thr) | rest, stance, rest, noise)


def _in_runs(starts: np.ndarray, ends: np.ndarray, n: int) -> np.ndarray:
    """Flags of length ``n``, True inside the runs [starts, ends)."""
    edges = np.zeros(n + 1, np.int64)
    np.add.at(edges, starts, 1)
    np.add.at(edges, ends, -1)
    return np.cumsum(edges[:-1]) > 0


def quiet_gyro(gyro: np.ndarray, rate_hz: float, factor: float, window_s: float = 0.5) -> tuple[np.ndarray, float]:
    """Samples whose angular rate is within ``factor`` × the gyroscope's own noise, and that noise σ.

    The noise σ (rad/s) is the lowest windowed standard deviation of the angular rate in the recording
    (its 0.5th percentile over ``window_s``): the sensor's noise floor, from the data."""
    sd = moving_std(np.asarray(gyro, float), max(3, int(round(window_s * rate_hz))))
    noise = float(np.percentile(sd, 0.5))
    return sd <= factor * noise, noise

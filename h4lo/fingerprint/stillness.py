"""Whether the wearer is still, from the wearable's accelerometer (on the session clock).

A sample is still when the variance of ``|a|`` over a short centred window (``WINDOW_S``) passes a
chi-square test against the accelerometer's noise variance at level ``LEVEL``. The noise variance
is estimated from the data itself: the quietest windows' variance (their ``QUIET_QUANTILE``
quantile, scaled by the chi-square quantile it corresponds to), so a noisier device or a wearer
who is never quite motionless sets its own level. A step's probability of being still is the share
of the accelerometer samples in it that are.
"""
from __future__ import annotations

import numpy as np

WINDOW_S = 1.0          # s, the window of the variance test
LEVEL = 0.01            # the test's false-alarm rate: a still window fails it this often
QUIET_QUANTILE = 0.05   # the quantile of the window variances read as still (the noise level)


def window_variance(x: np.ndarray, n: int) -> np.ndarray:
    """The variance of ``x`` over a centred window of ``n`` samples (shorter at the ends)."""
    c1, c2 = np.r_[0.0, np.cumsum(x)], np.r_[0.0, np.cumsum(x * x)]
    i = np.arange(len(x))
    lo, hi = np.maximum(i - n // 2, 0), np.minimum(i + n // 2 + 1, len(x))
    m = hi - lo
    return np.maximum(c2[hi] - c2[lo] - (c1[hi] - c1[lo]) ** 2 / m, 0.0) / np.maximum(m - 1, 1)


def still_samples(t: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """Per accelerometer sample (times ``t``, ``acc (N, 3)``): whether the window around it is still."""
    from scipy.stats import chi2

    mag = np.linalg.norm(np.asarray(acc, float), axis=1)
    if len(mag) < 3:
        return np.zeros(len(mag), bool)
    rate = 1.0 / max(float(np.median(np.diff(t))), 1e-6)
    n = max(3, int(round(WINDOW_S * rate)))
    var = window_variance(mag, n)
    dof = n - 1
    noise = np.quantile(var, QUIET_QUANTILE) * dof / chi2.ppf(QUIET_QUANTILE, dof)
    return var * dof <= noise * chi2.ppf(1.0 - LEVEL, dof)


def still_probability(t_acc: np.ndarray, still: np.ndarray, t_obs: np.ndarray) -> np.ndarray:
    """Per observation (times ``t_obs``, sorted): the share of the still accelerometer samples
    since the previous observation (for the first, the nearest sample); a step without a sample
    takes its nearest sample's verdict, and one outside the accelerometer's span 0."""
    t_acc, t_obs = np.asarray(t_acc, float), np.asarray(t_obs, float)
    if len(t_acc) < 2 or len(t_obs) == 0:
        return np.zeros(len(t_obs))
    cum = np.r_[0.0, np.cumsum(still)]
    hi = np.searchsorted(t_acc, t_obs, side="right")
    lo = np.minimum(np.r_[hi[0], hi[:-1]], hi)   # a new tag's sequence may start earlier: its first step counts none
    count = hi - lo
    nearest = np.clip(np.searchsorted(t_acc, t_obs), 1, len(t_acc) - 1)
    nearest = np.where(np.abs(t_acc[nearest - 1] - t_obs) < np.abs(t_acc[nearest] - t_obs), nearest - 1, nearest)
    out = np.where(count > 0, (cum[hi] - cum[lo]) / np.maximum(count, 1), still[nearest].astype(float))
    inside = (t_obs >= t_acc[0]) & (t_obs <= t_acc[-1])
    return np.where(inside, out, 0.0)

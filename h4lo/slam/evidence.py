"""How strongly a scan favours one pose over another on the same submap.

A scan's points are not independent evidence: neighbouring points along a wall move together, so
their misfits are correlated along the scan. The evidence for pose b over pose a is the paired
difference of the points' cell probabilities under the two poses, over the points that fall on
observed cells under both (a point moved into or out of never-observed space says nothing about
which pose is right), with its standard error from the effective number of independent points
(Geyer's initial positive sequence over the differences in bearing order). As a log Bayes factor
that is ``z |z| / 2`` (the likelihood ratio of a Gaussian mean shift of ``z`` standard errors), to
be weighed against the prior's ``(m_b² - m_a²) / 2`` of Mahalanobis distances from the odometry.
"""

from __future__ import annotations

import numpy as np

from h4lo.geometry import transform_points
from h4lo.slam.grid import ProbabilityGrid


def effective_size(x: np.ndarray) -> float:
    """Effective number of independent values in the series ``x`` (Geyer's initial positive
    sequence estimator of its autocorrelation time; ``len(x)`` for white noise, fewer when
    neighbours are correlated)."""
    n = len(x)
    dev = np.asarray(x, float) - np.mean(x)
    var = float(dev @ dev) / max(n, 1)
    if n < 4 or var <= 0:
        return float(n)
    spectrum = np.fft.rfft(dev, 2 * n)
    auto = np.fft.irfft(spectrum * np.conj(spectrum))[:n] / (n * var)
    pairs = auto[: n - n % 2].reshape(-1, 2).sum(axis=1)
    positive = np.flatnonzero(pairs <= 0)
    kept = pairs[: positive[0]] if len(positive) else pairs
    return n / max(2.0 * kept.sum() - 1.0, 1.0)


def match_evidence(grid: ProbabilityGrid, points: np.ndarray, pose_a: np.ndarray, pose_b: np.ndarray) -> float:
    """Log Bayes factor of sensor-frame ``points`` seen from ``pose_b`` rather than ``pose_a`` on
    ``grid`` (positive: b fits better), from the points on cells observed under both poses."""
    prob_a, known_a = grid.lookup(transform_points(pose_a, points))
    prob_b, known_b = grid.lookup(transform_points(pose_b, points))
    both = known_a & known_b
    order = np.argsort(np.arctan2(points[both, 1], points[both, 0]))
    diff = (prob_b - prob_a)[both][order]
    if len(diff) < 2:
        return 0.0
    var = float(np.var(diff))
    if var <= 0:
        return 0.0
    z = float(np.mean(diff)) / np.sqrt(var / effective_size(diff))
    return 0.5 * z * abs(z)

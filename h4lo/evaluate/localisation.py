"""Localisation error statistics: mean, median, p75, p90, RMSE, CE95, max and the error CDF."""
from __future__ import annotations

import re

import numpy as np

from h4lo.errors import H4loError

LOCALISATION = "localisation"  # the derived/ folder of a session's localisation


def localisation_stage(name: str | None = None) -> str:
    """The ``derived/`` folder of a localisation: ``localisation``, or ``localisation-NAME`` for a
    named one (``h4lo localise --name NAME``), so that several models' results sit side by side."""
    if not name:
        return LOCALISATION
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}", name):
        raise H4loError(f"--name {name!r}: expected up to 64 letters, digits and . _ + - (starting with a "
                        f"letter or digit)")
    return f"{LOCALISATION}-{name}"


def position_errors(est_xy: np.ndarray, true_xy: np.ndarray) -> np.ndarray:
    """Euclidean errors (m) between estimated and true positions ``(N, 2)``."""
    return np.linalg.norm(np.asarray(est_xy, float) - np.asarray(true_xy, float), axis=1)


def error_stats(errors: np.ndarray, cdf_points: int = 101) -> dict:
    """Statistics of the finite ``errors`` (m) as in ``evaluation.json``: ``n mean median p75 p90
    rmse ce95 max`` (CE95: the radius holding 95 % of the errors) and ``cdf`` = ``[[error_m, fraction], ...]`` at ``cdf_points`` evenly spaced
    fractions from 0 to 1."""
    e = np.asarray(errors, float)
    e = np.sort(e[np.isfinite(e)])
    if e.size == 0:
        return {"n": 0, "mean": None, "median": None, "p75": None, "p90": None, "rmse": None,
                "ce95": None, "max": None, "cdf": []}
    q = np.linspace(0.0, 1.0, cdf_points)
    return {"n": int(e.size), "mean": float(e.mean()), "median": float(np.median(e)),
            "p75": float(np.percentile(e, 75)), "p90": float(np.percentile(e, 90)),
            "rmse": float(np.sqrt(np.mean(e ** 2))), "ce95": float(np.percentile(e, 95)), "max": float(e[-1]),
            "cdf": [[round(float(v), 4), round(float(f), 4)] for v, f in zip(np.quantile(e, q), q)]}


def segment_distance(pts: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance (m) of each point ``(N, 2)`` to the nearest of the segments ``(K, 4)``
    ``x0 y0 x1 y1`` (the cross-track error to a reference path)."""
    p = np.asarray(pts, float)[:, None, :]
    a = np.asarray(segments, float)[None, :, :2]
    b = np.asarray(segments, float)[None, :, 2:]
    ab = b - a
    L2 = np.maximum(np.sum(ab * ab, axis=2), 1e-18)
    w = np.clip(np.sum((p - a) * ab, axis=2) / L2, 0.0, 1.0)
    d = np.linalg.norm(p - (a + w[..., None] * ab), axis=2)
    return d.min(axis=1)

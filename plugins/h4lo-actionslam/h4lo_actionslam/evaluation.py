"""Scores of foot-IMU dead reckoning against annotated walks: stride detection and per-stride error."""

from __future__ import annotations

import numpy as np

from .zupt import runs


def stride_scores(stance: np.ndarray, stride_index: np.ndarray, tolerance: int) -> dict:
    """Detected stance phases against annotated stride ends (sample indices).

    An annotation is found when a stance phase, not yet matched, holds it within ``tolerance``
    samples (the annotations mark the end of a stance: the foot about to lift); each phase matches
    at most one annotation. Precision = matched phases / phases, recall = matched / annotations.
    """
    starts, ends = runs(stance)
    used = np.zeros(len(starts), bool)
    found = 0
    for i in np.asarray(stride_index):  # one iteration per annotated stride
        hit = np.flatnonzero((starts - tolerance <= i) & (i < ends + tolerance) & ~used)
        if len(hit):
            used[hit[0]] = True
            found += 1
    return {"found": found, "annotated": len(stride_index), "detected": len(starts)}


def f1_score(found: int, annotated: int, detected: int) -> dict:
    """Precision, recall and F1 from the counts of :func:`stride_scores` (summed over walks)."""
    precision = found / detected if detected else 0.0
    recall = found / annotated if annotated else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"precision": precision, "recall": recall, "f1": f1}


def heading_fit(est: np.ndarray, truth: np.ndarray, k: int = 3) -> float:
    """Rotation (rad) that best turns the estimated strides 1..k (from the start) onto the truth's."""
    p, g = est - est[0], truth - truth[0]
    da = np.arctan2(g[1:k + 1, 1], g[1:k + 1, 0]) - np.arctan2(p[1:k + 1, 1], p[1:k + 1, 0])
    return float(np.angle(np.mean(np.exp(1j * da))))


def stride_errors(est: np.ndarray, truth: np.ndarray, angle: float | None = None) -> dict:
    """Per-stride horizontal errors after moving ``est`` (S, 2) to the truth's start and rotating it by
    ``angle`` (default: fitted on its own first 3 strides): mean, final, final as % of the distance."""
    a = heading_fit(est, truth) if angle is None else angle
    c, s = np.cos(a), np.sin(a)
    aligned = (est - est[0]) @ np.array([[c, s], [-s, c]]) + truth[0]
    e = np.linalg.norm(aligned - truth, axis=1)
    distance = float(np.linalg.norm(np.diff(truth, axis=0), axis=1).sum())
    return {"mean": float(e.mean()), "final": float(e[-1]), "final_pct": float(100 * e[-1] / distance),
            "distance": distance}

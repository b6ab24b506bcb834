"""Scores of foot-IMU dead reckoning against annotated walks: stride detection and per-stride error."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .deadreckoning import dead_reckon
from .ins import InsParams
from .zupt import Detection, DetectorParams, runs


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


@dataclass
class AnnotatedWalk:
    """A recorded walk with annotated stride ends (sample indices) and, if known, their positions."""

    name: str
    t: np.ndarray
    acc: np.ndarray
    gyro: np.ndarray
    strides: np.ndarray
    truth: np.ndarray | None = None    # (S, 2) footprint of each stride, m


def walk_errors(walk: AnnotatedWalk, detector: DetectorParams, ins: InsParams, found: Detection | None = None) -> dict:
    """Dead reckoning of ``walk`` (with the detection ``found``, if given): its per-stride errors (the
    INS position at each annotated stride sample, see :func:`stride_errors`) and its stride counts."""
    track = dead_reckon(walk.t, walk.acc, walk.gyro, detector, ins, walk.name, found)
    counts = stride_scores(track.stance, walk.strides, tolerance=int(round(0.1 * track.info["rate_hz"])))
    if walk.truth is None:
        return counts
    est = track.ins.position[np.clip(walk.strides - track.start, 0, None), :2]
    return {**stride_errors(est, walk.truth), **counts}

"""Fingerprints plugin ``knn``: weighted k nearest neighbours in signal space, the baseline.

Each state's mean RSS vector (the radio map) is a reference fingerprint. The distance of an
observation to a state is the RMS difference over the access points the observation heard (a
missing access point is left out, not imputed); the estimate is the mean of the ``k`` nearest
states' centres, weighted by 1 / (distance + 1 dB).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.fingerprint.base import FingerprintPlugin
from h4lo.params import Params, param
from h4lo.fingerprint.model import RadioMap, explained, mahalanobis2


@dataclass
class KnnParams(Params):
    """Parameters of the ``knn`` fingerprints plugin."""

    k: int = param(3, "neighbours averaged", ge=1)
    bin_s: float = param(1.0 / 3.0, "observation bin (s), as for hmm", gt=0)
    split_rx: bool = param(True, "each receiver of an access point (rss column rx) is its own channel")
    std_floor: float = param(5.0, "radio map std floor (dB; used for the explained-data check only)", gt=0)
    shrinkage: float = param(3.0, "radio map shrinkage weight (samples)", ge=0)
    weighted: bool = param(True, "weight neighbours by 1 / (distance + 1 dB); else equal weights")
    z_max: float = param(4.0, "unexplained when every state is further than this RMS z", gt=0)
    folds: int = param(5, "time blocks of the self-evaluation in the pipeline stage", ge=2)


def knn_distances(obs: np.ndarray, rm: RadioMap) -> np.ndarray:
    """RMS RSS difference (dB) over heard access points, ``(B, S)``."""
    M = np.isfinite(obs)
    o = np.where(M, obs, 0.0)
    d2 = (o * o).sum(axis=1, keepdims=True) - 2.0 * o @ rm.mean.T + M.astype(float) @ (rm.mean ** 2).T
    return np.sqrt(np.maximum(d2, 0.0) / np.maximum(M.sum(axis=1, keepdims=True), 1))


class KnnFingerprints(FingerprintPlugin, name="knn"):
    """Fingerprints plugin ``knn``."""

    Params = KnnParams

    def infer(self, rss: np.ndarray, dt, new_seq, rm: RadioMap, params: KnnParams) -> dict:
        """Weighted k-nearest-state estimates for observations ``rss (B, A)`` (no time model)."""
        d = knn_distances(rss, rm)
        k = min(params.k, rm.n_states)
        nn = np.argpartition(d, k - 1, axis=1)[:, :k]
        dn = np.take_along_axis(d, nn, axis=1)
        w = 1.0 / (dn + 1.0) if params.weighted else np.ones_like(dn)
        w /= w.sum(axis=1, keepdims=True)
        xy = np.einsum("bk,bkd->bd", w, rm.centres[nn])
        top = np.argmax(w, axis=1)
        state = nn[np.arange(len(nn)), top]
        d2, n_heard = mahalanobis2(rss, rm)
        return {"x": xy[:, 0], "y": xy[:, 1], "state": state, "floor": rm.floor[state],
                "p": w[np.arange(len(w)), top], "explained": explained(d2, n_heard, params.z_max)}

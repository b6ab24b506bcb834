"""Fingerprints plugin ``knn``: weighted k nearest neighbours in signal space, the baseline.

Each state's mean RSS vector (the radio map) is a reference fingerprint. The distance of an
observation to a state is the RMS difference over the access points the observation heard (a
missing access point is left out, not imputed: ``missing = "ignore"``), or (``"floor"``, as
UJIIndoorLoc codes "not heard") over every access point of the model with a missing one read
as ``not_heard_dbm`` and each state's fingerprint the expected reading ``p·mean + (1 - p)·floor``
(``p``: the state's probability of hearing the access point); the estimate is the mean of the
``k`` nearest states' centres, weighted by 1 / (distance + 1 dB), on the floor of the nearest.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.fingerprint.base import FingerprintPlugin
from h4lo.params import Params, param
from h4lo.fingerprint.model import CHUNK, RadioMap, emission_loglik, explained


@dataclass
class KnnParams(Params):
    """Parameters of the ``knn`` fingerprints plugin."""

    k: int = param(3, "neighbours averaged", ge=1)
    bin_s: float = param(1.0 / 3.0, "observation bin (s), as for hmm", gt=0)
    split_rx: bool = param(True, "each receiver of an access point (rss column rx) is its own channel")
    std_floor: float = param(5.0, "radio map std floor (dB; used for the explained-data check only)", gt=0)
    shrinkage: float = param(3.0, "radio map shrinkage weight (samples)", ge=0)
    weighted: bool = param(True, "weight neighbours by 1 / (distance + 1 dB); else equal weights")
    missing: str = param("ignore", "a missing AP: ignore (left out of the distance) or floor (read as "
                         "not_heard_dbm)", choices=("ignore", "floor"))
    not_heard_dbm: float = param(-100.0, "missing=floor: the reading of an AP not heard (dBm)")
    z_max: float = param(4.0, "unexplained when every state is further than this RMS z", gt=0)
    folds: int = param(5, "time blocks of the self-evaluation in the pipeline stage", ge=2)


def knn_distances(obs: np.ndarray, rm: RadioMap, missing: str = "ignore",
                  not_heard_dbm: float = -100.0) -> np.ndarray:
    """RMS RSS difference (dB) ``(B, S)`` over the heard access points (``missing = "ignore"``) or
    over all of them with a missing reading as ``not_heard_dbm`` (``"floor"``)."""
    out = np.empty((len(obs), rm.n_states))
    if missing == "floor":
        p = rm.p_heard if rm.p_heard is not None else np.ones_like(rm.mean)
        ref = p * rm.mean + (1.0 - p) * not_heard_dbm
    for lo in range(0, len(obs), CHUNK):
        x = obs[lo:lo + CHUNK]
        if missing == "floor":
            o = np.where(np.isfinite(x), x, not_heard_dbm)
            d2 = (o * o).sum(axis=1, keepdims=True) - 2.0 * o @ ref.T + (ref ** 2).sum(axis=1)[None, :]
            out[lo:lo + CHUNK] = np.sqrt(np.maximum(d2, 0.0) / max(x.shape[1], 1))
            continue
        M = np.isfinite(x)
        o = np.where(M, x, 0.0)
        d2 = (o * o).sum(axis=1, keepdims=True) - 2.0 * o @ rm.mean.T + M.astype(float) @ (rm.mean ** 2).T
        out[lo:lo + CHUNK] = np.sqrt(np.maximum(d2, 0.0) / np.maximum(M.sum(axis=1, keepdims=True), 1))
    return out


class KnnFingerprints(FingerprintPlugin, name="knn"):
    """Fingerprints plugin ``knn``."""

    Params = KnnParams

    def infer(self, rss: np.ndarray, dt, new_seq, rm: RadioMap, params: KnnParams, still=None) -> dict:
        """Weighted k-nearest-state estimates for observations ``rss (B, A)`` (no time model:
        ``dt``, ``new_seq`` and ``still`` unused)."""
        d = knn_distances(rss, rm, params.missing, params.not_heard_dbm)
        k = min(params.k, rm.n_states)
        nn = np.argpartition(d, k - 1, axis=1)[:, :k]
        dn = np.take_along_axis(d, nn, axis=1)
        w = 1.0 / (dn + 1.0) if params.weighted else np.ones_like(dn)
        top = np.argmax(w, axis=1)
        state = nn[np.arange(len(nn)), top]
        # Neighbours on another floor than the nearest one do not pull the position across floors.
        w = np.where(rm.floor[nn] == rm.floor[state][:, None], w, 0.0)
        w /= w.sum(axis=1, keepdims=True)
        xy = np.einsum("bk,bkd->bd", w, rm.centres[nn])
        _, best, n_heard = emission_loglik(rss, rm, "ignore")
        return {"x": xy[:, 0], "y": xy[:, 1], "state": state, "floor": rm.floor[state],
                "p": w[np.arange(len(w)), top], "explained": explained(best, n_heard, params.z_max)}

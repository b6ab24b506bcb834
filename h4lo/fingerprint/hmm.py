"""Fingerprints plugin ``hmm``: a hidden Markov model over location states.

Emissions: per state and access point Gaussians (:mod:`h4lo.fingerprint.model`), with a missing
access point marginalised out. Transitions: from a state, stay with probability
``stay ** (dt / bin_s)``, otherwise move to one of its adjacent states (uniformly); on top, with
probability ``1 - (1 - jump) ** (dt / bin_s)``, jump anywhere according to the occupancy prior
(this makes long gaps forget the past and stops a wrong track from locking in). Initial
distribution: training occupancy. Inference: scaled forward-backward posteriors (posterior-mean
and MAP estimates) and Viterbi, over the sparse adjacency (cost per step ~ number of edges).

``engine = "hmmlearn"`` runs the same model through hmmlearn's dense forward-backward and Viterbi
(with the emission log-likelihood supplied, since hmmlearn has no missing-data support), assuming
a constant step ``bin_s``; it is exact for evenly spaced observations and is quadratic in the
number of states.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.fingerprint.base import FingerprintPlugin
from h4lo.params import Params, param
from h4lo.fingerprint.model import (LabelledSums, RadioMap, emission_loglik, explained, neighbour_matrix,
                                    radio_map_from_sums)
from h4lo.states.files import States


@dataclass
class HmmParams(Params):
    """Parameters of the ``hmm`` fingerprints plugin."""

    bin_s: float = param(1.0 / 3.0, "observation bin (s): RSS rows of one tag within a bin form one vector", gt=0)
    split_rx: bool = param(True, "each receiver of an access point (rss column rx) is its own channel")
    std_floor: float = param(5.0, "smallest RSS standard deviation per state and AP (dB)", gt=0)
    shrinkage: float = param(3.0, "weight (in samples) of the neighbour prior on each state's mean/var", ge=0)
    stay: float = param(0.5, "probability of staying in a state over one bin", ge=0, lt=1)
    jump: float = param(0.002, "probability of a jump anywhere (occupancy prior) over one bin", gt=0, lt=1)
    smooth_m: float = param(0.0, "prior of unmeasured states by kernel regression over space, length scale (m; 0 = off)", ge=0)
    trend_var: float = param(1.0, "scale of the path-loss residual variance in the prior of unmeasured states", ge=0)
    estimate: str = param("mean", "estimates.csv position: mean (posterior mean), map or viterbi",
                          choices=("mean", "map", "viterbi"))
    z_max: float = param(4.0, "an observation further than this RMS z from every state is unexplained", gt=0)
    engine: str = param("sparse", "sparse (own, any spacing) or hmmlearn (dense, constant step)",
                        choices=("sparse", "hmmlearn"))
    folds: int = param(5, "time blocks of the self-evaluation in the pipeline stage", ge=2)


@dataclass
class Transitions:
    """The transition model's pieces; ``a``, ``m``, ``eps`` per step (step 0 unused)."""

    move: object               # (S, S) CSR, row i: 1/deg_i on each neighbour
    isolated: np.ndarray       # (S,) bool: no neighbour, moving mass stays
    prior: np.ndarray          # (S,) occupancy prior
    a: np.ndarray              # (T,) self probability (non-isolated)
    m: np.ndarray              # (T,) total move probability
    eps: np.ndarray            # (T,) jump probability

    def dense(self, t: int) -> np.ndarray:
        """The full (S, S) matrix of step ``t`` (for tests and the hmmlearn engine)."""
        S = len(self.prior)
        A = self.m[t] * self.move.toarray()
        A[np.diag_indices(S)] += self.a[t] + self.m[t] * self.isolated
        return A + self.eps[t] * self.prior[None, :]


def transitions(rm: RadioMap, dt: np.ndarray, new_sequence: np.ndarray, stay: float, jump: float,
                bin_s: float) -> Transitions:
    """Per-step transition pieces for steps with spacing ``dt`` (T,); a step that starts a new
    sequence (another tag) resets to the prior."""
    S = rm.n_states
    N = neighbour_matrix(S, rm.adjacency)
    deg = np.asarray(N.sum(axis=1)).ravel()
    move = N.multiply(1.0 / np.maximum(deg, 1.0)[:, None]).tocsr()
    steps = np.maximum(np.asarray(dt, float), 0.0) / bin_s
    eps = 1.0 - (1.0 - jump) ** steps
    eps = np.where(new_sequence, 1.0, eps)
    st = stay ** steps
    prior = (rm.occupancy + 1.0) / (rm.occupancy + 1.0).sum()
    return Transitions(move, deg == 0, prior, (1.0 - eps) * st, (1.0 - eps) * (1.0 - st), eps)


def forward_backward(ll: np.ndarray, tr: Transitions) -> tuple[np.ndarray, float]:
    """Posterior state probabilities ``(T, S)`` and the total log-likelihood (scaled recursions)."""
    T, S = ll.shape
    shift = ll.max(axis=1, keepdims=True)
    b = np.exp(ll - shift)
    moveT = tr.move.T.tocsr()
    iso = tr.isolated.astype(float)
    alpha = np.empty((T, S))
    c = np.empty(T)
    x = tr.prior * b[0]
    c[0] = x.sum()
    alpha[0] = x / c[0]
    for t in range(1, T):
        p = alpha[t - 1]
        pred = (tr.a[t] + tr.m[t] * iso) * p + tr.m[t] * (moveT @ p) + tr.eps[t] * tr.prior
        x = pred * b[t]
        c[t] = x.sum()
        alpha[t] = x / c[t]
    beta = np.empty((T, S))
    beta[-1] = 1.0
    for t in range(T - 1, 0, -1):
        u = b[t] * beta[t]
        beta[t - 1] = ((tr.a[t] + tr.m[t] * iso) * u + tr.m[t] * (tr.move @ u)
                       + tr.eps[t] * (tr.prior @ u)) / c[t]
    g = alpha * beta
    g /= g.sum(axis=1, keepdims=True)
    return g, float(np.sum(np.log(c)) + shift.sum())


def viterbi(ll: np.ndarray, tr: Transitions) -> np.ndarray:
    """Most likely state sequence ``(T,)`` (log domain, sparse over edges).

    The forward pass keeps every step's scores; backtracking then finds each predecessor among
    the state itself, its neighbours and (by a jump) every state, so no back-pointers are stored."""
    T, S = ll.shape
    coo = tr.move.tocoo()
    order = np.lexsort((coo.row, coo.col))
    src, dst, logw = coo.row[order], coo.col[order], np.log(coo.data[order])
    starts = np.flatnonzero(np.r_[True, dst[1:] != dst[:-1]]) if len(dst) else np.empty(0, np.int64)
    groups = dst[starts] if len(dst) else np.empty(0, np.int64)
    log_prior = np.log(tr.prior)
    iso = tr.isolated
    with np.errstate(divide="ignore"):
        ls, ls_iso = np.log(tr.a), np.log(tr.a + tr.m)
        lm, le = np.log(tr.m), np.log(tr.eps)
    delta = np.empty((T, S))
    delta[0] = log_prior + ll[0]
    for t in range(1, T):
        d = delta[t - 1]
        best = d + ls[t]
        best[iso] = d[iso] + ls_iso[t]
        if len(dst) and tr.m[t] > 0:
            best[groups] = np.maximum(best[groups], lm[t] + np.maximum.reduceat(d[src] + logw, starts))
        if tr.eps[t] > 0:
            best = np.maximum(best, le[t] + d.max() + log_prior)
        delta[t] = best + ll[t]
    path = np.empty(T, dtype=np.int64)
    path[-1] = int(np.argmax(delta[-1]))
    nb = np.split(src, starts[1:]) if len(dst) else []
    nb_of = dict(zip(groups.tolist(), nb))
    wt_of = dict(zip(groups.tolist(), np.split(logw, starts[1:]))) if len(dst) else {}
    for t in range(T - 1, 0, -1):
        j, d = path[t], delta[t - 1]
        cands = [(d[j] + (ls_iso[t] if iso[j] else ls[t]), j)]
        if j in nb_of and tr.m[t] > 0:
            v = d[nb_of[j]] + wt_of[j] + lm[t]
            k = int(np.argmax(v))
            cands.append((v[k], int(nb_of[j][k])))
        if tr.eps[t] > 0:
            i = int(np.argmax(d))
            cands.append((d[i] + le[t] + log_prior[j], i))
        path[t - 1] = max(cands)[1]
    return path


def hmmlearn_infer(ll: np.ndarray, tr: Transitions, lengths: list[int]) -> tuple[np.ndarray, np.ndarray, float]:
    """Posteriors, Viterbi path and log-likelihood from hmmlearn with a fixed model (constant
    step: the transition matrix of step 1 is used throughout)."""
    from hmmlearn.base import BaseHMM

    class _Fixed(BaseHMM):
        def _compute_log_likelihood(self, X):
            return ll[X[:, 0].astype(int)]

        def _check(self):
            pass

    model = _Fixed(n_components=ll.shape[1], init_params="", params="", implementation="scaling")
    model.startprob_ = tr.prior
    step = 1 if len(tr.a) > 1 else 0
    A = tr.dense(step)
    model.transmat_ = A / A.sum(axis=1, keepdims=True)
    X = np.arange(len(ll))[:, None]
    logp, post = model.score_samples(X, lengths=lengths)
    _, path = model.decode(X, lengths=lengths, algorithm="viterbi")
    return post, path.astype(np.int64), float(logp)


class HmmFingerprints(FingerprintPlugin, name="hmm"):
    """Fingerprints plugin ``hmm``."""

    Params = HmmParams

    def fit_sums(self, sums: LabelledSums, states: States, params: HmmParams,
                 ap_pos: np.ndarray | None = None) -> RadioMap:
        """The radio map, with the spatial kernel prior when ``params.smooth_m > 0`` and the
        path-loss residual variance scaled by ``params.trend_var``."""
        return radio_map_from_sums(sums, states.centres, states.floor, states.adjacency, params.std_floor,
                                   params.shrinkage, ap_pos, params.smooth_m, params.trend_var)

    def infer(self, rss: np.ndarray, dt: np.ndarray, new_seq: np.ndarray, rm: RadioMap,
              params: HmmParams) -> dict[str, np.ndarray]:
        """Estimates for observations ``rss (B, A)``: posterior mean/MAP/Viterbi states, ``p``."""
        ll, d2, n_heard = emission_loglik(rss, rm)
        ok = explained(d2, n_heard, params.z_max)
        # An observation without any known access point carries no information.
        ll = np.where((n_heard > 0)[:, None], ll, 0.0)
        tr = transitions(rm, dt, new_seq, params.stay, params.jump, params.bin_s)
        if params.engine == "hmmlearn":
            starts = np.flatnonzero(new_seq)
            starts = np.r_[0, starts[starts > 0]]
            lengths = np.diff(np.r_[starts, len(ll)]).tolist()
            post, path, logp = hmmlearn_infer(ll, tr, lengths)
        else:
            post, logp = forward_backward(ll, tr)
            path = viterbi(ll, tr) if params.estimate == "viterbi" else None
        mean_xy = post @ rm.centres
        map_state = np.argmax(post, axis=1)
        out = {"map_state": map_state, "mean_x": mean_xy[:, 0], "mean_y": mean_xy[:, 1],
               "p_map": post[np.arange(len(post)), map_state], "explained": ok, "loglik": np.array([logp])}
        if path is not None:
            out["viterbi_state"] = path
        chosen = {"mean": map_state, "map": map_state, "viterbi": path}[params.estimate]
        if params.estimate == "mean":
            x, y = mean_xy[:, 0], mean_xy[:, 1]
        else:
            x, y = rm.centres[chosen, 0], rm.centres[chosen, 1]
        out.update(x=x, y=y, state=chosen, p=post[np.arange(len(post)), chosen],
                   floor=rm.floor[chosen])
        return out

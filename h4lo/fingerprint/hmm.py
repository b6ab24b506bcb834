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
    motion: str = param("adjacent", "transitions: adjacent (stay, else move to an adjacent state) or speed "
                        "(Gaussian reach from walking speed x elapsed time over the floor's states)",
                        choices=("adjacent", "speed"))
    speed: float = param(0.0, "motion=speed: walking speed (m/s; 0 = the training positions' 90th percentile); "
                         "the reach after dt s has std sqrt((speed x dt)^2 + spacing^2)", ge=0)
    stay: float = param(0.5, "motion=adjacent: probability of staying in a state over one bin", ge=0, lt=1)
    missing: str = param("ignore", "a missing AP: ignore (marginalised out) or detect (scored by each state's "
                         "probability of hearing it)", choices=("ignore", "detect"))
    jump: float = param(0.002, "probability of a jump anywhere (occupancy prior) over one bin", gt=0, lt=1)
    pool_m: float = param(0.0, "each state pools the training observations around it with Gaussian weights of "
                          "this length (m; 0 = its own only)", ge=0)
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
    """``motion = "adjacent"``: per step, stay with ``a``, move to a neighbour with ``m`` (uniformly),
    jump with ``eps`` by the occupancy prior (step 0 unused)."""

    move: object               # (S, S) CSR, row i: 1/deg_i on each neighbour
    isolated: np.ndarray       # (S,) bool: no neighbour, moving mass stays
    prior: np.ndarray          # (S,) occupancy prior
    a: np.ndarray              # (T,) self probability (non-isolated)
    m: np.ndarray              # (T,) total move probability
    eps: np.ndarray            # (T,) jump probability
    jumps: "Jumps"

    def __post_init__(self) -> None:
        self._moveT = self.move.T.tocsr()
        self._iso = self.isolated.astype(float)
        coo = self._moveT.tocoo()
        order = np.lexsort((coo.col, coo.row))    # by destination (row of move^T), then source
        self._edges = (coo.col[order], coo.row[order], np.log(coo.data[order]))

    def dense(self, t: int) -> np.ndarray:
        """The full (S, S) matrix of step ``t`` (for tests and the hmmlearn engine)."""
        S = len(self.prior)
        A = self.m[t] * self.move.toarray()
        A[np.diag_indices(S)] += self.a[t] + self.m[t] * self.isolated
        return A + self.eps[t] * self.jumps.dense(t)

    def forward(self, p: np.ndarray, t: int) -> np.ndarray:
        """``A_t^T p``: the distribution at step ``t`` from that at ``t - 1``."""
        return ((self.a[t] + self.m[t] * self._iso) * p + self.m[t] * (self._moveT @ p)
                + self.eps[t] * self.jumps.forward(p, t))

    def backward(self, u: np.ndarray, t: int) -> np.ndarray:
        """``A_t u``."""
        return ((self.a[t] + self.m[t] * self._iso) * u + self.m[t] * (self.move @ u)
                + self.eps[t] * self.jumps.backward(u, t))

    def _log_parts(self, t: int):
        with np.errstate(divide="ignore"):
            return np.log(self.a[t]), np.log(self.a[t] + self.m[t]), np.log(self.m[t]), np.log(self.eps[t])

    def best_into(self, d: np.ndarray, t: int) -> np.ndarray:
        """``max_i d[i] + log A_t[i, j]`` for every ``j`` (Viterbi's forward step)."""
        ls, ls_iso, lm, le = self._log_parts(t)
        best = d + np.where(self.isolated, ls_iso, ls)
        src, dst, logw = self._edges
        if len(dst) and self.m[t] > 0:
            starts = np.flatnonzero(np.r_[True, dst[1:] != dst[:-1]])
            best[dst[starts]] = np.maximum(best[dst[starts]], lm + np.maximum.reduceat(d[src] + logw, starts))
        if self.eps[t] > 0:
            best = np.maximum(best, le + self.jumps.best_into(d, t))
        return best

    def best_from(self, d: np.ndarray, t: int, j: int) -> int:
        """``argmax_i d[i] + log A_t[i, j]`` (Viterbi's backtracking)."""
        ls, ls_iso, lm, le = self._log_parts(t)
        cands = [(d[j] + (ls_iso if self.isolated[j] else ls), j)]
        row = self._moveT[j]
        if row.nnz and self.m[t] > 0:
            v = d[row.indices] + np.log(row.data) + lm
            k = int(np.argmax(v))
            cands.append((v[k], int(row.indices[k])))
        if self.eps[t] > 0:
            i = self.jumps.best_from(d, t, j)
            cands.append((d[i] + le + self.jumps.log_target(j, t), i))
        return max(cands)[1]


class Jumps:
    """Where a jump lands: by the occupancy prior over the states of the floor one is on (a
    floor is left only through the transitions' links between floors, so a sequence's floor is
    decided by all of its observations); at the start of a new sequence, anywhere."""

    def __init__(self, prior: np.ndarray, floor: np.ndarray, reset: np.ndarray):
        self.prior = prior
        self.reset = reset
        _, self.group = np.unique(floor, return_inverse=True)
        self.group = self.group.reshape(-1)
        self.n_groups = int(self.group.max()) + 1 if len(self.group) else 0
        self.in_floor = prior / np.bincount(self.group, weights=prior)[self.group]
        self._log_in_floor, self._log_prior = np.log(self.in_floor), np.log(prior)

    def _sum(self, v: np.ndarray) -> np.ndarray:
        return np.bincount(self.group, weights=v, minlength=self.n_groups)[self.group]

    def dense(self, t: int) -> np.ndarray:
        """The (S, S) landing distribution of step ``t`` (row: from)."""
        if self.reset[t]:
            return np.broadcast_to(self.prior, (len(self.prior),) * 2)
        return (self.group[:, None] == self.group[None, :]) * self.in_floor[None, :]

    def forward(self, p: np.ndarray, t: int) -> np.ndarray:
        return self.prior if self.reset[t] else self.in_floor * self._sum(p)

    def backward(self, u: np.ndarray, t: int) -> np.ndarray:
        return np.full(len(u), self.prior @ u) if self.reset[t] else self._sum(self.in_floor * u)

    def best_into(self, d: np.ndarray, t: int) -> np.ndarray:
        """``max_i d[i] + log J[i, j]`` for every ``j``."""
        if self.reset[t]:
            return d.max() + self._log_prior
        top = np.full(self.n_groups, -np.inf)
        np.maximum.at(top, self.group, d)
        return top[self.group] + self._log_in_floor

    def best_from(self, d: np.ndarray, t: int, j: int) -> int:
        if self.reset[t]:
            return int(np.argmax(d))
        on = np.flatnonzero(self.group == self.group[j])
        return int(on[np.argmax(d[on])])

    def log_target(self, j: int, t: int) -> float:
        return float(self._log_prior[j] if self.reset[t] else self._log_in_floor[j])


def transitions(rm: RadioMap, dt: np.ndarray, new_sequence: np.ndarray, stay: float, jump: float,
                bin_s: float) -> Transitions:
    """Per-step transition pieces (``motion = "adjacent"``) for steps with spacing ``dt`` (T,); a
    step that starts a new sequence (another tag) resets to the prior."""
    S = rm.n_states
    N = neighbour_matrix(S, rm.adjacency)
    deg = np.asarray(N.sum(axis=1)).ravel()
    move = N.multiply(1.0 / np.maximum(deg, 1.0)[:, None]).tocsr()
    eps = jump_probability(dt, new_sequence, jump, bin_s)
    st = stay ** (np.maximum(np.asarray(dt, float), 0.0) / bin_s)
    return Transitions(move, deg == 0, occupancy_prior(rm), (1.0 - eps) * st, (1.0 - eps) * (1.0 - st), eps,
                       Jumps(occupancy_prior(rm), rm.floor, np.asarray(new_sequence, bool)))


def occupancy_prior(rm: RadioMap) -> np.ndarray:
    """Initial and jump distribution: training observations per state, plus one."""
    return (rm.occupancy + 1.0) / (rm.occupancy + 1.0).sum()


def jump_probability(dt: np.ndarray, new_sequence: np.ndarray, jump: float, bin_s: float) -> np.ndarray:
    """``1 - (1 - jump) ** (dt / bin_s)`` per step; 1 where a new sequence starts."""
    steps = np.maximum(np.asarray(dt, float), 0.0) / bin_s
    return np.where(new_sequence, 1.0, 1.0 - (1.0 - jump) ** steps)


FALLBACK_SPEED = 1.0   # m/s, a walker's, when a model knows no speed of its own
SIGMA_RATIO = 1.2   # reach classes: the std of the reach rounded to powers of 1.2 from 0.1 m
TRUNCATE = 3.0      # a reach kernel's support, in standard deviations (beyond it < 1.2 % of the peak)


def reach_kernel(rm: RadioMap, sigma: float):
    """Row-stochastic (S, S) CSR: from a state, where one is after a displacement of std
    ``sigma`` (m): Gaussian weights over the states of the same floor within ``TRUNCATE`` sigma,
    and over the states an adjacency edge links on another floor (stairs, lift: their horizontal
    distance counts)."""
    from scipy.sparse import coo_matrix
    from scipy.spatial import cKDTree

    S = rm.n_states
    xyz = np.column_stack([rm.centres, rm.floor * 1e6])     # floors never within reach of each other
    tree = cKDTree(xyz)
    D = tree.sparse_distance_matrix(tree, TRUNCATE * sigma, output_type="coo_matrix")
    rows, cols, d = D.row, D.col, D.data
    a = np.asarray(rm.adjacency, np.int64).reshape(-1, 2)
    cross = a[rm.floor[a[:, 0]] != rm.floor[a[:, 1]]]
    if len(cross):
        dc = np.linalg.norm(rm.centres[cross[:, 0]] - rm.centres[cross[:, 1]], axis=1)
        rows = np.r_[rows, cross[:, 0], cross[:, 1]]
        cols = np.r_[cols, cross[:, 1], cross[:, 0]]
        d = np.r_[d, dc, dc]
    rows, cols, d = np.r_[rows, np.arange(S)], np.r_[cols, np.arange(S)], np.r_[d, np.zeros(S)]
    keep = (rows != cols) | (d == 0)
    w = np.exp(-0.5 * (d[keep] / sigma) ** 2)
    K = coo_matrix((w, (rows[keep], cols[keep])), shape=(S, S)).tocsr()
    K.sum_duplicates()
    K.data[K.indices == np.repeat(np.arange(S), np.diff(K.indptr))] = 1.0   # the self weight, once
    return K.multiply(1.0 / np.asarray(K.sum(axis=1))).tocsr()


@dataclass
class SpeedTransitions:
    """``motion = "speed"``: per step, with ``1 - eps`` the walker moves by a Gaussian reach of std
    ``speed x dt`` (``kernels[k[t]]``, one per reach class), else jumps by the occupancy prior."""

    kernels: list              # row-stochastic (S, S) CSR per reach class
    k: np.ndarray              # (T,) reach class of each step
    prior: np.ndarray
    eps: np.ndarray
    jumps: "Jumps"

    def __post_init__(self) -> None:
        self._kT = [K.T.tocsr() for K in self.kernels]

    def dense(self, t: int) -> np.ndarray:
        return (1.0 - self.eps[t]) * self.kernels[self.k[t]].toarray() + self.eps[t] * self.jumps.dense(t)

    def forward(self, p: np.ndarray, t: int) -> np.ndarray:
        return (1.0 - self.eps[t]) * (self._kT[self.k[t]] @ p) + self.eps[t] * self.jumps.forward(p, t)

    def backward(self, u: np.ndarray, t: int) -> np.ndarray:
        return (1.0 - self.eps[t]) * (self.kernels[self.k[t]] @ u) + self.eps[t] * self.jumps.backward(u, t)

    def best_into(self, d: np.ndarray, t: int) -> np.ndarray:
        KT = self._kT[self.k[t]]
        best = np.full(len(d), -np.inf)
        if self.eps[t] < 1.0:
            v = d[KT.indices] + np.log(KT.data) + np.log1p(-self.eps[t])
            nz = np.diff(KT.indptr) > 0
            best[nz] = np.maximum.reduceat(v, KT.indptr[:-1][nz])
        if self.eps[t] > 0:
            best = np.maximum(best, np.log(self.eps[t]) + self.jumps.best_into(d, t))
        return best

    def best_from(self, d: np.ndarray, t: int, j: int) -> int:
        row = self._kT[self.k[t]][j]
        cands = []
        if row.nnz and self.eps[t] < 1.0:
            v = d[row.indices] + np.log(row.data) + np.log1p(-self.eps[t])
            cands.append((v.max(), int(row.indices[np.argmax(v)])))
        if self.eps[t] > 0:
            i = self.jumps.best_from(d, t, j)
            cands.append((d[i] + np.log(self.eps[t]) + self.jumps.log_target(j, t), i))
        return max(cands)[1]


def state_spacing(rm: RadioMap) -> float:
    """The median distance from a state to its nearest state on the same floor (m)."""
    from scipy.spatial import cKDTree

    if rm.n_states < 2:
        return 0.1
    xyz = np.column_stack([rm.centres, rm.floor * 1e6])
    d = cKDTree(xyz).query(xyz, k=2)[0][:, 1]
    d = d[d < 1e5]
    return float(np.median(d)) if len(d) else 0.1


def speed_transitions(rm: RadioMap, dt: np.ndarray, new_sequence: np.ndarray, speed: float, jump: float,
                      bin_s: float) -> SpeedTransitions:
    """Transitions from the elapsed time ``dt`` (T,) and the walking ``speed`` (m/s): the reach's
    std ``sqrt((speed x dt)^2 + spacing^2)`` (the distance walked, and where in its state the walker
    was: a state's width) is rounded to a class (powers of ``SIGMA_RATIO``), one kernel per class."""
    walked = speed * np.maximum(np.asarray(dt, float), 0.0)
    sigma = np.maximum(np.hypot(walked, state_spacing(rm)), 0.1)
    cls = np.round(np.log(sigma / 0.1) / np.log(SIGMA_RATIO)).astype(np.int64)
    used, k = np.unique(cls, return_inverse=True)
    kernels = [reach_kernel(rm, 0.1 * SIGMA_RATIO ** c) for c in used]
    return SpeedTransitions(kernels, k.reshape(-1), occupancy_prior(rm),
                            jump_probability(dt, new_sequence, jump, bin_s),
                            Jumps(occupancy_prior(rm), rm.floor, np.asarray(new_sequence, bool)))


def forward_backward(ll: np.ndarray, tr, overwrite: bool = False) -> tuple[np.ndarray, float]:
    """Posterior state probabilities ``(T, S)`` and the total log-likelihood (scaled recursions).
    With ``overwrite``, ``ll`` is reused for the scaled emission likelihoods (saves its memory)."""
    T, S = ll.shape
    shift = ll.max(axis=1, keepdims=True)
    b = np.exp(ll - shift, out=ll if overwrite else None)
    alpha = np.empty((T, S))
    c = np.empty(T)
    x = tr.prior * b[0]
    c[0] = x.sum()
    alpha[0] = x / c[0]
    for t in range(1, T):
        x = tr.forward(alpha[t - 1], t) * b[t]
        c[t] = x.sum()
        alpha[t] = x / c[t]
    beta = np.ones(S)
    for t in range(T - 1, 0, -1):
        beta = tr.backward(b[t] * beta, t) / c[t]
        alpha[t - 1] *= beta
    alpha /= alpha.sum(axis=1, keepdims=True)
    return alpha, float(np.sum(np.log(c)) + shift.sum())


def viterbi(ll: np.ndarray, tr) -> np.ndarray:
    """Most likely state sequence ``(T,)`` (log domain, sparse over the transitions' support).

    The forward pass keeps every step's scores; backtracking then finds each predecessor from
    them, so no back-pointers are stored."""
    T, S = ll.shape
    delta = np.empty((T, S))
    delta[0] = np.log(tr.prior) + ll[0]
    for t in range(1, T):
        delta[t] = tr.best_into(delta[t - 1], t) + ll[t]
    path = np.empty(T, dtype=np.int64)
    path[-1] = int(np.argmax(delta[-1]))
    for t in range(T - 1, 0, -1):
        path[t - 1] = tr.best_from(delta[t - 1], t, path[t])
    return path


def hmmlearn_infer(ll: np.ndarray, tr, lengths: list[int]) -> tuple[np.ndarray, np.ndarray, float]:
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
    step = 1 if len(tr.eps) > 1 else 0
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
                                   params.shrinkage, ap_pos, params.smooth_m, params.trend_var, params.pool_m)

    def infer(self, rss: np.ndarray, dt: np.ndarray, new_seq: np.ndarray, rm: RadioMap,
              params: HmmParams) -> dict[str, np.ndarray]:
        """Estimates for observations ``rss (B, A)``: posterior mean/MAP/Viterbi states, ``p``."""
        ll, best, n_heard = emission_loglik(rss, rm, params.missing)
        ok = explained(best, n_heard, params.z_max)
        # An observation without any known access point carries no information.
        ll[n_heard == 0] = 0.0
        if params.motion == "speed":
            speed = params.speed or (rm.speed if np.isfinite(rm.speed) else FALLBACK_SPEED)
            tr = speed_transitions(rm, dt, new_seq, speed, params.jump, params.bin_s)
        else:
            tr = transitions(rm, dt, new_seq, params.stay, params.jump, params.bin_s)
        if params.engine == "hmmlearn":
            starts = np.flatnonzero(new_seq)
            starts = np.r_[0, starts[starts > 0]]
            lengths = np.diff(np.r_[starts, len(ll)]).tolist()
            post, path, logp = hmmlearn_infer(ll, tr, lengths)
        else:
            path = viterbi(ll, tr) if params.estimate == "viterbi" else None
            post, logp = forward_backward(ll, tr, overwrite=True)
        floor_ids, floor_of_state = np.unique(rm.floor, return_inverse=True)
        mass = np.zeros((len(post), len(floor_ids)))
        for i in range(len(floor_ids)):
            mass[:, i] = post[:, floor_of_state == i].sum(axis=1)
        best_floor = np.argmax(mass, axis=1)
        # The posterior mean over the states of the most probable floor.
        on = floor_of_state[None, :] == best_floor[:, None]
        w = np.where(on, post, 0.0)
        mean_xy = (w @ rm.centres) / np.maximum(w.sum(axis=1, keepdims=True), 1e-300)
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
                   floor=floor_ids[best_floor] if params.estimate == "mean" else rm.floor[chosen])
        return out

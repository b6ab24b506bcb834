"""Fingerprints plugin ``hmm``: a hidden Markov model over location states.

Emissions: per state and access point Gaussians (:mod:`h4lo.fingerprint.model`), with a missing
access point marginalised out. Transitions: from a state, stay with probability
``stay ** (dt / bin_s)``, otherwise move to one of its adjacent states (uniformly); on top, with
probability ``1 - (1 - jump) ** (dt / bin_s)``, jump anywhere according to the occupancy prior
(this makes long gaps forget the past and stops a wrong track from locking in). With the
wearable's accelerometer, a step the wearer stood still for moves less (``still_move``,
:mod:`h4lo.fingerprint.stillness`). Initial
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
from h4lo.fingerprint.recursions import forward_backward_compiled, viterbi_compiled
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
    still_move: float = param(1.0, "with the wearer's accelerometer: a step's move weight is multiplied by "
                              "1 - p_still x (1 - still_move), p_still the step's still share (1 = as without)",
                              ge=0, le=1)
    missing: str = param("ignore", "a missing AP: ignore (marginalised out) or detect (scored by each state's "
                         "probability of hearing it)", choices=("ignore", "detect"))
    jump: float = param(0.002, "probability of a jump anywhere (occupancy prior) over one bin", gt=0, lt=1)
    pool_m: float = param(0.0, "each state pools the training observations around it with Gaussian weights of "
                          "this length (m; 0 = its own only)", ge=0)
    smooth_m: float = param(0.0, "kriging off or no AP positions: prior of unmeasured states by kernel regression "
                            "over space, length scale (m; 0 = off)", ge=0)
    kriging: bool = param(True, "with AP positions: the prior of states without a measured neighbour is the "
                          "path-loss trend plus the residual kriged from the measured states (length scale by "
                          "marginal likelihood)")
    walls: bool = param(True, "with AP positions and the floors' occupancy maps: the path-loss trend also "
                        "takes the walls crossed between the AP and the state, times a per-wall loss fitted "
                        "per building (none when it fits <= 0)")
    trend_var: float = param(1.0, "scale of the path-loss residual (or kriging) variance in the prior of states "
                             "without a measured neighbour", ge=0)
    estimate: str = param("mean", "estimates.csv position: mean (posterior mean), map or viterbi",
                          choices=("mean", "map", "viterbi"))
    z_max: float = param(4.0, "an observation further than this RMS z from every state is unexplained", gt=0)
    engine: str = param("sparse", "sparse (own, any spacing) or hmmlearn (dense, constant step)",
                        choices=("sparse", "hmmlearn"))
    folds: int = param(5, "time blocks of the self-evaluation in the pipeline stage", ge=2)


@dataclass
class Transitions:
    """Per step ``t``: ``A_t = self_w[t] I + move_w[t] K_{kernel[t]} + eps[t] J_t`` (step 0 unused):
    a row-stochastic sparse kernel (adjacency moves or a reach class),
    a self weight, and jumps by the occupancy prior (:class:`Jumps`). The recursions over it are
    compiled (:mod:`h4lo.fingerprint.recursions`)."""

    kernels: list              # row-stochastic (S, S) CSR matrices
    kernel: np.ndarray         # (T,) which kernel each step uses
    self_w: np.ndarray         # (T,) weight of staying, besides the kernel's own diagonal
    move_w: np.ndarray         # (T,) weight of the kernel
    prior: np.ndarray          # (S,) occupancy prior
    eps: np.ndarray            # (T,) jump probability
    jumps: "Jumps"

    def __post_init__(self) -> None:
        from scipy.sparse import vstack

        self.kernel = np.asarray(self.kernel, np.int64)
        self._K = vstack(self.kernels, format="csr") if self.kernels else None
        self._KT = vstack([K.T.tocsr() for K in self.kernels], format="csr") if self.kernels else None

    def dense(self, t: int) -> np.ndarray:
        """The full (S, S) matrix of step ``t`` (for tests and the hmmlearn engine)."""
        S = len(self.prior)
        return (self.self_w[t] * np.eye(S) + self.move_w[t] * self.kernels[self.kernel[t]].toarray()
                + self.eps[t] * self.jumps.dense(t))

    def compiled_args(self) -> tuple:
        """The arrays the compiled recursions take (kernels, transposes, weights, jumps)."""
        K, KT, j = self._K, self._KT, self.jumps
        return (K.indptr.astype(np.int64), K.indices.astype(np.int64), K.data.astype(float),
                KT.indptr.astype(np.int64), KT.indices.astype(np.int64), KT.data.astype(float),
                self.kernel, np.asarray(self.self_w, float), np.asarray(self.move_w, float),
                np.asarray(self.eps, float), j.reset, j.group.astype(np.int64), j.in_floor, max(j.n_groups, 1))


class Jumps:
    """Where a jump lands: by the occupancy prior over the states of the floor one is on (a
    floor is left only through the transitions' links between floors, so a sequence's floor is
    decided by all of its observations); at the start of a new sequence, anywhere."""

    def __init__(self, prior: np.ndarray, floor: np.ndarray, reset: np.ndarray):
        self.prior = prior
        self.reset = np.asarray(reset, bool)
        _, self.group = np.unique(floor, return_inverse=True)
        self.group = self.group.reshape(-1)
        self.n_groups = int(self.group.max()) + 1 if len(self.group) else 0
        self.in_floor = prior / np.bincount(self.group, weights=prior)[self.group]

    def dense(self, t: int) -> np.ndarray:
        """The (S, S) landing distribution of step ``t`` (row: from)."""
        if self.reset[t]:
            return np.broadcast_to(self.prior, (len(self.prior),) * 2)
        return (self.group[:, None] == self.group[None, :]) * self.in_floor[None, :]


def transitions(rm: RadioMap, dt: np.ndarray, new_sequence: np.ndarray, stay: float, jump: float,
                bin_s: float) -> Transitions:
    """Per-step transitions (``motion = "adjacent"``) for steps with spacing ``dt`` (T,): stay with
    ``stay ** (dt / bin_s)``, else move to an adjacent state (uniformly; an isolated state keeps
    the mass); a step that starts a new sequence (another tag) resets to the prior."""
    from scipy.sparse import diags

    S = rm.n_states
    N = neighbour_matrix(S, rm.adjacency)
    deg = np.asarray(N.sum(axis=1)).ravel()
    move = (N.multiply(1.0 / np.maximum(deg, 1.0)[:, None]) + diags((deg == 0).astype(float))).tocsr()
    eps = jump_probability(dt, new_sequence, jump, bin_s)
    st = stay ** (np.maximum(np.asarray(dt, float), 0.0) / bin_s)
    prior = occupancy_prior(rm)
    return Transitions([move], np.zeros(len(eps), np.int64), (1.0 - eps) * st, (1.0 - eps) * (1.0 - st), prior,
                       eps, Jumps(prior, rm.floor, new_sequence))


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
                      bin_s: float) -> Transitions:
    """Transitions from the elapsed time ``dt`` (T,) and the walking ``speed`` (m/s): the reach's
    std ``sqrt((speed x dt)^2 + spacing^2)`` (the distance walked, and where in its state the walker
    was: a state's width) is rounded to a class (powers of ``SIGMA_RATIO``), one kernel per class."""
    walked = speed * np.maximum(np.asarray(dt, float), 0.0)
    sigma = np.maximum(np.hypot(walked, state_spacing(rm)), 0.1)
    cls = np.round(np.log(sigma / 0.1) / np.log(SIGMA_RATIO)).astype(np.int64)
    used, k = np.unique(cls, return_inverse=True)
    kernels = [reach_kernel(rm, 0.1 * SIGMA_RATIO ** c) for c in used]
    prior = occupancy_prior(rm)
    eps = jump_probability(dt, new_sequence, jump, bin_s)
    return Transitions(kernels, k.reshape(-1), np.zeros(len(eps)), 1.0 - eps, prior, eps,
                       Jumps(prior, rm.floor, new_sequence))


def still_weights(tr: Transitions, p_still: np.ndarray, still_move: float) -> Transitions:
    """``tr`` with each step's move weight multiplied by ``1 - p_still x (1 - still_move)`` and the
    mass taken added to its self weight: a still wearer stays in the state (jumps unchanged)."""
    moved = tr.move_w * (1.0 - np.asarray(p_still, float) * (1.0 - still_move))
    tr.self_w, tr.move_w = tr.self_w + (tr.move_w - moved), moved
    return tr


def forward_backward(ll: np.ndarray, tr: Transitions) -> tuple[np.ndarray, float]:
    """Posterior state probabilities ``(T, S)`` and the total log-likelihood (scaled recursions,
    compiled; ``ll`` float32 or float64, read as it is)."""
    T, S = ll.shape
    alpha = np.empty((T, S))
    if T == 0:
        return alpha, 0.0
    logc = forward_backward_compiled(ll, np.asarray(tr.prior, float), *tr.compiled_args(), alpha)
    return alpha, float(logc)


def viterbi(ll: np.ndarray, tr: Transitions) -> np.ndarray:
    """Most likely state sequence ``(T,)`` (log domain, sparse over the transitions' support;
    compiled). The forward pass keeps every step's scores; backtracking finds each predecessor
    from them, so no back-pointers are stored."""
    if len(ll) == 0:
        return np.empty(0, np.int64)
    (_, _, _, kt_ptr, kt_idx, kt_val, kernel, self_w, move_w, eps, reset, group, in_floor,
     n_groups) = tr.compiled_args()
    with np.errstate(divide="ignore"):
        return viterbi_compiled(np.asarray(ll, float), np.log(tr.prior), kt_ptr, kt_idx, kt_val, kernel, self_w,
                                move_w, eps, reset, group, np.log(in_floor), n_groups)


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
                 ap_pos: np.ndarray | None = None, walls: np.ndarray | None = None) -> RadioMap:
        """The radio map, with the kriging prior (``params.kriging``) or the spatial kernel prior
        (``params.smooth_m > 0``), the prior variance of states far from data scaled by
        ``params.trend_var``, the walls crossed in the path-loss trend (``params.walls``)."""
        return radio_map_from_sums(sums, states.centres, states.floor, states.adjacency, params.std_floor,
                                   params.shrinkage, ap_pos, params.smooth_m, params.trend_var, params.pool_m,
                                   params.kriging, walls if params.walls else None)

    def infer(self, rss: np.ndarray, dt: np.ndarray, new_seq: np.ndarray, rm: RadioMap,
              params: HmmParams, still: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Estimates for observations ``rss (B, A)``: posterior mean/MAP/Viterbi states, ``p``
        (``still``: each step's probability that the wearer is still, or None without an
        accelerometer: :mod:`h4lo.fingerprint.stillness`)."""
        ll, best, n_heard = emission_loglik(rss, rm, params.missing)
        ok = explained(best, n_heard, params.z_max)
        # An observation without any known access point carries no information.
        ll[n_heard == 0] = 0.0
        speed = params.speed or (rm.speed if np.isfinite(rm.speed) else FALLBACK_SPEED)
        if params.motion == "speed":
            tr = speed_transitions(rm, dt, new_seq, speed, params.jump, params.bin_s)
        else:
            tr = transitions(rm, dt, new_seq, params.stay, params.jump, params.bin_s)
        if still is not None and params.still_move < 1.0:
            tr = still_weights(tr, still, params.still_move)
        if params.engine == "hmmlearn":
            starts = np.flatnonzero(new_seq)
            starts = np.r_[0, starts[starts > 0]]
            lengths = np.diff(np.r_[starts, len(ll)]).tolist()
            post, path, logp = hmmlearn_infer(ll, tr, lengths)
        else:
            path = viterbi(ll, tr) if params.estimate == "viterbi" else None
            post, logp = forward_backward(ll, tr)
        floor_ids, floor_of_state = np.unique(rm.floor, return_inverse=True)
        F = len(floor_ids)
        onehot = np.zeros((rm.n_states, F))
        onehot[np.arange(rm.n_states), floor_of_state.reshape(-1)] = 1.0
        sums = post @ np.hstack([onehot, onehot * rm.centres[:, :1], onehot * rm.centres[:, 1:]])   # (T, 3F)
        best_floor = np.argmax(sums[:, :F], axis=1)
        # The posterior mean over the states of the most probable floor.
        rows = np.arange(len(post))
        mass = np.maximum(sums[rows, best_floor], 1e-300)
        mean_xy = np.column_stack([sums[rows, F + best_floor], sums[rows, 2 * F + best_floor]]) / mass[:, None]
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

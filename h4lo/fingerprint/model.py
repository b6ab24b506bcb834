"""Shared fingerprint model parts: RSS validation, binning rows into observation vectors, the
radio map (per state and access point Gaussian), model files, and the explained-data check.

An *observation* is one time bin of one tag: a vector over the model's access points holding the
mean RSS (dBm) of the rows in the bin, NaN where the access point was not heard.
"""
from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from scipy.spatial.distance import cdist

from h4lo.errors import H4loError
from h4lo.jsonfiles import json_default

@dataclass
class Observations:
    """Binned RSS: ``t (B,)`` bin centre, ``rss (B, A)`` dBm with NaN = not heard, ``tag (B,)``,
    and ``row_bin (N,)``: the bin of every input row (-1 for rows of unknown access points)."""

    t: np.ndarray
    rss: np.ndarray
    tag: np.ndarray
    row_bin: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


def bin_observations(t: np.ndarray, ap: np.ndarray, tag: np.ndarray, rssi: np.ndarray,
                     aps: list[str], bin_s: float, scan: np.ndarray | None = None) -> Observations:
    """Group rows by tag and time bin (``floor(t / bin_s)``), or by tag and ``scan`` (the rows of
    one Wi-Fi scan, whatever their measurement times) when given; average RSS per access point
    in dB. A scan's observation time is the mean of its rows' times, a bin's is its centre.

    Rows of access points not in ``aps`` are ignored (their ``row_bin`` is that of their bin if
    the bin exists, else -1)."""
    t = np.asarray(t, float)
    ap = np.asarray(ap).astype(str)
    tag = np.asarray(tag).astype(str)
    rssi = np.asarray(rssi, float)
    ap_index = {a: i for i, a in enumerate(aps)}
    a_idx = np.array([ap_index.get(a, -1) for a in ap], dtype=np.int64) if ap.size else np.empty(0, np.int64)
    tags, tag_idx = np.unique(tag, return_inverse=True)
    if scan is not None:
        k = np.unique(np.asarray(scan, float), return_inverse=True)[1].reshape(-1).astype(np.int64)
    else:
        k = np.floor(t / bin_s).astype(np.int64)
    key = np.column_stack([tag_idx, k])
    uniq, row_bin = np.unique(key, axis=0, return_inverse=True) if len(key) else (np.empty((0, 2), np.int64), np.empty(0, np.int64))
    row_bin = row_bin.reshape(-1)
    n_bins, n_ap = len(uniq), len(aps)
    known = a_idx >= 0
    flat = row_bin[known] * n_ap + a_idx[known]
    s = np.bincount(flat, weights=rssi[known], minlength=n_bins * n_ap)
    c = np.bincount(flat, minlength=n_bins * n_ap)
    with np.errstate(invalid="ignore", divide="ignore"):
        rss = np.where(c > 0, s / np.maximum(c, 1), np.nan).reshape(n_bins, n_ap)
    # Bins are sorted by (tag, k): within a tag, by time.
    if scan is not None:
        t0 = t.min() if len(t) else 0.0     # averaged about t0, so equal times give that time exactly
        t_bin = t0 + np.bincount(row_bin, weights=t - t0, minlength=n_bins) / np.maximum(np.bincount(row_bin, minlength=n_bins), 1)
    else:
        t_bin = (uniq[:, 1] + 0.5) * bin_s if n_bins else np.empty(0)
    return Observations(t_bin, rss, tags[uniq[:, 0]] if n_bins else np.empty(0, str), row_bin)


@dataclass
class RadioMap:
    """Per state and access point RSS model: ``mean``, ``std`` (S, A) dBm and sample counts ``n``."""

    aps: list[str]
    centres: np.ndarray       # (S, 2) building frame, m
    floor: np.ndarray         # (S,)
    adjacency: np.ndarray     # (E, 2)
    mean: np.ndarray
    std: np.ndarray
    n: np.ndarray
    occupancy: np.ndarray     # (S,) training observations per state
    p_heard: np.ndarray | None = None   # (S, A) probability that an observation at the state hears the AP
    speed: float = float("nan")         # m/s: how fast the surveyor moved (see walking_speed)
    dropped_aps: tuple[str, ...] = ()   # access points of the training data never heard in a labelled sample
    wall_db: float = 0.0                # the path-loss trend's attenuation per wall crossed (dB; 0 = no wall term)

    @property
    def n_states(self) -> int:
        return len(self.centres)


def walking_speed(t: np.ndarray, xy: np.ndarray, tag: np.ndarray, window_s: float = 1.0,
                  quantile: float = 90.0) -> float:
    """How fast the labelled positions move: the ``quantile`` of the speeds between consecutive
    ``window_s`` windows of each tag (mean position per window), in m/s; NaN when unknown."""
    return speed_quantile([window_speeds(t, xy, tag, window_s)], quantile)


def speed_quantile(speeds: list[np.ndarray], quantile: float = 90.0) -> float:
    """The ``quantile`` of :func:`window_speeds` gathered session by session; NaN when none."""
    v = np.concatenate(speeds) if speeds else np.empty(0)
    return float(np.percentile(v, quantile)) if len(v) else float("nan")


def window_speeds(t: np.ndarray, xy: np.ndarray, tag: np.ndarray, window_s: float = 1.0) -> np.ndarray:
    """The speeds (m/s) between consecutive ``window_s`` windows of each tag (mean position per
    window) of labelled positions ``xy`` at times ``t``."""
    t, xy, tag = np.asarray(t, float), np.asarray(xy, float).reshape(-1, 2), np.asarray(tag).astype(str)
    ok = np.isfinite(xy).all(axis=1) & np.isfinite(t)
    if ok.sum() < 2:
        return np.empty(0)
    _, tag_i = np.unique(tag[ok], return_inverse=True)
    key = np.column_stack([tag_i.reshape(-1), np.floor(t[ok] / window_s).astype(np.int64)])
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    cnt = np.bincount(inv)
    mx, my = (np.bincount(inv, weights=xy[ok, k]) / cnt for k in (0, 1))
    same = uniq[1:, 0] == uniq[:-1, 0]
    gap = (uniq[1:, 1] - uniq[:-1, 1]) * window_s
    return np.hypot(np.diff(mx), np.diff(my))[same] / gap[same]


def neighbour_matrix(n_states: int, adjacency: np.ndarray):
    """Symmetric sparse 0/1 adjacency matrix (CSR)."""
    from scipy.sparse import coo_matrix

    a = np.asarray(adjacency, np.int64).reshape(-1, 2)
    rows = np.concatenate([a[:, 0], a[:, 1]])
    cols = np.concatenate([a[:, 1], a[:, 0]])
    m = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_states, n_states)).tocsr()
    m.data[:] = 1.0
    return m


TAG_HEIGHT = 1.3   # m above the floor where a wearable or surveyed tag is carried


def path_loss_prior(centres: np.ndarray, floor: np.ndarray, ap_pos: np.ndarray, mean: np.ndarray,
                    n: np.ndarray, walls: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Multi-wall path-loss model (Motley–Keenan),
    ``rss = p0 - 10·k·log10(d) - f·|floors apart| - w·walls``, fitted to the states' sample means
    weighted by their counts: ``p0`` per access point, the exponent ``k``, the floor loss ``f``
    and the loss per wall ``w`` one per building (``ap_pos (A, 4)``: x, y, height above its floor,
    floor; d from a tag ``TAG_HEIGHT`` above the state's floor to the access point as if on one
    floor, at least 0.5 m; ``f`` takes the floors' attenuation and the extra distance; ``walls
    (S, A)``: walls crossed, :mod:`h4lo.fingerprint.walls`). Without walls, or when ``w`` fits
    ≤ 0, the model has no wall term; without states heard from two floors, no floor term.
    Returns the predicted means ``(S, A)``, each access point's residual variance and ``w``."""
    ap_pos = np.asarray(ap_pos, float)
    d = np.hypot(np.linalg.norm(centres[:, None, :] - ap_pos[None, :, :2], axis=2),
                 ap_pos[None, :, 2] - TAG_HEIGHT)
    apart = np.abs(np.asarray(floor, float)[:, None] - ap_pos[None, :, 3])
    terms = [-10.0 * np.log10(np.maximum(d, 0.5)), -apart] + ([-np.asarray(walls, float)] if walls is not None else [])
    Z = np.stack(terms, axis=2)
    w = np.where(n > 0, n, 0.0)
    coef = building_coefficients(Z, mean, w)
    if walls is not None and coef[2] <= 0:
        Z, coef = Z[:, :, :2], building_coefficients(Z[:, :, :2], mean, w)
    shared = Z @ coef
    total = np.maximum(w.sum(axis=0), 1e-12)
    p0 = np.sum(w * (mean - shared), axis=0) / total
    pred = p0[None, :] + shared
    resid = np.sum(w * np.where(n > 0, mean - pred, 0.0) ** 2, axis=0) / np.maximum(w.sum(axis=0), 1.0)
    return pred, resid, float(coef[2]) if len(coef) > 2 else 0.0


def building_coefficients(Z: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted least squares of ``y (S, A)`` on the regressors ``Z (S, A, q)`` with an intercept
    per access point (weights ``w (S, A)``, 0 where not measured): the coefficients ``(q,)``
    shared by all access points, from each access point's weighted deviations from its own mean
    (Frisch–Waugh). A regressor those deviations leave at zero (floors apart, when every access
    point was heard from one floor only) gets 0."""
    total = np.maximum(w.sum(axis=0), 1e-12)
    Zc = Z - np.einsum("sa,saq->aq", w, Z)[None] / total[None, :, None]
    yc = y - np.sum(w * y, axis=0)[None] / total[None]
    normal = np.einsum("sa,saq,sar->qr", w, Zc, Zc)
    rhs = np.einsum("sa,saq,sa->q", w, Zc, yc)
    keep = np.diag(normal) > 1e-9 * max(float(np.diag(normal).max()), 1e-12)
    coef = np.zeros(Z.shape[2])
    coef[keep] = np.linalg.lstsq(normal[np.ix_(keep, keep)], rhs[keep], rcond=None)[0]
    return coef


@dataclass
class LabelledSums:
    """Sufficient statistics of labelled observations per state and access point, added up
    observation by observation (so a model over hundreds of sessions never holds their samples):
    ``n`` how often each access point was heard in each state, ``sx`` and ``sxx`` the sums of its
    RSS and of its square (dB), all ``(S, A)`` with columns ``aps``; ``occupancy (S,)`` the
    labelled observations of each state; ``observations`` every observation added."""

    aps: list[str]
    n: np.ndarray
    sx: np.ndarray
    sxx: np.ndarray
    occupancy: np.ndarray
    observations: int = 0

    @classmethod
    def empty(cls, n_states: int) -> "LabelledSums":
        """No observations yet, over ``n_states`` states and no access point."""
        zeros = np.zeros((n_states, 0))
        return cls([], zeros, zeros.copy(), zeros.copy(), np.zeros(n_states, np.int64))

    @classmethod
    def of(cls, rss: np.ndarray, state: np.ndarray, n_states: int, aps: list[str]) -> "LabelledSums":
        """The sums of observations ``rss (B, A)`` (columns ``aps``) labelled ``state (B,)``."""
        sums = cls.empty(n_states)
        sums.add(rss, state, aps)
        return sums

    def add(self, rss: np.ndarray, state: np.ndarray, aps: list[str]) -> None:
        """Add observations ``rss (B, len(aps))`` labelled ``state`` (-1 = unlabelled). The sums
        are those of all observations added at once, up to float rounding (counts exactly)."""
        from scipy.sparse import csr_matrix

        new = [a for a in aps if a not in self.aps]
        if new:
            grow = np.zeros((len(self.occupancy), len(new)))
            self.aps = self.aps + new
            self.n, self.sx, self.sxx = (np.hstack([a, grow]) for a in (self.n, self.sx, self.sxx))
        column = {a: i for i, a in enumerate(self.aps)}
        ok = np.asarray(state) >= 0
        s = np.asarray(state)[ok]
        x = np.full((len(s), len(self.aps)), np.nan)
        x[:, [column[a] for a in aps]] = np.asarray(rss)[ok]
        heard = np.isfinite(x)
        xv = np.where(heard, x, 0.0)
        onehot = csr_matrix((np.ones(len(s)), (s, np.arange(len(s)))), shape=(len(self.occupancy), len(s)))
        self.n += onehot @ heard.astype(float)      # per-state sums as one sparse product each
        self.sx += onehot @ xv
        self.sxx += onehot @ (xv * xv)
        self.occupancy += np.bincount(s, minlength=len(self.occupancy))
        self.observations += len(rss)

    def select(self, aps: list[str]) -> "LabelledSums":
        """The sums of the access points ``aps`` only, in that order."""
        idx = [self.aps.index(a) for a in aps]
        n, sx, sxx = (np.take(a, idx, axis=1) for a in (self.n, self.sx, self.sxx))  # C order, as added
        return LabelledSums(list(aps), n, sx, sxx, self.occupancy.copy(), self.observations)


def train_radio_map(rss: np.ndarray, state: np.ndarray, centres: np.ndarray, floor: np.ndarray,
                    adjacency: np.ndarray, aps: list[str], std_floor: float,
                    shrinkage: float, ap_pos: np.ndarray | None = None,
                    smooth_m: float = 0.0, trend_var: float = 1.0, pool_m: float = 0.0,
                    kriging: bool = False, walls: np.ndarray | None = None) -> RadioMap:
    """Gaussian per state and access point from observations ``rss (B, A)`` labelled ``state``
    (see :func:`radio_map_from_sums`)."""
    return radio_map_from_sums(LabelledSums.of(rss, state, len(centres), aps), centres, floor, adjacency,
                               std_floor, shrinkage, ap_pos, smooth_m, trend_var, pool_m, kriging, walls)


def radio_map_from_sums(sums: LabelledSums, centres: np.ndarray, floor: np.ndarray, adjacency: np.ndarray,
                        std_floor: float, shrinkage: float, ap_pos: np.ndarray | None = None,
                        smooth_m: float = 0.0, trend_var: float = 1.0, pool_m: float = 0.0,
                        kriging: bool = False, walls: np.ndarray | None = None) -> RadioMap:
    """Gaussian per state and access point from the sums of labelled observations.

    Each state's mean and variance are shrunk towards a prior with the weight of ``shrinkage``
    samples: the prior mean is the sample-weighted mean of the adjacent states; where no
    neighbour heard the access point, the path-loss prediction (when ``ap_pos (A, 4)`` is known,
    with the fit's residual variance added) or else the access point's global mean. The prior
    variance is the pooled within-state variance. The standard deviation never goes below
    ``std_floor`` dB. ``trend_var`` scales the path-loss fit's residual variance in the prior of
    states far from measurements (the fit's in-sample residual understates the error of a
    prediction into rooms nobody measured).

    An access point never heard in a labelled observation carries nothing to learn: it is left
    out of the model (``RadioMap.dropped_aps`` names it; see :func:`model_columns`).

    With ``smooth_m > 0`` the prior of states without a measured neighbour is instead a kernel
    regression over space (see :func:`smooth_prior`): such a state borrows from the measured
    states on its floor within a few ``smooth_m``, around the path-loss (or global-mean) trend.

    With ``kriging`` and ``ap_pos`` (instead of ``smooth_m``): a state without a measured
    neighbour takes the trend plus the kriged residual, with ``trend_var`` x the kriging variance
    (see :func:`kriging_prior`).

    The path-loss trend has one exponent and floor loss per building; with ``walls (S, A)``
    (walls crossed between each state and access point, columns as the sums') also ``- w·walls``,
    ``w`` fitted per building (:func:`path_loss_prior`).
    """
    seen = sums.n.sum(axis=0) > 0
    dropped = tuple(a for a, h in zip(sums.aps, seen) if not h)
    aps, n, sx, sxx = list(sums.aps), sums.n, sums.sx, sums.sxx
    if dropped:
        aps, n, sx, sxx = [a for a, h in zip(aps, seen) if h], n[:, seen], sx[:, seen], sxx[:, seen]
        ap_pos = None if ap_pos is None else np.asarray(ap_pos)[seen]
        walls = None if walls is None else np.asarray(walls)[:, seen]
    S, A = len(centres), len(aps)
    if A == 0:
        raise H4loError("training data: no access point heard in any labelled sample")
    occ = sums.occupancy.astype(float)
    if pool_m > 0:
        K = pooling_kernel(np.asarray(centres, float), np.asarray(floor), pool_m)
        n, sx, sxx, occ = K @ n, K @ sx, K @ sxx, K @ occ
    with np.errstate(invalid="ignore", divide="ignore"):
        m = sx / n
        v = np.maximum(sxx / n - m * m, 0.0)
    m0, v0 = np.where(n > 0, m, 0.0), np.where(n > 0, v, 0.0)   # unmeasured states: 0, never NaN
    kriged = kriging and ap_pos is not None
    n_tot = n.sum(axis=0)
    g_mean = sx.sum(axis=0) / n_tot
    dof = np.maximum(n - 1, 0).sum(axis=0)
    pooled = np.where(dof > 0, np.nansum(np.where(n > 1, v * n, 0.0), axis=0) / np.maximum(dof, 1),
                      std_floor ** 2)
    pooled = np.maximum(pooled, std_floor ** 2)
    W = neighbour_matrix(S, adjacency)
    nb_n = W @ n
    nb_sx = W @ sx
    far_m, far_v = g_mean[None, :], np.zeros((1, A))
    wall_db = 0.0
    if ap_pos is not None:
        pred, resid, wall_db = path_loss_prior(np.asarray(centres, float), np.asarray(floor),
                                               np.asarray(ap_pos, float), m0, n, walls)
        far_m, far_v = pred, trend_var * resid[None, :]
    far_v = np.broadcast_to(far_v, (S, A))
    if smooth_m > 0 and not kriged:
        far_m, far_v = smooth_prior(np.asarray(centres, float), np.asarray(floor), m, n,
                                    np.broadcast_to(far_m, (S, A)), far_v, smooth_m, shrinkage)
    with np.errstate(invalid="ignore", divide="ignore"):
        prior_m = np.where(nb_n > 0, nb_sx / nb_n, far_m)
    prior_v = pooled[None, :] + np.where(nb_n > 0, 0.0, far_v)
    if kriged:
        # A state without a measured neighbour takes the kriged level; the others keep their
        # neighbours' mean (the leave-one-out kriged level, tried for measured states, made the
        # BLE robot runs worse).
        km, kv, _ = kriging_prior(np.asarray(centres, float), np.asarray(floor), m0, n,
                                  pred, pooled)
        prior_m = np.where(nb_n == 0, km, prior_m)
        prior_v = np.where(nb_n == 0, pooled[None, :] + trend_var * kv, prior_v)
    k = float(shrinkage)
    mean = (n * m0 + k * prior_m) / np.maximum(n + k, 1e-12)
    var = (n * v0 + k * prior_v) / np.maximum(n + k, 1e-12)
    std = np.maximum(np.sqrt(var), std_floor)
    return RadioMap(list(aps), np.asarray(centres, float), np.asarray(floor, np.int64),
                    np.asarray(adjacency, np.int64).reshape(-1, 2), mean, std, n, occ,
                    detection_probability(n, occ, np.asarray(floor), W, k), dropped_aps=dropped,
                    wall_db=wall_db)


def model_columns(rss: np.ndarray, aps: list[str], rm: RadioMap) -> np.ndarray:
    """The columns of observations ``rss (B, len(aps))`` that are the model's access points, in
    the model's order (the training data may have had access points the model dropped)."""
    if list(aps) == rm.aps:
        return rss
    index = {a: i for i, a in enumerate(aps)}
    return rss[:, [index[a] for a in rm.aps]]


def pooling_kernel(centres: np.ndarray, floor: np.ndarray, length_m: float):
    """Sparse ``(S, S)`` weights ``exp(-d^2 / (2 length_m^2))`` between states of one floor within
    3 ``length_m`` (1 on the diagonal): a state's statistics pool the observations around it."""
    from scipy.sparse import coo_matrix
    from scipy.spatial import cKDTree

    tree = cKDTree(np.column_stack([centres, np.asarray(floor, float) * 1e6]))
    D = tree.sparse_distance_matrix(tree, 3.0 * length_m, output_type="coo_matrix")
    S = len(centres)
    rows, cols, d = np.r_[D.row, np.arange(S)], np.r_[D.col, np.arange(S)], np.r_[D.data, np.zeros(S)]
    keep = (rows != cols) | (d == 0)
    K = coo_matrix((np.exp(-0.5 * (d[keep] / length_m) ** 2), (rows[keep], cols[keep])), shape=(S, S)).tocsr()
    K.sum_duplicates()
    K.data[K.indices == np.repeat(np.arange(S), np.diff(K.indptr))] = 1.0
    return K


def detection_probability(heard: np.ndarray, scans: np.ndarray, floor: np.ndarray, W,
                          shrinkage: float) -> np.ndarray:
    """Probability ``(S, A)`` that an observation at a state hears each access point.

    A hierarchy of rates, each shrunk towards the next with the weight of ``shrinkage``
    observations: the state's own ``heard / scans``, its adjacent states' pooled rate, the rate
    over its floor, and 1/2 (Jeffreys: ``(h + 1/2) / (N + 1)``, so never 0 or 1). A state nobody
    observed gets its neighbours' rate, or its floor's."""
    k = max(float(shrinkage), 1e-6)
    p_floor = np.empty_like(heard)
    for f in np.unique(floor):
        on = floor == f
        p_floor[on] = (heard[on].sum(axis=0) + 0.5) / (scans[on].sum() + 1.0)
    nb_h = W @ heard
    nb_N = np.asarray(W @ scans).reshape(-1, 1)
    p0 = (nb_h + k * p_floor) / (nb_N + k)
    return (heard + k * p0) / (scans[:, None] + k)


def smooth_prior(centres: np.ndarray, floor: np.ndarray, m: np.ndarray, n: np.ndarray,
                 trend: np.ndarray, trend_v: np.ndarray, length_m: float,
                 weight: float) -> tuple[np.ndarray, np.ndarray]:
    """Prior mean and extra variance ``(S, A)`` by kernel regression of the states' mean RSS over
    space.

    The residuals of the measured states' means from ``trend`` (path-loss prediction) are averaged
    with Gaussian weights ``exp(-d^2 / (2 length_m^2))`` (same floor only, each state weighted by
    its sample count) and shrunk towards 0 with the weight of ``weight`` samples, so a state far
    from any measurement falls back to the trend. The extra variance (added to the pooled
    within-state variance by the caller) is the trend's ``trend_v`` scaled by how little data is
    near: ``weight / (sum of weights x counts + weight)``."""
    same = floor[:, None] == floor[None, :]
    d2 = np.sum((centres[:, None, :] - centres[None, :, :]) ** 2, axis=2)
    K = np.where(same, np.exp(-0.5 * d2 / length_m ** 2), 0.0)
    r = np.where(n > 0, m - trend, 0.0)
    kn = K @ n
    k0 = max(float(weight), 1e-6)
    prior_m = trend + (K @ (n * r)) / (kn + k0)
    return prior_m, trend_v * (k0 / (kn + k0))


GP_LENGTHS = (0.35, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)   # m: the length scales the marginal likelihood chooses from


GP_STATES = 500   # measured states at most in one access point's Gaussian process on a floor


def gp_states(measured: np.ndarray) -> np.ndarray:
    """The measured states (indices) a floor's Gaussian process conditions on: all of them, or
    ``GP_STATES`` picked evenly in state order on a larger floor (the factorisation is cubic in
    them: 500 take about a second per access point and length scale, 2,000 a minute)."""
    if len(measured) <= GP_STATES:
        return measured
    return measured[np.linspace(0, len(measured) - 1, GP_STATES).round().astype(int)]


def kriging_prior(centres: np.ndarray, floor: np.ndarray, m: np.ndarray, n: np.ndarray, trend: np.ndarray,
                  noise_v: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Prior mean and variance ``(S, A)`` of every state's mean RSS by kriging the measured states'
    residuals from ``trend`` (a Gaussian process per access point and floor, squared-exponential
    covariance ``s_a^2 exp(-d^2 / (2 l^2))``).

    A measured state's residual is observed with the noise ``noise_v[a] / n`` (``noise_v``: the
    pooled within-state variance). ``s_a^2`` is the residuals' variance beyond that noise (at
    least 1 dB^2); the length scale ``l`` (one per building, from ``GP_LENGTHS``) maximises the
    marginal likelihood of the residuals (of at most ``GP_STATES`` measured states per floor). Far from measurements the prior returns to the trend
    with variance ``s_a^2``. Returns the prior mean, its variance (of the state's mean level) and
    the chosen length scale."""
    centres, floor = np.asarray(centres, float), np.asarray(floor)
    S, A = m.shape
    r = np.where(n > 0, m - trend, 0.0)
    w = np.where(n > 0, n, 0.0)
    total = np.maximum(w.sum(axis=0), 1.0)    # E[n r^2] = n s^2 + noise: the excess of the weighted residuals
    signal = np.maximum((np.sum(w * r ** 2, axis=0) - noise_v * np.sum(n > 0, axis=0)) / total, 1.0)
    floors = {f: np.flatnonzero(floor == f) for f in np.unique(floor)}

    def solve(length: float, want: bool) -> tuple[float, np.ndarray, np.ndarray]:
        """The log marginal likelihood at ``length`` (and with ``want`` the predictions)."""
        logml, mean, var = 0.0, np.zeros((S, A)), np.broadcast_to(signal, (S, A)).copy()
        for on in floors.values():
            for a in range(A):
                obs = gp_states(on[n[on, a] > 0])
                if not len(obs):
                    continue
                K = signal[a] * np.exp(-0.5 * cdist(centres[obs], centres[obs], "sqeuclidean") / length ** 2)
                L = cholesky(K + np.diag(noise_v[a] / n[obs, a] + 1e-9), lower=True)
                y = r[obs, a]
                alpha = solve_triangular(L, solve_triangular(L, y, lower=True), lower=True, trans="T")
                logml -= 0.5 * y @ alpha + np.log(np.diag(L)).sum()
                if not want:
                    continue
                Ks = signal[a] * np.exp(-0.5 * cdist(centres[on], centres[obs], "sqeuclidean") / length ** 2)
                mean[on, a] = Ks @ alpha
                V = solve_triangular(L, Ks.T, lower=True)
                var[on, a] = np.maximum(signal[a] - np.sum(V * V, axis=0), 0.0)
        return logml, mean, var

    best = max(GP_LENGTHS, key=lambda length: solve(length, False)[0])
    _, mean, var = solve(best, True)
    return trend + mean, var, best


CHUNK = 4096   # observations per block of the emission products (bounds the temporaries)


def emission_loglik(obs: np.ndarray, rm: RadioMap, missing: str = "ignore", chunk: int = CHUNK,
                    dtype=np.float32) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Log-likelihood ``(B, S)`` (``dtype``: float32 by default) of each observation under each
    state, the smallest mean squared z over the heard access points ``(B,)`` (for the
    explained-data check) and the count of heard access points ``(B,)``.

    A heard access point contributes its Gaussian density. ``missing = "ignore"`` marginalises a
    missing one out (no factor); ``"detect"`` also scores whether each access point was heard:
    ``p_heard`` for a heard one, ``1 - p_heard`` for a missing one (an access point that a state
    always hears but the observation lacks is evidence against that state). Three matrix
    products over the access points, in blocks of ``chunk`` observations: ``o^2 · (1/σ^2)``,
    ``o · (-2μ/σ^2)`` and ``heard · (μ^2/σ^2 + log 2πσ^2 - 2 logit p)``, with every reading
    centred on its access point's mean level first (so float32 keeps the log-likelihoods to
    ~1e-4 of float64's)."""
    B, S = len(obs), rm.n_states
    level = np.nanmean(rm.mean, axis=0) if S else np.zeros(len(rm.aps))
    mu = rm.mean - level[None, :]
    iv = 1.0 / rm.std ** 2
    sq = iv.T.astype(dtype)                                   # (A, S) for o^2
    lin = (-2.0 * mu * iv).T.astype(dtype)                    # (A, S) for o
    other = np.log(2.0 * np.pi * rm.std ** 2)                      # per heard AP, besides the z^2
    base = np.zeros(S)
    if missing == "detect" and rm.p_heard is not None:
        p = np.clip(rm.p_heard, 1e-9, 1.0 - 1e-9)
        other = other - 2.0 * (np.log(p) - np.log1p(-p))
        base = np.log1p(-p).sum(axis=1)
    heard_terms = np.vstack([mu ** 2 * iv, other]).T.astype(dtype)   # (A, 2S) for the heard mask
    ll = np.empty((B, S), dtype)
    best = np.full(B, np.inf)
    n_heard = np.empty(B, np.int64)
    for lo in range(0, B, chunk):
        x = obs[lo:lo + chunk]
        M = np.isfinite(x)
        o = np.where(M, x - level[None, :], 0.0).astype(dtype)
        h = M.astype(dtype) @ heard_terms
        d2 = (o * o) @ sq
        d2 += o @ lin
        d2 += h[:, :S]
        np.maximum(d2, 0.0, out=d2)
        nh = M.sum(axis=1)
        if S:
            best[lo:lo + chunk] = d2.min(axis=1) / np.maximum(nh, 1)
        n_heard[lo:lo + chunk] = nh
        d2 += h[:, S:]
        ll[lo:lo + chunk] = base[None, :] - 0.5 * d2
    return ll, best, n_heard


def explained(best_z2: np.ndarray, n_heard: np.ndarray, z_max: float) -> np.ndarray:
    """An observation is explained when some state is within RMS ``z_max`` standard deviations
    over its heard access points (``best_z2``: the smallest mean squared z over the states), and
    at least one known access point was heard."""
    return (n_heard > 0) & (best_z2 <= z_max ** 2)


# ----------------------------------------------------------------------------- files
def radio_map_csv(rm: RadioMap) -> str:
    """``radio_map.csv``: ``state ap mean std n`` (one row per state and access point)."""
    S, A = rm.mean.shape
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["state", "ap", "mean", "std", "n"])
    writer.writerows([s, rm.aps[a], f"{rm.mean[s, a]:.4f}", f"{rm.std[s, a]:.4f}", int(rm.n[s, a])]
                     for s in range(S) for a in range(A))
    return out.getvalue()


def model_files(rm: RadioMap, meta: dict) -> dict[str, bytes | str]:
    """``model.json`` (metadata, plugin, parameters, access points, frame) + ``model.npz`` arrays
    + ``radio_map.csv``."""
    buf = io.BytesIO()
    extra = ({} if rm.p_heard is None else {"p_heard": rm.p_heard}) | {"speed": np.array(rm.speed)}
    np.savez_compressed(buf, centres=rm.centres, floor=rm.floor, adjacency=rm.adjacency,
                        mean=rm.mean, std=rm.std, n=rm.n, occupancy=rm.occupancy, **extra)
    doc = {"format": "h4lo-fingerprint-model", "version": 1, "aps": rm.aps,
           "n_states": rm.n_states, **({"dropped_aps": list(rm.dropped_aps)} if rm.dropped_aps else {}), **meta}
    return {"model.json": json.dumps(doc, indent=1, default=json_default), "model.npz": buf.getvalue(),
            "radio_map.csv": radio_map_csv(rm)}


def load_model(model_dir: Path) -> tuple[RadioMap, dict]:
    """Read ``model.json`` + ``model.npz`` from a model folder; H4loError when absent or damaged."""
    model_dir = Path(model_dir)
    jpath, npath = model_dir / "model.json", model_dir / "model.npz"
    if not jpath.is_file():
        raise H4loError(f"{model_dir}: not a fingerprint model (no model.json)")
    try:
        meta = json.loads(jpath.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise H4loError(f"{jpath}: damaged model metadata ({e})") from None
    if meta.get("format") != "h4lo-fingerprint-model":
        raise H4loError(f"{jpath}: not an h4lo fingerprint model (format {meta.get('format')!r})")
    try:
        with np.load(npath) as z:
            arr = {k: z[k] for k in z.files}
        rm = RadioMap(list(meta["aps"]), arr["centres"], arr["floor"], arr["adjacency"],
                      arr["mean"], arr["std"], arr["n"], arr["occupancy"], arr.get("p_heard"),
                      float(arr.get("speed", np.nan)), tuple(meta.get("dropped_aps", ())))
    except (OSError, KeyError, ValueError, EOFError) as e:
        raise H4loError(f"{npath}: damaged model arrays ({e})") from None
    for name in ("mean", "std", "n") + (("p_heard",) if rm.p_heard is not None else ()):
        if getattr(rm, name).shape != (rm.n_states, len(rm.aps)):
            raise H4loError(f"{npath}: {name} has shape {getattr(rm, name).shape}, expected "
                            f"({rm.n_states}, {len(rm.aps)})")
    return rm, meta

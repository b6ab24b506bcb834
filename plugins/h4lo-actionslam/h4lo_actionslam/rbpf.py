"""Rao-Blackwellised particle filter over steps with elliptical action landmarks (ActionSLAM).

Each particle carries a pose (x, y, z and a heading offset θ that rotates the INS frame into the
map frame) and its own map of landmarks: Gaussian ellipses (mean, 2×2 covariance, altitude, type,
observation count). All particles are processed at once: arrays of shape (P, ...).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from h4lo.params import Params, param

from .actions import ACTION_TYPES
from .kld import kld_resample, kwak_compensate
from .steps import Steps


@dataclass(frozen=True)
class FilterParams(Params):
    """Parameters of the particle filter (see docs/actionslam.md for meanings)."""

    particles: int = param(1000, "particle count (the KLD maximum)", ge=1)
    min_particles: int = param(100, "KLD minimum particle count", ge=1)
    heading_sigma0_deg: float = param(0.1, "heading noise σ0 per step, deg", ge=0)
    heading_k_deg: float = param(0.3, "heading noise k, deg per √s of stance interval", ge=0)
    pos_sigma0: float = param(0.01, "x, y noise σ0 per step, m", ge=0)
    pos_k: float = param(0.02, "x, y noise k, m per s^1.5", ge=0)
    z_sigma0: float = param(0.005, "height noise σ0 per step, m", ge=0)
    z_k: float = param(0.01, "height noise k, m per s^1.5", ge=0)
    obs_sigma: float = param(0.2, "spatial spread of an action around its landmark, m", gt=0)
    landmark_sigma0: float = param(0.2, "a new landmark's ellipse (1 σ), m", gt=0)
    new_landmark_p0: float = param(0.02, "likelihood of a new landmark, 1/m²", gt=0)
    z_gate: float = param(1.0, "landmarks further in altitude are never matched, m", gt=0)
    merge_gate: float = param(2.0, "Mahalanobis distance under which same-type ellipses merge", gt=0)
    merge_max_axis: float = param(0.8, "... if the merged semi-major axis (2 σ) stays below this, m", gt=0)
    neff_ratio: float = param(0.5, "resample when N_eff < neff_ratio · particles", gt=0, le=1)
    kld_epsilon: float = param(0.05, "KLD bound ε", gt=0, lt=1)
    kld_delta: float = param(0.01, "KLD bound δ", gt=0, lt=1)
    bin_xy: float = param(0.15, "KLD bin side in x and y, m", gt=0)
    bin_heading_deg: float = param(15.0, "KLD bin in heading, deg", gt=0)
    output: str = param("best", "the best particle's path or the weighted mean", choices=("best", "mean"))
    seed: int = param(0, "random seed (runs are reproducible)")

    def check(self) -> None:
        if self.min_particles > self.particles:
            raise ValueError(f"expected min_particles <= particles, got {self.min_particles}, {self.particles}")


@dataclass
class FilterResult:
    """Path (one row per step) and the map of the selected particle."""

    poses: np.ndarray                 # (S, 4) x, y, z, yaw
    landmarks: list[dict]             # id, type, x, y, z, a, b, alpha, n_obs
    n_particles: np.ndarray           # (S,) particle count after each step
    resamples: int = 0
    associations: dict = field(default_factory=dict)   # "new" / "matched" counts


class _Maps:
    """Landmark maps of all particles, capacity grown as needed."""

    def __init__(self, n: int, capacity: int = 4):
        self.mu = np.zeros((n, capacity, 2))
        self.cov = np.zeros((n, capacity, 2, 2))
        self.z = np.zeros((n, capacity))
        self.type = np.full((n, capacity), -1, np.int16)
        self.n_obs = np.zeros((n, capacity), np.int32)
        self.count = np.zeros(n, np.int32)

    def take(self, idx: np.ndarray) -> None:
        for name in ("mu", "cov", "z", "type", "n_obs", "count"):
            setattr(self, name, getattr(self, name)[idx])

    def ensure(self, size: int) -> None:
        cap = self.mu.shape[1]
        if size <= cap:
            return
        extra = max(size, 2 * cap) - cap
        n = self.mu.shape[0]
        self.mu = np.concatenate([self.mu, np.zeros((n, extra, 2))], axis=1)
        self.cov = np.concatenate([self.cov, np.zeros((n, extra, 2, 2))], axis=1)
        self.z = np.concatenate([self.z, np.zeros((n, extra))], axis=1)
        self.type = np.concatenate([self.type, np.full((n, extra), -1, np.int16)], axis=1)
        self.n_obs = np.concatenate([self.n_obs, np.zeros((n, extra), np.int32)], axis=1)


def _inv2(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse and determinant of (..., 2, 2) matrices."""
    a, b, c, d = m[..., 0, 0], m[..., 0, 1], m[..., 1, 0], m[..., 1, 1]
    det = a * d - b * c
    inv = np.stack([np.stack([d, -b], -1), np.stack([-c, a], -1)], -2) / det[..., None, None]
    return inv, det


def ellipse(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Semi-axes a >= b (2 σ) and orientation α (rad) of (..., 2, 2) covariances."""
    a11, a12, a22 = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]
    mid = (a11 + a22) / 2
    rad = np.sqrt(((a11 - a22) / 2) ** 2 + a12**2)
    l1, l2 = mid + rad, np.maximum(mid - rad, 0.0)
    alpha = 0.5 * np.arctan2(2 * a12, a11 - a22)
    return 2 * np.sqrt(l1), 2 * np.sqrt(l2), alpha


class ParticleFilter:
    """ActionSLAM's particle filter; feed it steps with :meth:`run`."""

    def __init__(self, params: FilterParams = FilterParams()):
        self.p = params
        self.rng = np.random.default_rng(params.seed)
        n = params.particles
        self.pos = np.zeros((n, 3))
        self.theta = np.zeros(n)
        self.logw = np.zeros(n)
        self.maps = _Maps(n)
        self.resamples = 0
        self.assoc = {"new": 0, "matched": 0, "merged": 0}

    # -- motion ---------------------------------------------------------------
    def predict(self, d: np.ndarray, interval: float) -> None:
        """Move every particle by the INS displacement ``d`` (3,) with noise growing with ``interval``."""
        p, n = self.p, len(self.theta)
        T = max(interval, 0.0)
        s_h = np.radians(p.heading_sigma0_deg + p.heading_k_deg * np.sqrt(T))
        s_p = p.pos_sigma0 + p.pos_k * T**1.5
        s_z = p.z_sigma0 + p.z_k * T**1.5
        self.theta = self.theta + self.rng.normal(0.0, s_h, n)
        c, s = np.cos(self.theta), np.sin(self.theta)
        noise = self.rng.normal(0.0, 1.0, (n, 3)) * np.array([s_p, s_p, s_z])
        self.pos[:, 0] += c * d[0] - s * d[1] + noise[:, 0]
        self.pos[:, 1] += s * d[0] + c * d[1] + noise[:, 1]
        self.pos[:, 2] += d[2] + noise[:, 2]

    # -- landmarks ------------------------------------------------------------
    def observe(self, action: str) -> None:
        """Associate the action at every particle's position with its map; update maps and weights."""
        p, m = self.p, self.maps
        code = ACTION_TYPES.index(action)
        n = len(self.theta)
        rows = np.arange(n)
        obs, oz = self.pos[:, :2], self.pos[:, 2]
        R = p.obs_sigma**2 * np.eye(2)
        valid = (m.type == code) & (np.abs(m.z - oz[:, None]) < p.z_gate)
        nu = obs[:, None, :] - m.mu
        S = m.cov + R
        S_inv, det = _inv2(S)
        md2 = np.einsum("plj,pljk,plk->pl", nu, S_inv, nu)
        lik = np.where(valid, np.exp(-0.5 * md2) / (2 * np.pi * np.sqrt(np.abs(det))), 0.0)
        j = np.argmax(lik, axis=1) if lik.shape[1] else np.zeros(n, int)
        best = lik[rows, j] if lik.shape[1] else np.zeros(n)
        new = best < p.new_landmark_p0
        self.logw += np.log(np.where(new, p.new_landmark_p0, best))
        self.assoc["new"] += int(new.sum())
        self.assoc["matched"] += int((~new).sum())
        # Kalman update of the matched landmark
        u = rows[~new]
        ju = j[~new]
        if len(u):
            cov = m.cov[u, ju]
            K = cov @ S_inv[u, ju]
            m.mu[u, ju] += np.einsum("pij,pj->pi", K, nu[u, ju])
            m.cov[u, ju] = (np.eye(2) - K) @ cov
            cnt = m.n_obs[u, ju]
            m.z[u, ju] = (m.z[u, ju] * cnt + oz[u]) / (cnt + 1)
            m.n_obs[u, ju] = cnt + 1
            self._merge(u, ju)
        # a new landmark where nothing matched
        v = rows[new]
        if len(v):
            m.ensure(int(m.count[v].max()) + 1)
            slot = m.count[v]
            m.mu[v, slot] = obs[v]
            m.cov[v, slot] = p.landmark_sigma0**2 * np.eye(2)
            m.z[v, slot] = oz[v]
            m.type[v, slot] = code
            m.n_obs[v, slot] = 1
            m.count[v] += 1

    def _merge(self, u: np.ndarray, ju: np.ndarray) -> None:
        """Merge each updated landmark with its nearest same-type neighbour if the result stays small."""
        p, m = self.p, self.maps
        same = (m.type[u] == m.type[u, ju][:, None]) & (np.abs(m.z[u] - m.z[u, ju][:, None]) < p.z_gate)
        same[np.arange(len(u)), ju] = False
        if not same.any():
            return
        diff = m.mu[u] - m.mu[u, ju][:, None, :]
        inv, _ = _inv2(m.cov[u] + m.cov[u, ju][:, None])
        d2 = np.where(same, np.einsum("plj,pljk,plk->pl", diff, inv, diff), np.inf)
        k = np.argmin(d2, axis=1)
        cand = d2[np.arange(len(u)), k] < p.merge_gate**2
        if not cand.any():
            return
        u, ju, k = u[cand], ju[cand], k[cand]
        n1, n2 = m.n_obs[u, ju].astype(float), m.n_obs[u, k].astype(float)
        w1, w2 = (n1 / (n1 + n2))[:, None], (n2 / (n1 + n2))[:, None]
        mu = w1 * m.mu[u, ju] + w2 * m.mu[u, k]
        dm = m.mu[u, ju] - m.mu[u, k]
        cov = (w1[..., None] * m.cov[u, ju] + w2[..., None] * m.cov[u, k]
               + (w1 * w2)[..., None] * np.einsum("pi,pj->pij", dm, dm))
        a, _, _ = ellipse(cov)
        ok = a <= p.merge_max_axis
        u, ju, k = u[ok], ju[ok], k[ok]
        m.mu[u, ju] = mu[ok]
        m.cov[u, ju] = cov[ok]
        m.z[u, ju] = (w1[ok, 0] * m.z[u, ju] + w2[ok, 0] * m.z[u, k])
        m.n_obs[u, ju] += m.n_obs[u, k]
        m.type[u, k] = -1
        m.n_obs[u, k] = 0
        self.assoc["merged"] += int(len(u))

    # -- resampling -------------------------------------------------------------
    def weights(self) -> np.ndarray:
        w = np.exp(self.logw - self.logw.max())
        return w / w.sum()

    def maybe_resample(self) -> np.ndarray | None:
        """KLD-resample when N_eff is low; returns the parent index of each new particle, or None."""
        p = self.p
        w = self.weights()
        if 1.0 / np.sum(w * w) >= p.neff_ratio * len(w):
            return None
        state = np.column_stack([self.pos[:, :2], self.theta])
        bins = np.array([p.bin_xy, p.bin_xy, np.radians(p.bin_heading_deg)])
        idx = kld_resample(state, w, self.rng, bins, p.kld_epsilon, p.kld_delta,
                           p.min_particles, p.particles)
        comp = kwak_compensate(state, w, state[idx])
        self.pos = self.pos[idx]
        self.pos[:, :2] = comp[:, :2]
        self.theta = comp[:, 2]
        self.maps.take(idx)
        self.logw = np.zeros(len(idx))
        self.resamples += 1
        return idx

    # -- driver ---------------------------------------------------------------
    def run(self, steps: Steps, labels: np.ndarray, progress=None) -> FilterResult:
        """Filter the whole step sequence; ``labels`` holds one action (or "") per step."""
        S = len(steps)
        hist_pos, hist_theta, parents, counts = [], [], [], np.zeros(S, int)
        mean = np.zeros((S, 4))
        prev = steps.position[0] if S else np.zeros(3)
        for i in range(S):  # one iteration per step; all particles at once inside
            if i:
                self.predict(steps.position[i] - prev, float(steps.interval[i]))
                prev = steps.position[i]
            if labels[i]:
                self.observe(str(labels[i]))
            w = self.weights()
            hist_pos.append(self.pos.copy())
            hist_theta.append(self.theta.copy())
            mean[i, :3] = w @ self.pos
            mean[i, 3] = steps.heading[i] + np.angle(w @ np.exp(1j * self.theta))
            parents.append(self.maybe_resample())
            counts[i] = len(self.theta)
            if progress is not None:
                progress(i + 1, S)
        if self.p.output == "mean":
            poses = mean
            best = int(np.argmax(self.logw))
        else:
            poses = np.zeros((S, 4))
            best = int(np.argmax(self.logw))
            b = best
            for i in range(S - 1, -1, -1):  # back along the ancestry of the selected particle
                if parents[i] is not None:
                    b = int(parents[i][b])
                poses[i, :3] = hist_pos[i][b]
                poses[i, 3] = steps.heading[i] + hist_theta[i][b]
        return FilterResult(poses=poses, landmarks=self._landmarks(best), n_particles=counts,
                            resamples=self.resamples, associations=dict(self.assoc))

    def _landmarks(self, b: int) -> list[dict]:
        m = self.maps
        keep = np.flatnonzero(m.type[b] >= 0)
        a, bb, alpha = ellipse(m.cov[b, keep])
        return [{"id": int(i), "type": ACTION_TYPES[int(m.type[b, s])], "x": float(m.mu[b, s, 0]),
                 "y": float(m.mu[b, s, 1]), "z": float(m.z[b, s]), "a": float(a[i]),
                 "b": float(bb[i]), "alpha": float(alpha[i]), "n_obs": int(m.n_obs[b, s])}
                for i, s in enumerate(keep)]

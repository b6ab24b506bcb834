"""Scan-to-grid matching: Gauss-Newton refinement and a multi-resolution correlative search.

``refine`` minimises by Levenberg-Marquardt, like Cartographer's Ceres matcher, the sum over points of ``(1 - M(T p))²``
(``M`` the bilinear probability of the grid) plus quadratic pulls towards a prior pose, coarse grid
first. ``search`` finds the best pose in a window by branch-and-bound over a pyramid of max-pooled
grids (Olson's multi-resolution correlative matching as used by Cartographer): a coarse cell's
value bounds every finer candidate inside it, so whole blocks of candidates are discarded at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.slam.grid import GridView, ProbabilityGrid
from h4lo.slam.kernels import match_terms


def _solve3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve a 3 x 3 symmetric positive definite system (closed form, no LAPACK call overhead)."""
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = a.tolist()
    b0, b1, b2 = b.tolist()
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    if abs(det) < 1e-300:
        return np.zeros(3)
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    return np.array([c00 * b0 + c01 * b1 + c02 * b2, c01 * b0 + c11 * b1 + c12 * b2,
                     c02 * b0 + c12 * b1 + c22 * b2]) / det


def _evaluate(grid: GridView, px: np.ndarray, py: np.ndarray, pose: np.ndarray, prior: np.ndarray,
              prior_sqrt_info: np.ndarray, w_occ: float) -> tuple[float, np.ndarray, np.ndarray, float]:
    """Cost, normal matrix J^T J, gradient J^T r and the mean probability at ``pose``."""
    h, w = grid.prob.shape
    cost, jtj, jtr, value = match_terms(grid.flat, h, w, grid.origin[0], grid.origin[1], 1.0 / grid.resolution,
                                        px, py, pose[0], pose[1], pose[2], w_occ)
    dp = pose - prior
    dp[2] = (dp[2] + np.pi) % (2 * np.pi) - np.pi
    rp = prior_sqrt_info @ dp
    return cost + float(rp @ rp), jtj + prior_sqrt_info.T @ prior_sqrt_info, jtr + prior_sqrt_info.T @ rp, value


_DIAG = np.diag_indices(3)


def refine(
    levels: list[GridView],
    points: np.ndarray,
    guess: np.ndarray,
    prior: np.ndarray | None = None,
    translation_weight: float = 10.0,
    rotation_weight: float = 40.0,
    iterations: int = 6,
    tol: float = 0.01,
    coarse_iterations: int = 3,
) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt pose refinement of sensor-frame ``points`` on grids ordered coarse → fine.

    Minimises ``sum (1 - M)^2 / n`` plus the weighted squared offset from ``prior`` (default: the
    guess), with ``translation_weight`` on position and ``rotation_weight`` on yaw; coarse levels get
    at most ``coarse_iterations`` iterations, the finest ``iterations``. Returns the refined pose and
    its mean interpolated probability on the finest grid.
    """
    pose = np.asarray(guess, float).copy()
    prior = pose.copy() if prior is None else np.asarray(prior, float)
    if len(points) == 0:
        return pose, 0.0
    px, py = np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1])
    w_occ = 1.0 / np.sqrt(len(points))
    c, s = np.cos(prior[2]), np.sin(prior[2])
    weights = np.array([[c * translation_weight, s * translation_weight, 0.0],
                        [-s * translation_weight, c * translation_weight, 0.0],
                        [0.0, 0.0, rotation_weight]])
    for level, grid in enumerate(levels):
        lam = 1e-3
        cost, h, g, value = _evaluate(grid, px, py, pose, prior, weights, w_occ)
        for _ in range(iterations if level == len(levels) - 1 else min(iterations, coarse_iterations)):
            accepted = False
            for _ in range(5):
                damped = h.copy()
                damped[_DIAG] += lam * (h[_DIAG] + 1e-9)
                step = -_solve3(damped, g)
                trial = _evaluate(grid, px, py, pose + step, prior, weights, w_occ)
                if trial[0] < cost:
                    accepted = True
                    break
                lam *= 10.0
            if not accepted:
                break
            pose = pose + step
            cost, h, g, value = trial
            lam = max(lam * 0.1, 1e-7)
            if abs(step[0]) + abs(step[1]) < tol * grid.resolution and abs(step[2]) < tol * 0.1:
                break
    pose[2] = (pose[2] + np.pi) % (2 * np.pi) - np.pi
    return pose, float(value)


@dataclass
class Pyramid:
    """Max-pooled copies of a grid's probabilities (uint8, 255 = 1): level k holds, at cell i,
    the maximum over cells [i, i + 2^k) in both axes. Arrays are padded by ``pad`` cells before
    and one cell after the grid, so that shifted look-ups stay inside."""

    origin: np.ndarray
    resolution: float
    pad: int
    levels: list[np.ndarray]

    @classmethod
    def build(cls, grid: ProbabilityGrid, depth: int) -> "Pyramid":
        pad = 2**depth - 1
        h, w = grid.shape
        base = np.zeros((h + pad + 1, w + pad + 1), np.uint8)
        base[pad : pad + h, pad : pad + w] = np.round(grid.prob * 255).astype(np.uint8)
        levels = [base]
        for k in range(1, depth + 1):
            s = 2 ** (k - 1)
            prev = levels[-1]
            cur = prev.copy()
            np.maximum(cur[:, :-s], prev[:, s:], out=cur[:, :-s])
            nxt = cur.copy()
            np.maximum(nxt[:-s, :], cur[s:, :], out=nxt[:-s, :])
            levels.append(nxt)
        return cls(grid.origin.copy(), grid.resolution, pad, levels)

    @property
    def depth(self) -> int:
        return len(self.levels) - 1


def angular_step(points: np.ndarray, resolution: float) -> float:
    """Cartographer's angular step: one cell of motion at the far (95th percentile) points."""
    if len(points) == 0:
        return 0.01
    d = max(float(np.percentile(np.hypot(points[:, 0], points[:, 1]), 95)), 4 * resolution)
    return float(np.arccos(1.0 - resolution**2 / (2.0 * d**2)))


def search(
    pyramid: Pyramid,
    points: np.ndarray,
    center: np.ndarray,
    linear_window: float,
    angular_window: float,
    min_score: float,
    beam: int = 256,
    min_angular_step: float = 0.0,
) -> tuple[np.ndarray, float] | None:
    """Best pose within ``±linear_window`` m and ``±angular_window`` rad of ``center`` whose score
    (mean probability of the points' cells) reaches ``min_score``; None when there is none. Angles
    are tried in Cartographer's step (one cell at the far points) or ``min_angular_step`` if larger."""
    if len(points) == 0:
        return None
    res = pyramid.resolution
    step = max(angular_step(points, res), min_angular_step)
    n_ang = int(np.ceil(angular_window / step))
    yaws = center[2] + step * np.arange(-n_ang, n_ang + 1)
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    px, py = points[:, 0][None, :], points[:, 1][None, :]
    cx = np.floor((center[0] + c * px - s * py - pyramid.origin[0]) / res).astype(np.int64)
    cy = np.floor((center[1] + s * px + c * py - pyramid.origin[1]) / res).astype(np.int64)
    cx += pyramid.pad
    cy += pyramid.pad
    n_pts = points.shape[0]
    win = int(np.ceil(linear_window / res))
    depth = min(pyramid.depth, max(int(np.ceil(np.log2(2 * win + 1))) - 1, 0))

    def evaluate(cand: np.ndarray, level: int) -> np.ndarray:
        arr = pyramid.levels[level]
        rows = np.clip(cy[cand[:, 0]] + cand[:, 2:3], 0, arr.shape[0] - 1)
        cols = np.clip(cx[cand[:, 0]] + cand[:, 1:2], 0, arr.shape[1] - 1)
        return arr[rows, cols].sum(axis=1, dtype=np.int64) / (255.0 * n_pts)

    def expand(cand: np.ndarray, level: int) -> np.ndarray:
        half = 2 ** (level - 1)
        kids = np.repeat(cand, 4, axis=0)
        kids[:, 1] += np.tile([0, half, 0, half], len(cand))
        kids[:, 2] += np.tile([0, 0, half, half], len(cand))
        return kids[(kids[:, 1] <= win) & (kids[:, 2] <= win)]

    offs = np.arange(-win, win + 1, 2**depth)
    a, ox, oy = np.meshgrid(np.arange(len(yaws)), offs, offs, indexing="ij")
    cand = np.column_stack([a.ravel(), ox.ravel(), oy.ravel()])
    scores = evaluate(cand, depth)
    keep = scores >= min_score
    cand, scores = cand[keep], scores[keep]
    if len(cand) == 0:
        return None
    order = np.argsort(-scores)
    cand, scores = cand[order], scores[order]
    # greedy dive from the best coarse candidate: its leaf score is the first lower bound
    dive = cand[:1]
    for level in range(depth, 0, -1):
        kids = expand(dive, level)
        dive = kids[[int(np.argmax(evaluate(kids, level - 1)))]]
    best = dive[0]
    best_score = float(evaluate(dive, 0)[0])
    threshold = max(min_score, best_score)
    for level in range(depth, 0, -1):
        cand = cand[scores > threshold][:beam]
        if len(cand) == 0:
            break
        cand = expand(cand, level)
        scores = evaluate(cand, level - 1)
        order = np.argsort(-scores)
        cand, scores = cand[order], scores[order]
        if level == 1 and len(cand) and scores[0] > best_score:
            best, best_score = cand[0], float(scores[0])
    if best_score < min_score:
        return None
    pose = np.array([center[0] + best[1] * res, center[1] + best[2] * res, yaws[best[0]]])
    pose[2] = np.arctan2(np.sin(pose[2]), np.cos(pose[2]))
    return pose, best_score

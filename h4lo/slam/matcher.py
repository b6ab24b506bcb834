"""Scan-to-grid matching: Gauss-Newton refinement and a multi-resolution correlative search.

``refine`` minimises by Levenberg-Marquardt, like Cartographer's Ceres matcher, the sum over points of ``(1 - M(T p))²``
(``M`` the bilinear probability of the grid) plus quadratic pulls towards a prior pose, coarse grid
first. ``search`` finds the best pose in a window by branch-and-bound over a pyramid of max-pooled
grids (Olson's multi-resolution correlative matching as used by Cartographer): a coarse cell's
value bounds every finer candidate inside it, so whole blocks of candidates are discarded at once;
the search is exact (depth first, compiled), so a wide window finds what a narrow one would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.slam.grid import GridView, ProbabilityGrid
from h4lo.slam.kernels import branch_and_bound, refine_level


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
    px, py = np.ascontiguousarray(points[:, 0], float), np.ascontiguousarray(points[:, 1], float)
    w_occ = 1.0 / np.sqrt(len(points))
    c, s = np.cos(prior[2]), np.sin(prior[2])
    weights = np.array([[c * translation_weight, s * translation_weight, 0.0],
                        [-s * translation_weight, c * translation_weight, 0.0],
                        [0.0, 0.0, rotation_weight]])
    value = 0.0
    for level, grid in enumerate(levels):
        h, w = grid.prob.shape
        its = iterations if level == len(levels) - 1 else min(iterations, coarse_iterations)
        pose, value = refine_level(grid.flat, h, w, grid.origin[0], grid.origin[1], 1.0 / grid.resolution, px, py,
                                   pose, prior, weights, w_occ, its, tol)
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
    levels: np.ndarray  # (depth + 1, H, W) uint8

    @classmethod
    def build(cls, grid: ProbabilityGrid | GridView, depth: int) -> "Pyramid":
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
        return cls(grid.origin.copy(), grid.resolution, pad, np.stack(levels))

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
    min_angular_step: float = 0.0,
    max_nodes: int = 20_000_000,
) -> tuple[np.ndarray, float] | None:
    """Best pose within ``±linear_window`` m and ``±angular_window`` rad of ``center`` whose score
    (mean probability of the points' cells) reaches ``min_score``; None when there is none. Angles
    are tried in Cartographer's step (one cell at the far points) or ``min_angular_step`` if larger.
    Exact branch-and-bound (``kernels.branch_and_bound``), cut after ``max_nodes`` scored candidates."""
    if len(points) == 0:
        return None
    res = pyramid.resolution
    step = max(angular_step(points, res), min_angular_step)
    n_ang = int(np.ceil(min(angular_window, np.pi) / step))
    yaws = center[2] + step * np.arange(-n_ang, n_ang + 1)
    if angular_window >= np.pi:  # the whole turn: every angle once
        yaws = center[2] + step * np.arange(-n_ang, n_ang)
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    px, py = points[:, 0][None, :], points[:, 1][None, :]
    cx = np.floor((center[0] + c * px - s * py - pyramid.origin[0]) / res).astype(np.int64) + pyramid.pad
    cy = np.floor((center[1] + s * px + c * py - pyramid.origin[1]) / res).astype(np.int64) + pyramid.pad
    win = int(np.ceil(linear_window / res))
    depth = min(pyramid.depth, max(int(np.ceil(np.log2(2 * win + 1))) - 1, 0))
    min_total = int(np.ceil(min_score * 255 * len(points) - 1e-9))
    a, ox, oy, total = branch_and_bound(pyramid.levels, cx, cy, win, depth, min_total, max_nodes)
    if total < 0:
        return None
    pose = np.array([center[0] + ox * res, center[1] + oy * res, yaws[a]])
    pose[2] = np.arctan2(np.sin(pose[2]), np.cos(pose[2]))
    return pose, total / (255.0 * len(points))

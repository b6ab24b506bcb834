"""Probability grids: log-odds occupancy with hit/miss updates and a matching view.

A grid covers an axis-aligned rectangle that grows as points arrive. Cell ``(row, col)`` covers
``[ox + col*r, ox + (col+1)*r) x [oy + row*r, oy + (row+1)*r)``. ``prob`` is the matching view:
the occupancy probability of observed cells and ``p_min`` for unobserved ones (Cartographer's
convention), updated in place as scans are inserted.
"""

from __future__ import annotations

import numpy as np

from h4lo.slam.kernels import ray_cells, update_cells


def logit(p: float) -> float:
    """Log-odds of a probability."""
    return float(np.log(p / (1.0 - p)))


def voxel_filter(points: np.ndarray, size: float) -> np.ndarray:
    """Keep the first point of every ``size`` x ``size`` cell (order preserved)."""
    if len(points) == 0 or size <= 0:
        return points
    keys = np.floor(points / size).astype(np.int64)
    key = keys[:, 0] * 1_000_003 + keys[:, 1]
    _, first = np.unique(key, return_index=True)
    return points[np.sort(first)]


def adaptive_voxel_filter(points: np.ndarray, size: float, max_points: int) -> np.ndarray:
    """Voxel filter whose cell grows by 1.5x until at most ``max_points`` points remain."""
    out = voxel_filter(points, size)
    while len(out) > max_points:
        size *= 1.5
        out = voxel_filter(points, size)
    return out


class GridView:
    """Probabilities on a regular grid (rows = +y) for matching, with a border of ``p_min``
    at least two cells wide so that look-ups clip into it instead of being masked."""

    BORDER = 2

    def __init__(self, resolution: float, origin: np.ndarray, prob: np.ndarray, p_min: float) -> None:
        b = self.BORDER
        self.resolution = float(resolution)
        self.origin = np.asarray(origin, float) - b * self.resolution
        self.prob = np.pad(prob.astype(np.float32), b, constant_values=p_min)
        self.flat = self.prob.reshape(-1)
        self.p_min = float(p_min)

    @property
    def shape(self) -> tuple[int, int]:
        return self.prob.shape  # type: ignore[return-value]


def _pool2(prob: np.ndarray, fill: float) -> np.ndarray:
    """Max over 2 x 2 blocks (odd sizes padded with ``fill``)."""
    h, w = prob.shape
    if h % 2 or w % 2:
        prob = np.pad(prob, ((0, h % 2), (0, w % 2)), constant_values=fill)
    return np.maximum(np.maximum(prob[0::2, 0::2], prob[1::2, 0::2]), np.maximum(prob[0::2, 1::2], prob[1::2, 1::2]))


def smoothed_levels(grid: "ProbabilityGrid", factors: tuple[int, ...], sigma: float) -> list[GridView]:
    """Views of ``grid`` for coarse-to-fine matching, largest factor first: max-pooled by each
    factor (powers of two) and Gaussian-smoothed by ``sigma`` cells to widen the basin of
    convergence; the finest level (factor 1) is left sharp so the final pose has no smoothing bias."""
    from scipy.ndimage import gaussian_filter

    pooled = {1: grid.prob}
    prob, f = grid.prob, 1
    while f < max(factors):
        prob, f = _pool2(prob, grid.p_min), f * 2
        pooled[f] = prob
    out = []
    for f in sorted(factors, reverse=True):
        if f not in pooled:
            raise ValueError(f"expected matching levels that are powers of two, got {f}")
        prob = pooled[f]
        if sigma > 0 and f > 1:
            prob = gaussian_filter(prob, sigma, mode="constant", cval=grid.p_min, truncate=2.0)
        out.append(GridView(grid.resolution * f, grid.origin, prob, grid.p_min))
    return out


class ProbabilityGrid:
    """A growing occupancy grid in log-odds with a probability view for matching.

    Its corner lies on the global lattice of its resolution (``origin = cell0 * resolution``), so
    integer cells computed once per scan serve every grid of that resolution."""

    def __init__(
        self,
        resolution: float,
        hit: float = 0.55,
        miss: float = 0.49,
        p_min: float = 0.1,
        p_max: float = 0.9,
        margin: float = 4.0,
        unknown: float | None = None,
    ) -> None:
        self.resolution = float(resolution)
        self.l_hit, self.l_miss = logit(hit), logit(miss)
        self.l_min, self.l_max = logit(p_min), logit(p_max)
        self.p_min = float(p_min if unknown is None else unknown)  # the value of unobserved cells
        self.margin_cells = int(np.ceil(margin / resolution))
        self.cell0 = np.zeros(2, np.int64)
        self.logodds = np.zeros((0, 0), np.float32)
        self.prob = np.zeros((0, 0), np.float32)
        self.known = np.zeros((0, 0), bool)
        self.stamp = np.zeros((0, 0), np.int32)  # the insert that last touched a cell
        self.inserts = 0

    @property
    def shape(self) -> tuple[int, int]:
        return self.prob.shape  # type: ignore[return-value]

    @property
    def origin(self) -> np.ndarray:
        """World position of the grid's lower-left corner."""
        return self.cell0 * self.resolution

    def cells(self, xy: np.ndarray) -> np.ndarray:
        """Global lattice cells (N, 2) of world points."""
        return np.floor(xy * (1.0 / self.resolution)).astype(np.int64)

    def _ensure(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Grow the grid so that the global cells lo..hi (inclusive) are inside it."""
        h, w = self.shape
        top = self.cell0 + np.array([w, h])
        if h and w and np.all(lo >= self.cell0) and np.all(hi < top):
            return
        new0 = lo - self.margin_cells
        new1 = hi + self.margin_cells + 1
        if h and w:
            new0, new1 = np.minimum(new0, self.cell0), np.maximum(new1, top)
        new_w, new_h = (int(v) for v in new1 - new0)
        logodds = np.zeros((new_h, new_w), np.float32)
        prob = np.full((new_h, new_w), self.p_min, np.float32)
        known = np.zeros((new_h, new_w), bool)
        stamp = np.zeros((new_h, new_w), np.int32)
        if h and w:
            c0, r0 = (int(v) for v in self.cell0 - new0)
            logodds[r0 : r0 + h, c0 : c0 + w] = self.logodds
            prob[r0 : r0 + h, c0 : c0 + w] = self.prob
            known[r0 : r0 + h, c0 : c0 + w] = self.known
            stamp[r0 : r0 + h, c0 : c0 + w] = self.stamp
        self.cell0, self.logodds, self.prob, self.known, self.stamp = new0, logodds, prob, known, stamp

    def insert(self, origin: np.ndarray, points_world: np.ndarray) -> None:
        """Insert one scan seen from ``origin``: hits at the points, misses along the rays."""
        if len(points_world):
            inv = 1.0 / self.resolution
            origin = np.asarray(origin, float)[:2]
            free = ray_cells(origin, np.ascontiguousarray(points_world, float), self.resolution, inv)
            self.insert_cells(self.cells(origin[None, :]), self.cells(points_world), free)

    def insert_cells(self, origin_cell: np.ndarray, hit: np.ndarray, free: np.ndarray) -> None:
        """Insert one scan given as global cells: a hit per ``hit`` cell, a miss per ``free`` cell,
        each cell updated at most once per scan (a hit wins over a miss)."""
        if len(hit) == 0:
            return
        allc = hit if not len(free) else np.vstack([hit, origin_cell])
        self._ensure(allc.min(0), allc.max(0))
        self.inserts += 1
        update_cells(self.logodds, self.prob, self.known, self.stamp, self.inserts, self.cell0,
                     np.ascontiguousarray(hit, np.int64), np.ascontiguousarray(free, np.int64).reshape(-1, 2),
                     self.l_hit, self.l_miss, self.l_min, self.l_max)

    def crop(self) -> None:
        """Shrink the grid to its observed cells plus one cell (call on a finished grid)."""
        rows = np.flatnonzero(self.known.any(1))
        cols = np.flatnonzero(self.known.any(0))
        if len(rows) == 0:
            return
        r0, r1 = max(rows[0] - 1, 0), min(rows[-1] + 2, self.shape[0])
        c0, c1 = max(cols[0] - 1, 0), min(cols[-1] + 2, self.shape[1])
        self.cell0 = self.cell0 + np.array([c0, r0])
        self.logodds = self.logodds[r0:r1, c0:c1].copy()
        self.prob = self.prob[r0:r1, c0:c1].copy()
        self.known = self.known[r0:r1, c0:c1].copy()
        self.stamp = self.stamp[r0:r1, c0:c1].copy()

    def score(self, xy: np.ndarray) -> float:
        """Mean cell probability at world points (p_min outside), the match score."""
        if len(xy) == 0:
            return 0.0
        h, w = self.shape
        c = self.cells(xy) - self.cell0
        inside = (c[:, 0] >= 0) & (c[:, 1] >= 0) & (c[:, 0] < w) & (c[:, 1] < h)
        vals = self.prob.reshape(-1)[np.where(inside, c[:, 1] * w + c[:, 0], 0)]
        return float(np.where(inside, vals, self.p_min).mean())

"""Probability grids: log-odds occupancy with hit/miss updates and a matching view.

A grid covers an axis-aligned rectangle that grows as points arrive. Cell ``(row, col)`` covers
``[ox + col*r, ox + (col+1)*r) x [oy + row*r, oy + (row+1)*r)``. ``prob`` is the matching view:
the occupancy probability of observed cells and ``p_min`` for unobserved ones (Cartographer's
convention), updated in place as scans are inserted.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from h4lo.slam.kernels import MEMO_SIZE, first_per_cell, insert_scan, insert_scans, pool2, scan_cells_box, smooth


def logit(p: float) -> float:
    """Log-odds of a probability."""
    return float(np.log(p / (1.0 - p)))


def voxel_filter(points: np.ndarray, size: float) -> np.ndarray:
    """Keep the first point of every ``size`` x ``size`` cell (order preserved)."""
    if len(points) == 0 or size <= 0:
        return points
    return points[first_per_cell(np.ascontiguousarray(points, np.float64), float(size))]


def adaptive_voxel_filter(points: np.ndarray, size: float, max_points: int) -> np.ndarray:
    """Voxel filter whose cell grows by 1.5x until at most ``max_points`` points remain."""
    out = voxel_filter(points, size)
    while len(out) > max_points:
        size *= 1.5
        out = voxel_filter(points, size)
    return out


class GridView:
    """Probabilities on a regular grid (rows = +y) for matching. Look-ups outside clip to the
    border cells, which must hold ``p_min``: a growing grid keeps a margin of unobserved cells
    around what it saw, a cropped one a cell, and pooled levels get a border of their own."""

    def __init__(self, resolution: float, origin: np.ndarray, prob: np.ndarray, p_min: float) -> None:
        self.resolution = float(resolution)
        self.origin = np.asarray(origin, float)
        self.prob = np.ascontiguousarray(prob, np.float32)
        self.flat = self.prob.reshape(-1)
        self.p_min = float(p_min)

    @property
    def shape(self) -> tuple[int, int]:
        return self.prob.shape  # type: ignore[return-value]


def smoothed_levels(grid: "ProbabilityGrid", factors: tuple[int, ...], sigma: float) -> list[GridView]:
    """Views of ``grid`` for coarse-to-fine matching, largest factor first: max-pooled by each
    factor (powers of two) and Gaussian-smoothed by ``sigma`` cells (kernel cut at two sigmas) to
    widen the basin of convergence; the finest level (factor 1) is the grid itself, sharp, so the
    final pose has no smoothing bias."""
    pooled = {1: grid.prob}
    prob, f = grid.prob, 1
    r0, r1, c0, c1 = grid.observed_box()  # p_min beyond: only the cells near them are computed
    while f < max(factors):
        r0, r1, c0, c1 = r0 // 2, (r1 + 1) // 2, c0 // 2, (c1 + 1) // 2
        prob, f = pool2(prob, grid.p_min, r0, r1, c0, c1), f * 2
        pooled[f] = prob, (r0, r1, c0, c1)
    radius = int(2.0 * sigma + 0.5)
    weights = np.exp(-0.5 * (np.arange(radius + 1) / sigma) ** 2) if sigma > 0 else np.ones(1)
    weights /= weights[0] + 2 * weights[1:].sum()
    out = []
    for f in sorted(factors, reverse=True):
        if f not in pooled:
            raise ValueError(f"expected matching levels that are powers of two, got {f}")
        if f > 1:
            prob, (r0, r1, c0, c1) = pooled[f]
            border = radius + 1
            padded = np.full((prob.shape[0] + 2 * border, prob.shape[1] + 2 * border), grid.p_min, np.float32)
            padded[border:-border, border:-border] = prob
            prob = padded
            if sigma > 0:
                prob = smooth(prob, weights, grid.p_min, r0 + border, r1 + border, c0 + border, c1 + border)
            origin = grid.origin - border * grid.resolution * f
        else:
            prob, origin = grid.prob, grid.origin
        out.append(GridView(grid.resolution * f, origin, prob, grid.p_min))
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
        self.stamp = np.zeros((0, 0), np.int32)  # the insert that last touched a cell (0: never observed)
        self.inserts = 0
        self._seen = np.array([[0, 0], [-1, -1]], np.int64)  # global cells: the corners of all inserted scans' boxes
        self._memo_keys = np.full(MEMO_SIZE, 0xFFFFFFFF, np.uint32)  # old log-odds' bits (a NaN: none yet)
        self._memo_prob = np.zeros(MEMO_SIZE, np.float32)  # -> the probability after a miss

    @property
    def known(self) -> np.ndarray:
        """The observed cells (bool, the grid's shape)."""
        return self.stamp > 0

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
        (x0, y0), (x_lo, y_lo), (x_hi, y_hi) = self.cell0.tolist(), lo.tolist(), hi.tolist()
        if h and w and x_lo >= x0 and y_lo >= y0 and x_hi < x0 + w and y_hi < y0 + h:
            return
        top = self.cell0 + np.array([w, h])
        new0 = lo - self.margin_cells
        new1 = hi + self.margin_cells + 1
        if h and w:
            new0, new1 = np.minimum(new0, self.cell0), np.maximum(new1, top)
        new_w, new_h = (int(v) for v in new1 - new0)
        logodds = np.zeros((new_h, new_w), np.float32)
        stamp = np.zeros((new_h, new_w), np.int32)
        if not (h and w):
            prob = np.full((new_h, new_w), self.p_min, np.float32)
        else:  # the old cells are copied, only the new ones around them filled (each cell written once)
            c0, r0 = (int(v) for v in self.cell0 - new0)
            logodds[r0 : r0 + h, c0 : c0 + w] = self.logodds
            stamp[r0 : r0 + h, c0 : c0 + w] = self.stamp
            prob = np.empty((new_h, new_w), np.float32)
            prob[:r0] = prob[r0 + h :] = self.p_min
            prob[r0 : r0 + h, :c0] = prob[r0 : r0 + h, c0 + w :] = self.p_min
            prob[r0 : r0 + h, c0 : c0 + w] = self.prob
        self.cell0, self.logodds, self.prob, self.stamp = new0, logodds, prob, stamp

    def observed_box(self) -> tuple[int, int, int, int]:
        """Rows r0..r1 and columns c0..c1 (exclusive) of the grid outside which every cell is
        unobserved (holds ``p_min``)."""
        (c0, r0), (c1, r1) = self._seen - self.cell0
        return int(r0), int(r1) + 1, int(c0), int(c1) + 1

    def _saw(self, lo: np.ndarray, hi: np.ndarray) -> None:
        if self._seen[1, 0] < self._seen[0, 0]:
            self._seen = np.array([lo, hi], np.int64)
        else:
            self._seen = np.array([np.minimum(self._seen[0], lo), np.maximum(self._seen[1], hi)])

    def insert(self, origin: np.ndarray, points_world: np.ndarray, miss_step: float = 1.0) -> None:
        """Insert one scan seen from ``origin``: a hit at each point, misses every ``miss_step``
        cells along the rays; each cell updated at most once per scan (a hit wins over a miss)."""
        if len(points_world) == 0:
            return
        origin = np.asarray(origin, float)[:2]
        pts = np.ascontiguousarray(points_world, float)
        lo, hi = scan_cells_box(pts, origin, 1.0 / self.resolution)
        self._ensure(lo, hi)
        self._saw(lo, hi)
        self.inserts += 1
        insert_scan(self.logodds, self.prob, self.stamp, self.inserts, self.cell0, origin, pts,
                    self.resolution * miss_step, 1.0 / self.resolution, self.l_hit, self.l_miss, self.l_min,
                    self.l_max, self._memo_keys, self._memo_prob, True, 0, self.shape[0])

    def insert_all(self, origins: np.ndarray, scans_world: list[np.ndarray], miss_step: float = 1.0,
                   threads: int = 2) -> None:
        """Insert scans in turn as :meth:`insert` would, into the log-odds only (``prob`` is left
        behind), the grid's rows shared out among ``threads`` threads (each cell is updated by one
        of them, in the scans' order)."""
        keep = [i for i, p in enumerate(scans_world) if len(p)]
        if not keep:
            return
        ends = np.ascontiguousarray(np.vstack([scans_world[i] for i in keep]), float)
        starts = np.ascontiguousarray(np.asarray(origins, float)[keep, :2])
        offsets = np.r_[0, np.cumsum([len(scans_world[i]) for i in keep])].astype(np.int64)
        every = np.vstack([ends, starts])
        lo, hi = self.cells(every.min(0)[None])[0], self.cells(every.max(0)[None])[0]
        self._ensure(lo, hi)
        self._saw(lo, hi)
        first = self.inserts + 1
        self.inserts += len(keep)
        bounds = np.linspace(0, self.shape[0], max(threads, 1) + 1).astype(int)

        def rows(row_lo: int, row_hi: int) -> None:
            insert_scans(self.logodds, self.stamp, first, self.cell0, starts, ends, offsets, self.resolution * miss_step,
                         1.0 / self.resolution, self.l_hit, self.l_miss, self.l_min, self.l_max, row_lo, row_hi)

        with ThreadPoolExecutor(len(bounds) - 1) as pool:
            list(pool.map(rows, bounds[:-1], bounds[1:]))

    def crop(self) -> None:
        """Shrink the grid to its observed cells plus one cell (call on a finished grid)."""
        known = self.known
        rows = np.flatnonzero(known.any(1))
        cols = np.flatnonzero(known.any(0))
        if len(rows) == 0:
            return
        r0, r1 = max(rows[0] - 1, 0), min(rows[-1] + 2, self.shape[0])
        c0, c1 = max(cols[0] - 1, 0), min(cols[-1] + 2, self.shape[1])
        self.cell0 = self.cell0 + np.array([c0, r0])
        self.logodds = self.logodds[r0:r1, c0:c1].copy()
        self.prob = self.prob[r0:r1, c0:c1].copy()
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

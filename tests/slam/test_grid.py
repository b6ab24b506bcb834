"""The probability grid's compiled shortcuts give what the plain definitions give, to the bit."""

import numpy as np

from h4lo.geometry import transform_points
from h4lo.slam.grid import ProbabilityGrid, smoothed_levels, voxel_filter
from h4lo.slam.kernels import pool2, smooth
from tests.slam.conftest import scan_at


def _scans(room, n, rng):
    poses = [np.array([2.0 + 0.6 * k, 2.0 + 0.3 * k, 0.4 * k]) for k in range(n)]
    return poses, [transform_points(p, scan_at(room, p, noise=0.01, rng=rng)) for p in poses]


def _reference_insert(lo, prob, stamp, scan, cell0, origin, ends, step, grid):
    """One scan's update as written out plainly: every touched cell's probability from its new
    log-odds (float64), never from a table."""
    def touch(x, y, change):
        inv = 1.0 / grid.resolution
        c, r = int(np.floor(x * inv)) - cell0[0], int(np.floor(y * inv)) - cell0[1]
        if stamp[r, c] == scan:
            return
        stamp[r, c] = scan
        v = min(max(float(lo[r, c]) + change, grid.l_min), grid.l_max)
        lo[r, c] = v
        prob[r, c] = 1.0 / (1.0 + np.exp(-v))

    for x, y in ends:
        touch(x, y, grid.l_hit)
    for x, y in ends:
        dx, dy = x - origin[0], y - origin[1]
        length = np.hypot(dx, dy)
        for j in range(max(int(np.floor(length / step)) - 1, 0)):
            frac = (j + 0.5) * step / length
            touch(origin[0] + frac * dx, origin[1] + frac * dy, grid.l_miss)


def test_insertion_matches_the_plain_update_to_the_bit(room):
    rng = np.random.default_rng(4)
    poses, scans = _scans(room, 6, rng)
    grid = ProbabilityGrid(0.05, unknown=0.5)
    for p, pts in zip(poses, scans):
        grid.insert(p[:2], pts[::4], 2.0)  # sized by the compiled insertion first
    lo, prob, stamp = grid.logodds.copy(), grid.prob.copy(), grid.stamp.copy()
    lo[:], prob[:], stamp[:] = 0.0, 0.5, 0
    for k, (p, pts) in enumerate(zip(poses, scans)):
        _reference_insert(lo, prob, stamp, k + 1, grid.cell0, p[:2], pts[::4], 0.1, grid)
    assert np.array_equal(grid.stamp, stamp)
    assert np.array_equal(grid.logodds, lo)
    assert np.array_equal(grid.prob, prob)  # the table of miss updates changes nothing


def test_threads_sharing_the_rows_build_the_same_map(room):
    rng = np.random.default_rng(5)
    poses, scans = _scans(room, 8, rng)
    one = ProbabilityGrid(0.05)
    for p, pts in zip(poses, scans):
        one.insert(p[:2], pts, 1.0)
    for threads in (1, 2, 3):
        many = ProbabilityGrid(0.05)
        many.insert_all(np.array(poses), scans, 1.0, threads=threads)
        # the same log-odds in the same cells (the two grids' margins differ)
        (c0, r0), (h, w) = one.cell0 - many.cell0, one.shape
        inside = np.zeros(many.shape, bool)
        inside[r0:r0 + h, c0:c0 + w] = True
        assert np.array_equal(many.logodds[inside].reshape(h, w), one.logodds)
        assert np.array_equal(many.stamp[inside].reshape(h, w) > 0, one.stamp > 0)
        assert not many.logodds[~inside].any() and not many.stamp[~inside].any()


def test_row_bands_skip_only_rays_samples_outside_them():
    # rays in every direction, horizontal and vertical ones among them, ending on cell borders
    rng = np.random.default_rng(8)
    origins = np.array([[0.0, 0.0], [1.05, -0.5], [-2.0, 3.0]])
    scans = []
    for o in origins:
        ang = np.r_[rng.uniform(-np.pi, np.pi, 300), 0.0, np.pi, np.pi / 2, -np.pi / 2]
        rng_m = np.r_[rng.uniform(0.05, 12.0, 300), 5.0, 5.0, 7.0, 7.0]
        pts = o + np.column_stack([np.cos(ang), np.sin(ang)]) * rng_m[:, None]
        pts[:20] = np.round(pts[:20] / 0.05) * 0.05  # on cell borders
        scans.append(pts)
    one = ProbabilityGrid(0.05)
    for o, pts in zip(origins, scans):
        one.insert(o, pts, 1.0)
    for threads in (2, 5, 13):
        many = ProbabilityGrid(0.05)
        many.insert_all(np.column_stack([origins, np.zeros(3)]), scans, 1.0, threads=threads)
        (c0, r0), (h, w) = one.cell0 - many.cell0, one.shape
        assert np.array_equal(many.logodds[r0:r0 + h, c0:c0 + w], one.logodds), threads
        assert np.array_equal(many.stamp[r0:r0 + h, c0:c0 + w] > 0, one.stamp > 0), threads


def test_matching_levels_near_the_observed_box_equal_the_whole_grid(room):
    rng = np.random.default_rng(6)
    for unknown in (0.5, 0.1, 0.3):
        grid = ProbabilityGrid(0.05, unknown=unknown)
        poses, scans = _scans(room, 3, rng)
        for p, pts in zip(poses, scans):
            grid.insert(p[:2], pts[pts[:, 0] < 6.0], 2.0)  # a box smaller than the grid's margins
        r0, r1, c0, c1 = grid.observed_box()
        assert 0 < r0 < r1 < grid.shape[0] and 0 < c0 < c1 < grid.shape[1]
        assert np.all(grid.prob[:r0] == np.float32(unknown)) and np.all(grid.prob[:, c1:] == np.float32(unknown))
        levels = smoothed_levels(grid, (4, 2, 1), 0.5)
        weights = np.exp(-0.5 * (np.arange(2) / 0.5) ** 2)
        weights /= weights[0] + 2 * weights[1]
        prob, big = grid.prob, 1 << 30
        for view, factor in zip(levels[-2::-1], (2, 4)):
            prob = pool2(prob, grid.p_min, 0, big, 0, big)  # every cell computed
            whole = smooth(np.pad(prob, 2, constant_values=grid.p_min), weights, grid.p_min, 0, big, 0, big)
            assert np.array_equal(view.prob, whole), (unknown, factor)
        assert levels[-1].prob is grid.prob


def test_voxel_filter_keeps_the_first_point_of_every_cell():
    rng = np.random.default_rng(7)
    for n, size in ((1, 0.05), (2, 0.1), (500, 0.05), (500, 0.5), (3000, 2.0)):
        pts = np.round(rng.normal(0, 4, (n, 2)), 2)
        pts[n // 2:] = pts[: n - n // 2][::-1]  # repeated cells, in another order
        cells = np.floor(pts / size).astype(np.int64)
        first = sorted({tuple(c): i for i, c in reversed(list(enumerate(cells.tolist())))}.values())
        assert np.array_equal(voxel_filter(pts, size), pts[first])

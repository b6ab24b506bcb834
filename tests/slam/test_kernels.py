"""The compiled kernels against plain numpy definitions on random input, to the bit."""

import numpy as np

from h4lo.slam.grid import GridView
from h4lo.slam.kernels import branch_and_bound, pool2, scan_cells_box, smooth
from h4lo.slam.matcher import Pyramid


def _clipped_scores(level: np.ndarray, cx: np.ndarray, cy: np.ndarray, win: int) -> np.ndarray:
    """Every candidate's score (angle, ox + win, oy + win): the sum of the level under the
    shifted points, look-ups clipped to the border."""
    h, w = level.shape
    off = np.arange(-win, win + 1)
    rows = np.clip(cy[:, None, None, :] + off[None, None, :, None], 0, h - 1)
    cols = np.clip(cx[:, None, None, :] + off[None, :, None, None], 0, w - 1)
    return level[rows, cols].astype(np.int64).sum(-1)  # (angles, ox, oy)


def test_branch_and_bound_finds_the_best_candidate_of_an_exhaustive_search():
    rng = np.random.default_rng(11)
    for trial in range(30):
        h, w = rng.integers(8, 40, 2)
        depth, win = int(rng.integers(0, 4)), int(rng.integers(0, 9))
        prob = rng.random((h, w)).astype(np.float32) ** 3
        pyramid = Pyramid.build(GridView(0.05, np.zeros(2), prob, 0.1), depth)
        n_ang, n_pts = int(rng.integers(1, 6)), int(rng.integers(1, 40))
        # points inside and, for some shifts, beyond the padded grid (the clipped look-ups)
        cx = rng.integers(-3, pyramid.levels.shape[2] + 3, (n_ang, n_pts))
        cy = rng.integers(-3, pyramid.levels.shape[1] + 3, (n_ang, n_pts))
        scores = _clipped_scores(pyramid.levels[0], cx, cy, win)
        best = int(scores.max())
        a, ox, oy, total = branch_and_bound(pyramid.levels, cx, cy, win, depth, 0, 10**9)
        assert total == best, trial
        assert scores[a, ox + win, oy + win] == best
        assert branch_and_bound(pyramid.levels, cx, cy, win, depth, best + 1, 10**9)[3] == -1


def test_branch_and_bound_scores_every_shift_with_the_borders_clipped():
    # one level (depth 0: every candidate a leaf), random values everywhere, points partly outside
    rng = np.random.default_rng(14)
    for trial in range(200):
        h, w = (int(v) for v in rng.integers(2, 12, 2))
        levels = rng.integers(0, 256, (1, h, w)).astype(np.uint8)
        win, n_ang, n_pts = int(rng.integers(0, 4)), int(rng.integers(1, 3)), int(rng.integers(1, 6))
        cx = rng.integers(-2, w + 2, (n_ang, n_pts))
        cy = rng.integers(-2, h + 2, (n_ang, n_pts))
        scores = _clipped_scores(levels[0], cx, cy, win)
        a, ox, oy, total = branch_and_bound(levels, cx, cy, win, 0, 0, 10**9)
        assert total == scores.max() == scores[a, ox + win, oy + win], trial


def _smoothed(prob: np.ndarray, weights: np.ndarray, fill: float, axis: int) -> np.ndarray:
    """The symmetric kernel ``weights`` (centre first) along ``axis``, ``fill`` beyond the ends,
    summed in float64 centre first and then pair by pair, stored as float32."""
    radius = len(weights) - 1
    wide = np.pad(prob.astype(np.float64), [(radius, radius) if a == axis else (0, 0) for a in (0, 1)],
                  constant_values=fill)
    n = prob.shape[axis]
    shifted = [np.take(wide, np.arange(radius + k, radius + k + n), axis=axis) for k in range(-radius, radius + 1)]
    acc = weights[0] * shifted[radius]
    for k in range(1, radius + 1):
        acc = acc + weights[k] * (shifted[radius - k] + shifted[radius + k])
    return acc.astype(np.float32)


def test_pooling_and_smoothing_equal_their_plain_definitions():
    rng = np.random.default_rng(12)
    for trial in range(40):
        h, w = (int(v) for v in rng.integers(1, 30, 2))
        fill = float(rng.choice([0.1, 0.5]))
        prob = rng.random((h, w)).astype(np.float32)
        padded = np.pad(prob, ((0, h % 2), (0, w % 2)), constant_values=np.float32(fill))
        pooled = padded.reshape((h + 1) // 2, 2, (w + 1) // 2, 2).max(axis=(1, 3))
        assert np.array_equal(pool2(prob, fill, 0, 1 << 30, 0, 1 << 30), pooled), trial
        sigma = float(rng.choice([0.5, 1.0, 1.6]))
        radius = int(2.0 * sigma + 0.5)
        weights = np.exp(-0.5 * (np.arange(radius + 1) / sigma) ** 2)
        weights /= weights[0] + 2 * weights[1:].sum()
        expected = _smoothed(_smoothed(prob, weights, fill, 1), weights, fill, 0)  # rows first, then columns
        assert np.array_equal(smooth(prob, weights, fill, 0, 1 << 30, 0, 1 << 30), expected), trial


def test_scan_cells_box_is_the_cells_of_the_bounding_box():
    rng = np.random.default_rng(13)
    for n in (1, 2, 50):
        pts = rng.normal(0, 5, (n, 2))
        origin = rng.normal(0, 5, 2)
        lo, hi = scan_cells_box(pts, origin, 20.0)
        assert np.array_equal(lo, np.floor(np.minimum(pts.min(0), origin) * 20.0).astype(np.int64))
        assert np.array_equal(hi, np.floor(np.maximum(pts.max(0), origin) * 20.0).astype(np.int64))

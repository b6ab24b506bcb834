"""Compiled inner loops of the grid SLAM (numba): the matcher's cost terms and the ray casting of
scan insertion. A profile of MIT CSAIL put 70 % of the run in these two (numpy's temporaries per
point and per ray sample); compiled they take a few percent. ``cache=True`` keeps the machine code
between runs (``__pycache__``), so only the first run pays the compile (a few seconds)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, fastmath=False)
def match_terms(flat: np.ndarray, h: int, w: int, ox: float, oy: float, inv: float, px: np.ndarray,
                py: np.ndarray, x: float, y: float, yaw: float, w_occ: float):
    """For sensor-frame points (px, py) at pose (x, y, yaw) on a grid view (``flat`` probabilities,
    ``h`` x ``w``, lower-left corner (ox, oy), 1/resolution ``inv``): the cost sum r², the normal
    matrix J^T J (3 x 3), the gradient J^T r (3) and the mean bilinear probability, with
    r = w_occ (1 - M(T p)) (bilinear between cell centres, clipped to the view's border)."""
    c, s = np.cos(yaw), np.sin(yaw)
    jtj = np.zeros((3, 3))
    jtr = np.zeros(3)
    cost = 0.0
    total = 0.0
    for i in range(px.shape[0]):
        wx = x + c * px[i] - s * py[i]
        wy = y + s * px[i] + c * py[i]
        ux = (wx - ox) * inv - 0.5
        uy = (wy - oy) * inv - 0.5
        x0, y0 = np.floor(ux), np.floor(uy)
        fx, fy = ux - x0, uy - y0
        col = min(max(int(x0), 0), w - 2)
        row = min(max(int(y0), 0), h - 2)
        base = row * w + col
        v00, v10, v01, v11 = flat[base], flat[base + 1], flat[base + w], flat[base + w + 1]
        a = v00 + fx * (v10 - v00)
        b = v01 + fx * (v11 - v01)
        value = a + fy * (b - a)
        gx = (v10 - v00 + fy * (v11 - v01 - v10 + v00)) * inv
        gy = (b - a) * inv
        r = w_occ * (1.0 - value)
        j0 = -w_occ * gx
        j1 = -w_occ * gy
        j2 = j0 * (y - wy) + j1 * (wx - x)
        cost += r * r
        total += value
        jtr[0] += j0 * r
        jtr[1] += j1 * r
        jtr[2] += j2 * r
        jtj[0, 0] += j0 * j0
        jtj[0, 1] += j0 * j1
        jtj[0, 2] += j0 * j2
        jtj[1, 1] += j1 * j1
        jtj[1, 2] += j1 * j2
        jtj[2, 2] += j2 * j2
    jtj[1, 0], jtj[2, 0], jtj[2, 1] = jtj[0, 1], jtj[0, 2], jtj[1, 2]
    return cost, jtj, jtr, total / max(px.shape[0], 1)


@numba.njit(cache=True)
def ray_cells(origin: np.ndarray, ends: np.ndarray, step: float, inv: float) -> np.ndarray:
    """Global cells (K, 2) of the samples every ``step`` along each ray origin → end, stopping one
    step short of the end, floored by ``inv`` = 1/resolution."""
    n_total = 0
    counts = np.empty(ends.shape[0], np.int64)
    for i in range(ends.shape[0]):
        length = np.hypot(ends[i, 0] - origin[0], ends[i, 1] - origin[1])
        counts[i] = max(int(np.floor(length / step)) - 1, 0)
        n_total += counts[i]
    out = np.empty((n_total, 2), np.int64)
    k = 0
    for i in range(ends.shape[0]):
        dx, dy = ends[i, 0] - origin[0], ends[i, 1] - origin[1]
        length = np.hypot(dx, dy)
        for j in range(counts[i]):
            frac = (j + 0.5) * step / length
            out[k, 0] = int(np.floor((origin[0] + frac * dx) * inv))
            out[k, 1] = int(np.floor((origin[1] + frac * dy) * inv))
            k += 1
    return out


@numba.njit(cache=True)
def update_cells(logodds: np.ndarray, prob: np.ndarray, known: np.ndarray, stamp: np.ndarray, scan: int,
                 cell0: np.ndarray, hit: np.ndarray, free: np.ndarray, l_hit: float, l_miss: float,
                 l_min: float, l_max: float) -> None:
    """One scan's update of a log-odds grid (2D arrays, rows = +y, global cells offset by ``cell0``):
    a hit per ``hit`` cell, then a miss per ``free`` cell not hit; each cell at most once per
    scan (``stamp`` holds the scan number that last touched a cell)."""
    flat = (logodds.reshape(-1), prob.reshape(-1), known.reshape(-1), stamp.reshape(-1))
    _update(flat, logodds.shape[1], scan, cell0, hit, l_hit, l_min, l_max)
    _update(flat, logodds.shape[1], scan, cell0, free, l_miss, l_min, l_max)


@numba.njit(cache=True)
def _update(flat, w: int, scan: int, cell0: np.ndarray, cells: np.ndarray, step: float, low: float,
            high: float) -> None:
    lo, p, kn, st = flat
    for i in range(cells.shape[0]):
        idx = (cells[i, 1] - cell0[1]) * w + (cells[i, 0] - cell0[0])
        if st[idx] == scan:
            continue
        st[idx] = scan
        v = min(max(lo[idx] + step, low), high)
        lo[idx] = v
        p[idx] = 1.0 / (1.0 + np.exp(-v))
        kn[idx] = True

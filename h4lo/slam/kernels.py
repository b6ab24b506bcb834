"""Compiled inner loops of the grid SLAM (numba): the matcher's cost terms and its
Levenberg-Marquardt iterations, the exact branch-and-bound of the correlative search, and the
ray casting with the cell update of scan insertion. Profiles of MIT CSAIL and ACES put most of
a run in these (numpy's temporaries per point, per candidate and per ray sample, Python's
overhead per iteration). ``cache=True`` keeps the machine code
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
def _prior_terms(pose: np.ndarray, prior: np.ndarray, weights: np.ndarray):
    """The prior's cost, normal matrix and gradient (weights: the 3 x 3 square root of its information)."""
    dp = pose - prior
    dp[2] = (dp[2] + np.pi) % (2 * np.pi) - np.pi
    rp = weights @ dp
    return rp @ rp, weights.T @ weights, weights.T @ rp


@numba.njit(cache=True)
def _solve3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve a 3 x 3 symmetric system in closed form (zeros when singular)."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[1, 2]
    c01 = a[0, 2] * a[1, 2] - a[0, 1] * a[2, 2]
    c02 = a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    out = np.zeros(3)
    if abs(det) < 1e-300:
        return out
    c11 = a[0, 0] * a[2, 2] - a[0, 2] * a[0, 2]
    c12 = a[0, 1] * a[0, 2] - a[0, 0] * a[1, 2]
    c22 = a[0, 0] * a[1, 1] - a[0, 1] * a[0, 1]
    out[0] = (c00 * b[0] + c01 * b[1] + c02 * b[2]) / det
    out[1] = (c01 * b[0] + c11 * b[1] + c12 * b[2]) / det
    out[2] = (c02 * b[0] + c12 * b[1] + c22 * b[2]) / det
    return out


@numba.njit(cache=True)
def refine_level(flat: np.ndarray, h: int, w: int, ox: float, oy: float, inv: float, px: np.ndarray,
                 py: np.ndarray, pose: np.ndarray, prior: np.ndarray, weights: np.ndarray, w_occ: float,
                 iterations: int, tol: float):
    """Levenberg-Marquardt on one grid view (see ``match_terms``) with a quadratic prior; returns
    the pose and the mean probability of the points there."""
    pose = pose.copy()
    lam = 1e-3
    cost, jtj, jtr, value = match_terms(flat, h, w, ox, oy, inv, px, py, pose[0], pose[1], pose[2], w_occ)
    pc, ph, pg = _prior_terms(pose, prior, weights)
    cost, jtj, jtr = cost + pc, jtj + ph, jtr + pg
    res = 1.0 / inv
    for _ in range(iterations):
        accepted = False
        step = np.zeros(3)
        t_cost, t_jtj, t_jtr, t_value = cost, jtj, jtr, value
        for _ in range(5):
            damped = jtj.copy()
            for i in range(3):
                damped[i, i] += lam * (jtj[i, i] + 1e-9)
            step = -_solve3(damped, jtr)
            trial = pose + step
            t_cost, t_jtj, t_jtr, t_value = match_terms(flat, h, w, ox, oy, inv, px, py, trial[0], trial[1],
                                                        trial[2], w_occ)
            pc, ph, pg = _prior_terms(trial, prior, weights)
            t_cost, t_jtj, t_jtr = t_cost + pc, t_jtj + ph, t_jtr + pg
            if t_cost < cost:
                accepted = True
                break
            lam *= 10.0
        if not accepted:
            break
        pose = pose + step
        cost, jtj, jtr, value = t_cost, t_jtj, t_jtr, t_value
        lam = max(lam * 0.1, 1e-7)
        if abs(step[0]) + abs(step[1]) < tol * res and abs(step[2]) < tol * 0.1:
            break
    return pose, value


@numba.njit(cache=True)
def _bnb_score(levels: np.ndarray, flat: np.ndarray, level: int, cx: np.ndarray, cy: np.ndarray, cells: np.ndarray,
               box: np.ndarray, a: int, ox: int, oy: int) -> int:
    """Sum of the level's values (0-255) under the points at angle a shifted by (ox, oy) cells,
    look-ups outside clipped to the border. ``cells`` holds the points' flat cells (row * W +
    col) per angle and ``box`` their bounding box per angle (column min, max, row min, max): a
    shift that keeps the box inside needs no clipping, one flat look-up per point."""
    h, w = levels.shape[1], levels.shape[2]
    total = 0
    if box[a, 0] + ox >= 0 and box[a, 1] + ox < w and box[a, 2] + oy >= 0 and box[a, 3] + oy < h:
        off = level * h * w + oy * w + ox
        for p in range(cells.shape[1]):
            total += flat[off + cells[a, p]]
        return total
    for p in range(cx.shape[1]):
        r = min(max(cy[a, p] + oy, 0), h - 1)
        c = min(max(cx[a, p] + ox, 0), w - 1)
        total += levels[level, r, c]
    return total


@numba.njit(cache=True)
def branch_and_bound(levels: np.ndarray, cx: np.ndarray, cy: np.ndarray, win: int, depth: int, min_total: int,
                     max_nodes: int):
    """Exact branch-and-bound (Cartographer's) over angles and cell offsets within ±win: level k of
    ``levels`` (K, H, W, C-contiguous) holds at cell i the maximum over cells [i, i + 2^k), so a
    candidate's score there bounds every offset it covers. Depth first, best child first (ties in
    the order the children are made); a branch is cut once its bound is no better than the best
    leaf so far. Returns (angle, ox, oy, total) of the best leaf whose total reaches ``min_total``
    (total -1 when none), after at most ``max_nodes`` scores."""
    n_ang = cx.shape[0]
    w = levels.shape[2]
    flat = levels.reshape(-1)
    cells = cy * w + cx
    box = np.empty((n_ang, 4), np.int64)
    for a in range(n_ang):
        box[a, 0], box[a, 1], box[a, 2], box[a, 3] = cx[a].min(), cx[a].max(), cy[a].min(), cy[a].max()
    step = 1 << depth
    n_off = (2 * win) // step + 1
    n_top = n_ang * n_off * n_off
    top_a = np.empty(n_top, np.int64)
    top_x = np.empty(n_top, np.int64)
    top_y = np.empty(n_top, np.int64)
    top_s = np.empty(n_top, np.int64)
    k = 0
    for a in range(n_ang):
        for i in range(n_off):
            for j in range(n_off):
                top_a[k], top_x[k], top_y[k] = a, -win + i * step, -win + j * step
                top_s[k] = _bnb_score(levels, flat, depth, cx, cy, cells, box, a, top_x[k], top_y[k])
                k += 1
    order = np.argsort(-top_s)
    best, best_a, best_x, best_y = min_total - 1, -1, 0, 0
    nodes = n_top
    cap = 4 * (depth + 1) + 1
    st_a = np.empty(cap, np.int64)
    st_x = np.empty(cap, np.int64)
    st_y = np.empty(cap, np.int64)
    st_l = np.empty(cap, np.int64)
    st_s = np.empty(cap, np.int64)
    kid_x = np.empty(4, np.int64)
    kid_y = np.empty(4, np.int64)
    kid_s = np.empty(4, np.int64)
    for t in order:
        if top_s[t] <= best or nodes >= max_nodes:
            break
        st_a[0], st_x[0], st_y[0], st_l[0], st_s[0] = top_a[t], top_x[t], top_y[t], depth, top_s[t]
        sp = 1
        while sp > 0:
            sp -= 1
            a, x, y, lvl, s = st_a[sp], st_x[sp], st_y[sp], st_l[sp], st_s[sp]
            if s <= best:
                continue
            if lvl == 0:
                best, best_a, best_x, best_y = s, a, x, y
                continue
            half = 1 << (lvl - 1)
            n_kids = 0
            for dx in (0, half):
                for dy in (0, half):
                    if x + dx <= win and y + dy <= win:
                        kx, ky = x + dx, y + dy
                        ks = _bnb_score(levels, flat, lvl - 1, cx, cy, cells, box, a, kx, ky)
                        m = n_kids  # insertion sort, ascending and stable: the best child is popped first
                        while m > 0 and kid_s[m - 1] > ks:
                            kid_x[m], kid_y[m], kid_s[m] = kid_x[m - 1], kid_y[m - 1], kid_s[m - 1]
                            m -= 1
                        kid_x[m], kid_y[m], kid_s[m] = kx, ky, ks
                        n_kids += 1
            nodes += n_kids
            for i in range(n_kids):
                if kid_s[i] > best:
                    st_a[sp], st_x[sp], st_y[sp], st_l[sp], st_s[sp] = a, kid_x[i], kid_y[i], lvl - 1, kid_s[i]
                    sp += 1
    return best_a, best_x, best_y, best if best_a >= 0 else -1


MEMO_SIZE = 4096  # entries of a grid's table of miss updates (a power of two)


@numba.njit(cache=True, nogil=True)
def _samples_near_rows(oy: float, dy: float, length: float, step: float, inv: float, row_lo: int, row_hi: int,
                       n: int) -> tuple[int, int]:
    """The range j0..j1 (exclusive) of a ray's samples j < n (at y = oy + (j + 0.5) step / length
    dy) that holds every sample in the global rows row_lo..row_hi, with two samples to spare on
    either side (the row is monotone along the ray; the caller still checks each sample)."""
    if dy == 0.0:
        return 0, n
    a = ((row_lo / inv - oy) / dy * length / step) - 0.5
    b = ((row_hi / inv - oy) / dy * length / step) - 0.5
    lo, hi = max(min(a, b), -4.0), min(max(a, b), n + 4.0)
    j0, j1 = max(int(np.floor(lo)) - 2, 0), min(int(np.ceil(hi)) + 3, n)
    return j0, max(j0, j1)


@numba.njit(cache=True, nogil=True)
def insert_scan(logodds: np.ndarray, prob: np.ndarray, stamp: np.ndarray, scan: int, cell0: np.ndarray,
                origin: np.ndarray, ends: np.ndarray, step: float, inv: float, l_hit: float, l_miss: float,
                l_min: float, l_max: float, memo_keys: np.ndarray, memo_prob: np.ndarray, with_prob: bool,
                row_lo: int, row_hi: int) -> None:
    """One scan's update of a log-odds grid (rows = +y, global cells offset by ``cell0``): a hit at
    every end point, then a miss at the samples every ``step`` along each ray origin → end (stopping
    one step short of the end) not hit; each cell at most once per scan (``stamp`` holds the scan
    number that last touched a cell; 0 = never observed). With ``with_prob`` the probability view
    ``prob`` follows; a miss's new probability depends only on the cell's old log-odds, so it is
    looked up in the table ``memo_keys`` / ``memo_prob`` (the old log-odds' bits → probability,
    ``MEMO_SIZE`` entries, direct-mapped) and only computed when not there: most cells share a few
    histories, and the exponential was a third of the insertion's time. Only cells of the grid's
    rows ``row_lo`` to ``row_hi`` (exclusive) are touched: threads that share out the rows make
    the same grid as one thread doing all."""
    w = logodds.shape[1]
    lo, p, st = logodds.reshape(-1), prob.reshape(-1), stamp.reshape(-1)
    bits = lo.view(np.uint32)
    mask = np.uint32(memo_keys.shape[0] - 1)
    for i in range(ends.shape[0]):
        row = int(np.floor(ends[i, 1] * inv)) - cell0[1]
        if row < row_lo or row >= row_hi:
            continue
        idx = row * w + int(np.floor(ends[i, 0] * inv)) - cell0[0]
        if st[idx] == scan:
            continue
        st[idx] = scan
        v = min(max(lo[idx] + l_hit, l_min), l_max)
        lo[idx] = v
        if with_prob:
            p[idx] = 1.0 / (1.0 + np.exp(-v))
    band = row_lo > 0 or row_hi < logodds.shape[0]
    for i in range(ends.shape[0]):
        dx, dy = ends[i, 0] - origin[0], ends[i, 1] - origin[1]
        length = np.hypot(dx, dy)
        j0, j1 = 0, max(int(np.floor(length / step)) - 1, 0)
        if band:
            j0, j1 = _samples_near_rows(origin[1], dy, length, step, inv, cell0[1] + row_lo, cell0[1] + row_hi, j1)
        for j in range(j0, j1):
            frac = (j + 0.5) * step / length
            row = int(np.floor((origin[1] + frac * dy) * inv)) - cell0[1]
            if row < row_lo or row >= row_hi:
                continue
            idx = row * w + int(np.floor((origin[0] + frac * dx) * inv)) - cell0[0]
            if st[idx] == scan:
                continue
            st[idx] = scan
            old = bits[idx]
            v = min(max(lo[idx] + l_miss, l_min), l_max)
            lo[idx] = v
            if with_prob:
                slot = ((old * np.uint32(2654435761)) >> np.uint32(16)) & mask
                if memo_keys[slot] != old:
                    memo_keys[slot] = old
                    memo_prob[slot] = 1.0 / (1.0 + np.exp(-v))
                p[idx] = memo_prob[slot]


@numba.njit(cache=True)
def scan_cells_box(points: np.ndarray, origin: np.ndarray, inv: float) -> tuple[np.ndarray, np.ndarray]:
    """The lowest and highest global cells (x, y) of the box around the points (N, 2) and the
    origin, cells of size 1 / ``inv``."""
    lo = origin[:2].copy()
    hi = origin[:2].copy()
    for i in range(points.shape[0]):
        for d in range(2):
            lo[d] = min(lo[d], points[i, d])
            hi[d] = max(hi[d], points[i, d])
    return np.floor(lo * inv).astype(np.int64), np.floor(hi * inv).astype(np.int64)


@numba.njit(cache=True, nogil=True)
def insert_scans(logodds: np.ndarray, stamp: np.ndarray, first: int, cell0: np.ndarray, origins: np.ndarray,
                 ends: np.ndarray, offsets: np.ndarray, step: float, inv: float, l_hit: float, l_miss: float,
                 l_min: float, l_max: float, row_lo: int, row_hi: int) -> None:
    """``insert_scan`` of scans in turn into the log-odds only (scan s: the end points
    ``ends[offsets[s]:offsets[s + 1]]`` seen from ``origins[s]``, numbered ``first + s``), within
    rows ``row_lo`` to ``row_hi``; releases the GIL, so threads can fill a grid's rows side by side."""
    none_f = np.zeros((1, 1), np.float32)
    keys, probs = np.zeros(1, np.uint32), np.zeros(1, np.float32)
    for s in range(origins.shape[0]):
        insert_scan(logodds, none_f, stamp, first + s, cell0, origins[s], ends[offsets[s]:offsets[s + 1]], step, inv,
                    l_hit, l_miss, l_min, l_max, keys, probs, False, row_lo, row_hi)


@numba.njit(cache=True)
def pool2(prob: np.ndarray, fill: float, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
    """Maximum over 2 x 2 blocks (an odd last row or column padded with ``fill``), computed for the
    output cells of rows r0..r1 and columns c0..c1 (exclusive); ``prob`` must hold ``fill`` (as
    float32) outside their blocks, and so does the output there."""
    h, w = prob.shape
    oh, ow = (h + 1) // 2, (w + 1) // 2
    out = np.full((oh, ow), fill, np.float32)
    pad = np.float32(fill)
    for r in range(max(r0, 0), min(r1, oh)):
        top = prob[2 * r]
        two_rows = 2 * r + 1 < h
        bottom = prob[2 * r + 1] if two_rows else top
        for c in range(max(c0, 0), min(c1, ow)):
            cc = 2 * c
            if cc + 1 < w:
                m = max(top[cc], top[cc + 1])
                out[r, c] = max(m, max(bottom[cc], bottom[cc + 1])) if two_rows else max(m, pad)
            else:
                out[r, c] = max(max(top[cc], pad), bottom[cc] if two_rows else pad)
    return out


@numba.njit(cache=True)
def _near_row_end(row: np.ndarray, weights: np.ndarray, fill: float, c: int) -> float:
    """The symmetric kernel ``weights`` at cell c of ``row``, ``fill`` beyond its ends."""
    acc = weights[0] * row[c]
    for k in range(1, weights.shape[0]):
        left = row[c - k] if c - k >= 0 else fill
        right = row[c + k] if c + k < row.shape[0] else fill
        acc += weights[k] * (left + right)
    return acc


@numba.njit(cache=True)
def _smooth_along_rows(src: np.ndarray, dst: np.ndarray, weights: np.ndarray, fill: float, r0: int, r1: int,
                       c0: int, c1: int) -> None:
    """``dst[r, c]`` = the symmetric kernel ``weights`` (centre first) along row r of ``src``,
    ``fill`` beyond its ends, for rows r0..r1 and columns c0..c1 (exclusive, within the array)."""
    w = src.shape[1]
    radius = weights.shape[0] - 1
    for r in range(r0, r1):
        row, out = src[r], dst[r]
        lo, hi = max(c0, radius), min(c1, w - radius)  # the columns whose kernel stays inside the row
        for c in range(c0, min(c1, radius)):
            out[c] = _near_row_end(row, weights, fill, c)
        for c in range(max(c0, w - radius, radius), c1):
            out[c] = _near_row_end(row, weights, fill, c)
        if radius == 1:  # the matching levels' kernel, written out
            w0, w1 = weights[0], weights[1]
            for c in range(lo, hi):
                out[c] = w0 * row[c] + w1 * (np.float64(row[c - 1]) + np.float64(row[c + 1]))
            continue
        for c in range(lo, hi):
            acc = weights[0] * row[c]
            for k in range(1, radius + 1):
                acc += weights[k] * (np.float64(row[c - k]) + np.float64(row[c + k]))
            out[c] = acc


@numba.njit(cache=True)
def smooth(prob: np.ndarray, weights: np.ndarray, fill: float, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
    """Separable convolution with the symmetric kernel ``weights`` (centre first), ``fill`` outside,
    of an array that holds ``fill`` (as float32) outside rows r0..r1 and columns c0..c1
    (exclusive): only the cells within the kernel's radius of them are computed, the others keep
    ``fill`` (the convolution of a constant, to float32's precision)."""
    h, w = prob.shape
    radius = weights.shape[0] - 1
    cl, ch = max(c0 - radius, 0), min(c1 + radius, w)
    tmp = np.full((h, w), fill, np.float32)
    _smooth_along_rows(prob, tmp, weights, fill, max(r0, 0), min(r1, h), cl, ch)
    out = np.full((h, w), fill, np.float32)
    for r in range(max(r0 - radius, 0), min(r1 + radius, h)):
        mid, dst = tmp[r], out[r]
        if radius == 1 and 1 <= r < h - 1:  # inside, the matching levels' kernel written out
            w0, w1 = weights[0], weights[1]
            down, up = tmp[r - 1], tmp[r + 1]
            for c in range(cl, ch):
                dst[c] = w0 * mid[c] + w1 * (np.float64(down[c]) + np.float64(up[c]))
            continue
        inside = radius <= r < h - radius
        for c in range(cl, ch):
            acc = weights[0] * mid[c]
            if inside:
                for k in range(1, radius + 1):
                    acc += weights[k] * (np.float64(tmp[r - k, c]) + np.float64(tmp[r + k, c]))
            else:
                for k in range(1, radius + 1):
                    down = tmp[r - k, c] if r - k >= 0 else fill
                    up = tmp[r + k, c] if r + k < h else fill
                    acc += weights[k] * (down + up)
            dst[c] = acc
    return out


@numba.njit(cache=True)
def first_per_cell(points: np.ndarray, size: float) -> np.ndarray:
    """Indices (ascending) of the first point in every ``size`` x ``size`` cell."""
    n = points.shape[0]
    keys = np.empty(n, np.int64)
    for i in range(n):
        keys[i] = np.int64(np.floor(points[i, 0] / size)) * 1_000_003 + np.int64(np.floor(points[i, 1] / size))
    order = np.argsort(keys)
    keep = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        if i == 0 or keys[order[i]] != keys[order[i - 1]]:
            keep[m] = order[i]
            m += 1
        else:
            keep[m - 1] = min(keep[m - 1], order[i])
    return np.sort(keep[:m])

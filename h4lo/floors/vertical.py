"""The helmet's vertical motion from its IMU: gravity-aligned acceleration, integrated twice with
the drift removed wherever the walk is level.

A walker's head bobs but does not climb while the floor is level: over a couple of seconds its
vertical velocity averages zero, standing, sitting (after the sitting down) or walking alike. So
the accelerometer's bias, which integration turns into a growing velocity, is read off the level
stretches themselves: the windowed velocity is averaged there (per block of ``drift_block_s``)
and interpolated across the stretches that climb. Those are found as the
velocity that stays away from the level's for longer than a step: stairs (0.3-0.5 m/s), lifts and
escalators (0.5-1.5 m/s). Nothing here knows about floors; :mod:`h4lo.floors.detect` cuts the
height into them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import binary_dilation, median_filter, uniform_filter1d

from h4lo.errors import H4loError

GRAVITY = 9.80665  # m/s^2, only to recognise a specific force in m/s^2 (the level's own is measured)
GRID_HZ = 10.0  # rate of the height track


@dataclass
class VerticalMotion:
    """Gravity-aligned motion of the IMU on a regular grid (``GRID_HZ``).

    ``velocity`` is the drift-free vertical velocity averaged over the window, ``height`` the
    vertical position (m, 0 at the start), ``climbing`` where the velocity stays off the level's,
    ``shaking`` the acceleration's step energy (m/s^2, std above 1 Hz over the window)."""

    t: np.ndarray
    velocity: np.ndarray
    height: np.ndarray
    climbing: np.ndarray
    shaking: np.ndarray

    def at(self, t: np.ndarray) -> np.ndarray:
        """Height (m) at times ``t`` (linear between grid points, held beyond the ends)."""
        return np.interp(t, self.t, self.height)


def world_up_in_body(imu: dict[str, np.ndarray], acc: np.ndarray) -> np.ndarray | None:
    """The world's z axis in the body frame (N, 3) of every sample, from the fused orientation
    (``qw qx qy qz``, normalised): of its body-to-world and world-to-body readings, the one that
    turns the specific force ``acc`` (N, 3) nearest to straight up; None without the quaternion
    or when it is not about unit length."""
    if not all(k in imu for k in ("qw", "qx", "qy", "qz")):
        return None
    w, x, y, z = (np.asarray(imu[k], float) for k in ("qw", "qx", "qy", "qz"))
    norm = np.sqrt(w * w + x * x + y * y + z * z)
    if not (np.all(np.isfinite(norm)) and np.median(np.abs(norm - 1.0)) < 0.05):
        return None
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    ups = [np.column_stack([2 * (x * z - s * w * y), 2 * (y * z + s * w * x), 1 - 2 * (x * x + y * y)]) for s in (1.0, -1.0)]
    return max(ups, key=lambda u: float(np.median(np.sum(u * acc, axis=1))))


def vertical_specific_force(imu: dict[str, np.ndarray], where: str = "imu") -> np.ndarray:
    """The specific force along gravity (m/s^2, about +9.8 at rest) of every IMU sample.

    With the fused orientation (``qw qx qy qz``; body to world or world to body, whichever turns
    the force nearer to straight up) the body-frame acceleration is turned into the world frame;
    without it, or when the turned force does not point up on average, gravity's direction is the
    acceleration's 1-s running mean."""
    acc = np.column_stack([np.asarray(imu[k], float) for k in ("ax", "ay", "az")])
    if not np.isfinite(acc).all():
        bad = int(np.flatnonzero(~np.isfinite(acc).all(axis=1))[0])
        raise H4loError(f"{where}: row {bad + 2}: expected finite ax, ay, az (m/s^2)")
    up = world_up_in_body(imu, acc)
    if up is not None:
        along = np.sum(up * acc, axis=1)
        if np.median(along) > 0.98 * np.median(np.linalg.norm(acc, axis=1)):
            return along
    t = np.asarray(imu["t"], float)
    rate = 1.0 / max(float(np.median(np.diff(t))), 1e-3) if len(t) > 1 else 100.0
    down = uniform_filter1d(acc, max(1, int(round(rate))), axis=0, mode="nearest")
    down /= np.maximum(np.linalg.norm(down, axis=1, keepdims=True), 1e-9)
    return np.sum(acc * down, axis=1)


def vertical_motion(t: np.ndarray, force: np.ndarray, window_s: float = 2.0, climb_speed: float = 0.1,
                    drift_block_s: float = 5.0, max_gap_s: float = 0.5) -> VerticalMotion:
    """Vertical velocity and height of a walker from the specific force along gravity.

    ``climb_speed`` (m/s) is the windowed vertical speed above which the walk climbs; the level's
    velocity (the drift) is the mean of each ``drift_block_s`` block of level samples,
    interpolated. Samples further apart than ``max_gap_s`` (lost IMU data) add no velocity."""
    t = np.asarray(t, float)
    force = np.asarray(force, float)
    if len(t) < 2 or t[-1] - t[0] < window_s:
        g = np.zeros(1) if len(t) == 0 else np.array([t[0]])
        z = np.zeros(len(g))
        return VerticalMotion(g, z, z, z.astype(bool), z)
    # a walk starts and ends at rest, so its true vertical acceleration averages zero: the mean is
    # gravity plus the bias's mean; what the bias wanders from it is removed below
    a = force - np.mean(force)
    dt = np.diff(t)
    step = np.where(dt <= max_gap_s, (a[1:] + a[:-1]) / 2 * dt, 0.0)
    v_raw = np.concatenate([[0.0], np.cumsum(step)])
    grid = np.arange(t[0], t[-1], 1.0 / GRID_HZ)
    n_win = max(1, int(round(window_s * GRID_HZ)))
    w = uniform_filter1d(np.interp(grid, t, v_raw), n_win, mode="nearest")
    drift = median_filter(w, size=max(3, int(round(6 * drift_block_s * GRID_HZ)) | 1), mode="nearest")
    margin = max(1, int(round(GRID_HZ * window_s / 2)))
    for _ in range(2):  # level samples -> drift -> climbing samples, twice
        climbing = binary_dilation(np.abs(w - drift) > climb_speed, iterations=margin)
        drift = _level_drift(grid, w, ~climbing, drift_block_s, drift)
    v = v_raw - np.interp(t, grid, drift)
    height = np.concatenate([[0.0], np.cumsum(np.where(dt <= max_gap_s, (v[1:] + v[:-1]) / 2 * dt, 0.0))])
    velocity = w - drift
    climbing = np.abs(velocity) > climb_speed
    rate = 1.0 / max(float(np.median(dt)), 1e-3)
    quick = a - uniform_filter1d(a, max(1, int(round(rate))), mode="nearest")  # above ~1 Hz: steps, not lifts
    shaking = np.sqrt(uniform_filter1d(np.interp(grid, t, quick * quick), n_win, mode="nearest"))
    return VerticalMotion(grid, velocity, np.interp(grid, t, height), climbing, shaking)


def _level_drift(grid: np.ndarray, w: np.ndarray, level: np.ndarray, block_s: float,
                 fallback: np.ndarray) -> np.ndarray:
    """The velocity drift: the mean of the level samples of each block (on the level the height
    does not change, so their velocity averages zero), interpolated between the blocks that have
    enough of them and extrapolated linearly beyond (the running-median ``fallback`` when none has)."""
    block = np.floor((grid - grid[0]) / block_s).astype(np.int64)
    count = np.bincount(block, weights=level.astype(float))
    centres, values = [], []
    for b in np.flatnonzero(count >= 0.25 * block_s * GRID_HZ):
        on = (block == b) & level
        centres.append(np.median(grid[on]))
        values.append(np.mean(w[on]))
    if not centres:
        return fallback
    c, v = np.array(centres), np.array(values)
    out = np.interp(grid, c, v)
    if len(c) >= 2:  # a constant bias keeps the drift growing linearly beyond the first and last blocks
        for ends, side in ((slice(0, 3), grid < c[0]), (slice(-3, None), grid > c[-1])):
            slope, offset = np.polyfit(c[ends], v[ends], 1)
            out[side] = slope * grid[side] + offset
    return out

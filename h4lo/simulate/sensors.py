"""Sensor models: RPLIDAR A1-like scans, BNO055-like IMU, BLE RSS at the wrist, wrist accelerometer.

Every model takes the ground truth (``WalkTruth``), the building and its own random generator, and
returns arrays; nothing here loops over samples in Python.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter, gaussian_filter1d, map_coordinates

from h4lo.geometry import wrap_angle
from h4lo.session import Scans
from h4lo.simulate.building import Building, crossings, raycast
from h4lo.simulate.walk import HELMET_HEIGHT, RATE_HZ, SIT_DROP, WalkTruth, smooth_noise

GRAVITY = 9.80665

# LiDAR (RPLIDAR A1-like)
LIDAR_REVOLUTION_HZ = 10.0  # mean rotation rate (varies slowly by LIDAR_RATE_WOBBLE)
LIDAR_RATE_WOBBLE = 0.015  # relative std of the rotation rate
LIDAR_SAMPLE_HZ = 3600.0  # measurements per second, so ~360 per revolution
LIDAR_TIME_JITTER = 20e-6  # s, std of the sample instants
LIDAR_ANGLE_NOISE = np.radians(0.1)  # rad, std of the reported angle
LIDAR_MAX_RANGE = 6.0  # m; no return (0) beyond
LIDAR_MIN_RANGE = 0.15  # m; no return (0) below
LIDAR_RANGE_NOISE = 0.003  # m, constant part of the range std
LIDAR_RANGE_NOISE_REL = 0.005  # relative part of the range std (std = 3 mm + 0.5 % of range)
LIDAR_DROPOUT = 0.02  # probability of a random missing return
LIDAR_GRAZING = (np.radians(70.0), np.radians(85.0))  # incidence: dropouts rise from 0 to 1 between
LIDAR_FAR_DROPOUT = 0.2  # extra dropout probability rising over the last metre before max range
LIDAR_CHUNK = 1 << 19  # samples measured at a time

# IMU (BNO055-like, IMUPLUS fusion: no magnetometer, heading relative to power-on)
IMU_ACC_NOISE = 0.02  # m/s^2 std
IMU_ACC_BIAS = 0.05  # m/s^2 std of the constant bias per axis
IMU_ACC_BIAS_DRIFT = 0.015  # m/s^2 std of the bias's slow wander per axis (temperature: ~1 mg/K) ...
IMU_ACC_BIAS_TIME = 120.0  # s ... over this correlation time
IMU_GYRO_NOISE = 0.002  # rad/s std
IMU_GYRO_BIAS = 0.005  # rad/s std of the constant bias per axis
IMU_YAW_DRIFT = np.radians(1.0) / 60  # rad/s std of the fused heading's drift rate
IMU_ORIENTATION_NOISE = np.radians(0.3)  # rad std of fused roll, pitch and yaw
IMU_LATENCY = (0.0005, 0.0025)  # s, receive delay added to the time stamps

# BLE RSS
RSS_ADV_INTERVAL = 0.2  # s between the tag's advertisements (+ 0..10 ms random delay, as BLE does)
RSS_P0 = -59.0  # dBm at 1 m
RSS_EXPONENT = (2.0, 3.0)  # path-loss exponent range (one value per building)
RSS_WALL_DB = 4.0  # dB per wall between tag and access point
RSS_FLOOR_DB = 18.0  # dB per floor between them
RSS_BODY_DB = 8.0  # dB lost when the wearer's back faces the access point
RSS_SHADOW_DB = 4.0  # dB std of the shadowing field (fixed per building and access point)
RSS_SHADOW_LENGTH = 2.0  # m, correlation length of the shadowing field
RSS_NOISE_DB = 2.0  # dB std of each measurement (then rounded to whole dBm)
RSS_SENSITIVITY = -98.0  # dBm, weaker packets are not received
RSS_MISS = (0.04, 0.15)  # range of the per-access-point random miss rate
RSS_LATENCY = (0.002, 0.03)  # s, gateway receive delay
AP_HEIGHT = 2.2  # m above the floor
WRIST_OFFSET = (0.3, -0.25)  # m forward, left (negative: right) of the helmet, in the body frame
WRIST_HEIGHT = 0.85  # m above the floor standing (0.2 m lower seated)
ARM_SWING = 0.15  # m forward/back per stride
TAG = "wrist"

# Wrist accelerometer (wearable clock)
WRIST_RATE_HZ = 25.0
WRIST_OFFSET_S = (2.0, 6.0)  # |offset| range, random sign
WRIST_ACC_NOISE = 0.04  # m/s^2 std
WRIST_ACC_BIAS = 0.1  # m/s^2 std per axis
WRIST_RESOLUTION = 0.0098  # m/s^2 (1 mg)


def _pose_at(truth: WalkTruth, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    x = np.interp(t, truth.t, truth.xy[:, 0])
    y = np.interp(t, truth.t, truth.xy[:, 1])
    yaw = np.interp(t, truth.t, truth.yaw)
    z = np.interp(t, truth.t, truth.z)
    return x, y, yaw, z


def simulate_lidar(truth: WalkTruth, building: Building, rng: np.random.Generator) -> Scans:
    """Revolutions of a spinning 2D LiDAR carried on the helmet (points measured at their own poses)."""
    duration = truth.t[-1]
    n = int(duration * LIDAR_SAMPLE_HZ)
    ts = np.sort(np.arange(n) / (LIDAR_SAMPLE_HZ * (1 + rng.normal(0, 0.002))) + rng.normal(0, LIDAR_TIME_JITTER, n))
    ts = ts[(ts >= 0) & (ts <= duration)]
    rate = LIDAR_REVOLUTION_HZ * (1 + LIDAR_RATE_WOBBLE * smooth_noise(rng, len(truth.t), 2.0 * RATE_HZ))
    rotor = 2 * np.pi * np.concatenate([[0.0], np.cumsum((rate[1:] + rate[:-1]) / 2 / RATE_HZ)])
    theta = np.interp(ts, truth.t, rotor) + rng.uniform(0, 2 * np.pi)  # clockwise rotor angle
    rev = np.floor(theta / (2 * np.pi)).astype(np.int64)
    keep = (rev > rev[0]) & (rev < rev[-1])  # whole revolutions only
    ts, theta, rev = ts[keep], theta[keep], rev[keep] - rev[keep][0]
    parts = [_measure(truth, building, ts[i:i + LIDAR_CHUNK], theta[i:i + LIDAR_CHUNK], rng)
             for i in range(0, len(ts), LIDAR_CHUNK)]  # bounded memory for long walks
    reported, rng_m, quality = (np.concatenate([p[k] for p in parts]) for k in range(3))
    starts = np.concatenate([[0], np.flatnonzero(np.diff(rev)) + 1])
    offsets = np.concatenate([starts, [len(ts)]]).astype(np.int64)
    t_scan = ts[starts]
    point_dt = ts - np.repeat(t_scan, np.diff(offsets))
    return Scans(t=t_scan, offsets=offsets, angle=reported, range=rng_m, quality=quality, point_dt=point_dt)


def _measure(truth: WalkTruth, building: Building, ts: np.ndarray, theta: np.ndarray,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reported angle, range and quality of the samples at times ``ts`` with rotor angles ``theta``."""
    true_angle = -np.mod(theta, 2 * np.pi)  # counter-clockwise, sensor frame
    x, y, yaw, z = _pose_at(truth, ts)
    floor = building.floor_of(z)
    closed = np.zeros(len(ts), bool)  # in the lift with its doors shut: the door is a wall
    if truth.lift_closed is not None:
        closed = truth.lift_closed[np.clip(np.round(ts * RATE_HZ).astype(np.int64), 0, len(truth.t) - 1)]
    dist = np.full(len(ts), np.inf)
    cos_inc = np.zeros(len(ts))
    world = yaw + true_angle
    for f, shut in {(int(a), bool(b)) for a, b in zip(floor, closed)}:
        sel = (floor == f) & (closed == shut)
        segs = np.vstack([building.segments(f), building.lift_door(f)]) if shut else building.segments(f)
        d, k = raycast(segs, np.column_stack([x[sel], y[sel]]), world[sel], LIDAR_MAX_RANGE + 0.5)
        dist[sel] = d
        e = segs[np.maximum(k, 0), 2:] - segs[np.maximum(k, 0), :2]
        e /= np.linalg.norm(e, axis=1, keepdims=True)
        cos_inc[sel] = np.abs(np.cos(world[sel]) * e[:, 1] - np.sin(world[sel]) * e[:, 0])
    incidence = np.arccos(np.clip(cos_inc, 0, 1))
    sigma = LIDAR_RANGE_NOISE + LIDAR_RANGE_NOISE_REL * np.where(np.isfinite(dist), dist, 0)
    noisy = dist + rng.standard_normal(len(ts)) * sigma
    g0, g1 = LIDAR_GRAZING
    p_drop = LIDAR_DROPOUT + np.clip((incidence - g0) / (g1 - g0), 0, 1)
    p_drop += LIDAR_FAR_DROPOUT * np.clip(noisy - (LIDAR_MAX_RANGE - 1.0), 0, 1)
    valid = (np.isfinite(noisy) & (noisy <= LIDAR_MAX_RANGE) & (noisy >= LIDAR_MIN_RANGE)
             & (rng.random(len(ts)) >= p_drop))
    rng_m = np.where(valid, np.round(noisy * 4000) / 4000, 0.0)  # quarter-millimetre steps
    quality = np.where(valid, np.clip(np.round(47 * np.sqrt(cos_inc) * (1 - 0.5 * rng_m / LIDAR_MAX_RANGE)), 1, 63), 0)
    steps = np.mod(np.round(np.degrees(true_angle + rng.normal(0, LIDAR_ANGLE_NOISE, len(ts))) * 64), 360 * 64)
    reported = np.radians(steps / 64)  # 1/64 degree steps in [0, 360)
    return reported.astype(np.float32), rng_m.astype(np.float32), quality.astype(np.uint8)


def _rotation(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Body-to-world rotation matrices (N, 3, 3) for ZYX Euler angles."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
        np.stack([-sp, cp * sr, cp * cr], -1),
    ], -2)


def _quaternion(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) ``w x y z`` of ZYX Euler angles."""
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    return np.column_stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def simulate_imu(truth: WalkTruth, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Helmet IMU at 100 Hz: specific force, angular rate, fused orientation, calibration status."""
    dt = 1 / RATE_HZ
    n = len(truth.t)
    pos = np.column_stack([truth.xy, truth.z + truth.height])
    acc_world = np.gradient(np.gradient(pos, dt, axis=0), dt, axis=0)
    rot = _rotation(truth.yaw, truth.pitch, truth.roll)
    force = np.einsum("nji,nj->ni", rot, acc_world + np.array([0.0, 0.0, GRAVITY]))
    yaw_d, pitch_d, roll_d = (np.gradient(a, dt) for a in (truth.yaw, truth.pitch, truth.roll))
    sp, cp, sr, cr = np.sin(truth.pitch), np.cos(truth.pitch), np.sin(truth.roll), np.cos(truth.roll)
    gyro = np.column_stack([roll_d - yaw_d * sp, pitch_d * cr + yaw_d * cp * sr, -pitch_d * sr + yaw_d * cp * cr])
    acc = force + rng.normal(0, IMU_ACC_BIAS, 3) + rng.normal(0, IMU_ACC_NOISE, (n, 3))
    gyr = gyro + rng.normal(0, IMU_GYRO_BIAS, 3) + rng.normal(0, IMU_GYRO_NOISE, (n, 3))
    drift = rng.normal(0, IMU_YAW_DRIFT) * truth.t + np.cumsum(rng.normal(0, np.radians(0.02) * np.sqrt(dt), n))
    noise = lambda: IMU_ORIENTATION_NOISE * smooth_noise(rng, n, 0.3 * RATE_HZ)  # noqa: E731
    q = _quaternion(wrap_angle(truth.yaw - truth.yaw[0] + drift + noise()), truth.pitch + noise(), truth.roll + noise())
    q = np.round(q * 2**14) / 2**14  # BNO055 quaternion resolution
    gyr_cal = np.where(truth.t >= 1.5, 3, 0)
    acc_cal = np.select([truth.t >= 60, truth.t >= 20, truth.t >= 5], [3, 2, 1], 0)
    t = truth.t + rng.uniform(*IMU_LATENCY, n)
    acc += bias_wander(rng, n)  # drawn last, so the other noise is the same as without it
    return {
        "t": np.round(t, 6),
        "ax": np.round(acc[:, 0], 2), "ay": np.round(acc[:, 1], 2), "az": np.round(acc[:, 2], 2),
        "gx": np.round(np.round(gyr[:, 0] * 16 * 180 / np.pi) / 16 * np.pi / 180, 7),  # 1/16 deg/s steps
        "gy": np.round(np.round(gyr[:, 1] * 16 * 180 / np.pi) / 16 * np.pi / 180, 7),
        "gz": np.round(np.round(gyr[:, 2] * 16 * 180 / np.pi) / 16 * np.pi / 180, 7),
        "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3],
        "calib_sys": np.minimum(gyr_cal, acc_cal).astype(np.int64),
        "calib_gyr": gyr_cal.astype(np.int64),
        "calib_acc": acc_cal.astype(np.int64),
        "calib_mag": np.zeros(n, dtype=np.int64),
    }


def bias_wander(rng: np.random.Generator, n: int) -> np.ndarray:
    """The accelerometer bias's slow wander (n, 3) at ``RATE_HZ``: Gaussian-filtered white noise
    (drawn at 1 Hz, interpolated) with the std ``IMU_ACC_BIAS_DRIFT`` of the process, not of this
    stretch of it, and the correlation time ``IMU_ACC_BIAS_TIME``."""
    sigma = IMU_ACC_BIAS_TIME  # in 1 Hz samples
    pad = int(3 * sigma)
    m = int(np.ceil(n / RATE_HZ)) + 2
    w = gaussian_filter1d(rng.standard_normal((m + 2 * pad, 3)), sigma, axis=0, mode="wrap")[pad:pad + m]
    w *= IMU_ACC_BIAS_DRIFT * np.sqrt(2 * np.sqrt(np.pi) * sigma)  # unit variance for a Gaussian kernel
    t = np.arange(n) / RATE_HZ
    return np.column_stack([np.interp(t, np.arange(m), w[:, k]) for k in range(3)])


def wrist_position(truth: WalkTruth) -> np.ndarray:
    """Position (N, 3) of the wrist tag: a lever arm from the helmet, swinging with the stride."""
    fwd = WRIST_OFFSET[0] + ARM_SWING * truth.gait * np.sin(truth.step_phase / 2)
    c, s = np.cos(truth.body_yaw), np.sin(truth.body_yaw)
    x = truth.xy[:, 0] + c * fwd - s * WRIST_OFFSET[1]
    y = truth.xy[:, 1] + s * fwd + c * WRIST_OFFSET[1]
    bob = truth.height - HELMET_HEIGHT + SIT_DROP * truth.sitting
    z = truth.z + WRIST_HEIGHT - 0.2 * truth.sitting + bob
    return np.column_stack([x, y, z])


def place_access_points(building: Building, rng: np.random.Generator, count: int) -> dict[str, dict]:
    """``count`` access points on room walls (5 cm into the room, clear of doors), spread over floors."""
    aps: dict[str, dict] = {}
    rooms = [i for i, k in enumerate(building.room_kind) if k not in ("stairwell", "lift")]
    order = {f: list(rng.permutation(rooms)) for f in range(building.n_floors)}
    for i in range(count):
        floor = i % building.n_floors
        if not order[floor]:
            order[floor] = list(rng.permutation(rooms))
        room = int(order[floor].pop())
        x0, y0, x1, y1 = building.rooms[room]
        doors = building.doors[floor]
        for _attempt in range(50):
            side = int(rng.integers(4))
            u = rng.uniform(0.3, 0.7)
            p = [(x0 + u * (x1 - x0), y0 + 0.05), (x1 - 0.05, y0 + u * (y1 - y0)),
                 (x0 + u * (x1 - x0), y1 - 0.05), (x0 + 0.05, y0 + u * (y1 - y0))][side]
            centres = (doors[:, :2] + doors[:, 2:]) / 2
            if np.all(np.hypot(centres[:, 0] - p[0], centres[:, 1] - p[1]) > 1.0):
                break
        aps[f"ap{i + 1:02d}"] = {"x": round(float(p[0]), 4), "y": round(float(p[1]), 4),
                                 "z": round(float(building.floor_heights[floor] + AP_HEIGHT), 4), "floor": floor}
    return aps


@dataclass
class RadioModel:
    """The radio environment of one building (fixed, so a radio map exists)."""

    p0: float
    exponent: float
    miss_rate: dict[str, float]
    shadow: dict[tuple[str, int], np.ndarray]  # (ap, floor) -> field in dB on the grid
    origin: tuple[float, float]
    resolution: float = 0.25
    wall_db: float = RSS_WALL_DB
    floor_db: float = RSS_FLOOR_DB
    body_db: float = RSS_BODY_DB
    noise_db: float = RSS_NOISE_DB

    def shadowing(self, ap: str, floor: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Shadowing in dB of access point ``ap`` at points ``xy`` on floors ``floor``."""
        out = np.zeros(len(xy))
        for f in np.unique(floor):
            sel = floor == f
            grid = self.shadow[(ap, int(f))]
            coords = [(xy[sel, 0] - self.origin[0]) / self.resolution, (xy[sel, 1] - self.origin[1]) / self.resolution]
            out[sel] = map_coordinates(grid, coords, order=1, mode="nearest")
        return out


def make_radio(building: Building, aps: dict[str, dict], rng: np.random.Generator) -> RadioModel:
    """Path-loss exponent, miss rates and a spatially correlated shadowing field per access point."""
    x0, y0, x1, y1 = building.bounds()
    res = 0.25
    shape = (int(np.ceil((x1 - x0 + 2) / res)) + 1, int(np.ceil((y1 - y0 + 2) / res)) + 1)
    shadow = {}
    for ap in aps:
        for f in range(building.n_floors):
            field_ = gaussian_filter(rng.standard_normal(shape), RSS_SHADOW_LENGTH / res, mode="wrap")
            shadow[(ap, f)] = RSS_SHADOW_DB * field_ / max(float(np.std(field_)), 1e-12)
    return RadioModel(p0=RSS_P0, exponent=float(rng.uniform(*RSS_EXPONENT)),
                      miss_rate={ap: float(rng.uniform(*RSS_MISS)) for ap in aps},
                      shadow=shadow, origin=(x0 - 1.0, y0 - 1.0), resolution=res)


def simulate_rss(truth: WalkTruth, building: Building, aps: dict[str, dict], radio: RadioModel,
                 rng: np.random.Generator) -> dict[str, np.ndarray]:
    """RSS of the wrist tag's advertisements at each access point (session clock), sorted by time."""
    duration = truth.t[-1]
    count = int(duration / RSS_ADV_INTERVAL) + 2
    adv = rng.uniform(0, RSS_ADV_INTERVAL) + np.cumsum(RSS_ADV_INTERVAL + rng.uniform(0, 0.01, count))
    adv = adv[adv < duration - RSS_LATENCY[1]]
    tag = np.column_stack([np.interp(adv, truth.t, wrist_position(truth)[:, k]) for k in range(3)])
    body_x = np.interp(adv, truth.t, truth.xy[:, 0])
    body_y = np.interp(adv, truth.t, truth.xy[:, 1])
    facing = np.interp(adv, truth.t, truth.body_yaw)
    floor = building.floor_of(np.interp(adv, truth.t, truth.z))
    rows_t, rows_ap, rows_rssi = [], [], []
    for ap, pos in aps.items():
        d = np.sqrt((tag[:, 0] - pos["x"]) ** 2 + (tag[:, 1] - pos["y"]) ** 2 + (tag[:, 2] - pos["z"]) ** 2)
        walls = np.zeros(len(adv))
        for f in np.unique(floor):
            sel = floor == f
            target = np.broadcast_to([pos["x"], pos["y"]], (int(sel.sum()), 2))
            walls[sel] = crossings(building.walls[int(f)], tag[sel, :2], target)
        away = wrap_angle(np.arctan2(pos["y"] - body_y, pos["x"] - body_x) - facing)
        rssi = (radio.p0 - 10 * radio.exponent * np.log10(np.maximum(d, 0.1)) - radio.wall_db * walls
                - radio.floor_db * np.abs(floor - pos["floor"]) + radio.shadowing(ap, floor, tag[:, :2])
                - radio.body_db * (1 - np.cos(away)) / 2 + rng.normal(0, radio.noise_db, len(adv)))
        rssi = np.round(rssi)
        heard = (rssi >= RSS_SENSITIVITY) & (rng.random(len(adv)) >= radio.miss_rate[ap])
        rows_t.append(adv[heard] + rng.uniform(*RSS_LATENCY, int(heard.sum())))
        rows_ap.append(np.full(int(heard.sum()), ap))
        rows_rssi.append(rssi[heard])
    t = np.concatenate(rows_t)
    order = np.argsort(t, kind="stable")
    return {"t": np.round(t[order], 6), "ap": np.concatenate(rows_ap)[order].astype(str),
            "tag": np.full(len(t), TAG), "rssi": np.concatenate(rows_rssi)[order].astype(float)}


def simulate_wrist(truth: WalkTruth, rng: np.random.Generator) -> tuple[dict[str, np.ndarray], float]:
    """Wrist accelerometer at 25 Hz on the wearable's own clock, and that clock's true offset (s).

    ``t_session = t_wrist + offset``.
    """
    dt = 1 / RATE_HZ
    offset = float(rng.choice([-1.0, 1.0]) * rng.uniform(*WRIST_OFFSET_S))
    pos = wrist_position(truth)
    acc_world = np.gradient(np.gradient(pos, dt, axis=0), dt, axis=0) + np.array([0.0, 0.0, GRAVITY])
    swing = 0.35 * truth.gait * np.sin(truth.step_phase / 2)
    # the watch's x axis runs along the hanging forearm (down), swinging about the body's lateral axis
    rot = _rotation(truth.body_yaw, np.pi / 2 + swing, np.zeros(len(truth.t)))
    force = np.einsum("nji,nj->ni", rot, acc_world)
    t_dev = -offset + rng.uniform(0, 1 / WRIST_RATE_HZ) + np.arange(int(truth.t[-1] * WRIST_RATE_HZ)) / WRIST_RATE_HZ
    t_dev = t_dev[t_dev + offset <= truth.t[-1]]
    t_sess = t_dev + offset
    acc = np.column_stack([np.interp(t_sess, truth.t, force[:, k]) for k in range(3)])
    acc += rng.normal(0, WRIST_ACC_BIAS, 3) + rng.normal(0, WRIST_ACC_NOISE, acc.shape)
    acc = np.round(acc / WRIST_RESOLUTION) * WRIST_RESOLUTION
    t_dev = t_dev + rng.normal(0, 0.001, len(t_dev))  # sampling jitter (1 ms) << 40 ms period
    return {"t": np.round(t_dev, 6), "ax": np.round(acc[:, 0], 4), "ay": np.round(acc[:, 1], 4),
            "az": np.round(acc[:, 2], 4)}, offset

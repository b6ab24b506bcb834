"""Strapdown INS with a 15-state error-state Kalman filter: ZUPT, ZARU and heuristic drift elimination.

Navigation frame: x, y horizontal, z up; gravity (0, 0, −g) with g the magnitude of the specific
force measured at the first rest. The IMU measures specific force (m/s²) and angular rate (rad/s) in
its body frame. Error state (δp, δv, δθ, δb_a, δb_g); the compiled per-sample loop is
:func:`.eskf.run_filter`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.params import Params, group, param

from . import eskf


@dataclass(frozen=True)
class HdeParams(Params):
    """Heuristic drift elimination: walking straight, the foot points along a dominant direction."""

    directions: int = param(4, "dominant directions of the building (4: every 90°); 0 = off", ge=0)
    gate_deg: float = param(10.0, "a stance yaw this close to a dominant direction is pulled to it, deg", gt=0)
    sigma_deg: float = param(3.0, "noise of that yaw pseudo-measurement, deg", gt=0)
    straight_deg: float = param(180.0, "... only when the foot turned less than this since the previous stance, deg",
                                gt=0)
    min_step: float = param(0.3, "stances after a step shorter than this (m) are not walking", gt=0)
    learn_steps: int = param(5, "the directions are those of the first this many straight stances", ge=1)


@dataclass(frozen=True)
class InsParams(Params):
    """Noise model of the error-state Kalman filter."""

    sigma_acc: float = param(0.035, "accelerometer noise density (velocity random walk), m/s per √s", gt=0)
    sigma_gyro_deg: float = param(0.035, "gyroscope noise density (angle random walk), deg per √s", gt=0)
    acc_bias_walk: float = param(1e-4, "accelerometer bias random walk, m/s² per √s", gt=0)
    gyro_bias_walk_deg: float = param(1e-4, "gyroscope bias random walk, deg/s per √s", gt=0)
    acc_bias0: float = param(0.05, "initial accelerometer bias σ, m/s²", gt=0)
    gyro_bias0_deg: float = param(0.03, "initial gyroscope bias σ, deg/s", gt=0)
    sigma_zupt: float = param(0.03, "zero-velocity pseudo-measurement noise, m/s", gt=0)
    zaru: bool = param(True, "zero angular rate at rest (noise: the gyroscope's own, measured at rest)")
    hde: HdeParams = group(HdeParams, "heuristic drift elimination")


@dataclass
class InsResult:
    """Per-sample output of :func:`run_ins`."""

    t: np.ndarray         # (N,) s
    position: np.ndarray  # (N, 3) m
    velocity: np.ndarray  # (N, 3) m/s
    yaw: np.ndarray       # (N,) rad, heading of the body x axis
    zv: np.ndarray        # (N,) bool, zero-velocity (ZUPT) samples
    stance: np.ndarray    # (N,) bool, stance phases (one per step)
    bias: np.ndarray      # (N, 6) accelerometer (m/s²) and gyroscope (rad/s) bias estimates
    hde_updates: int = 0  # stances at which the heading was pulled to a dominant direction
    hde_offset: float = float("nan")  # rad, the dominant direction learned (INS frame), nan if none


def initial_attitude(acc_mean: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """Body-to-navigation rotation from the mean specific force at rest (roll, pitch) and a yaw."""
    fx, fy, fz = np.asarray(acc_mean, float)
    roll = np.arctan2(fy, fz)
    pitch = np.arctan2(-fx, np.hypot(fy, fz))
    return euler_to_matrix(roll, pitch, yaw)


def euler_to_matrix(roll, pitch, yaw) -> np.ndarray:
    """ZYX Euler angles (scalars or arrays) to body-to-navigation rotation matrices (..., 3, 3)."""
    roll, pitch, yaw = np.broadcast_arrays(*(np.asarray(a, float) for a in (roll, pitch, yaw)))
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rows = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def filter_inputs(t: np.ndarray, acc: np.ndarray, gyro: np.ndarray, zv: np.ndarray, stance: np.ndarray | None = None,
                  rest: np.ndarray | None = None, rest_noise: float = 0.0, params: InsParams = InsParams(),
                  init_samples: int = 20) -> tuple:
    """The arguments of :func:`.eskf.run_filter` for :func:`run_ins` (contiguous arrays, packed noise)."""
    t = np.ascontiguousarray(t, float)
    acc = np.ascontiguousarray(acc, float)
    zv = np.ascontiguousarray(zv, bool)
    stance = zv if stance is None else np.ascontiguousarray(stance, bool)
    use_rest = rest is not None and params.zaru and rest_noise > 0
    rest = np.ascontiguousarray(rest, bool) if use_rest else np.zeros(len(t), bool)
    first = acc[: max(1, init_samples)].mean(axis=0)
    noise = np.array([params.sigma_acc, np.radians(params.sigma_gyro_deg), params.acc_bias_walk,
                      np.radians(params.gyro_bias_walk_deg), params.acc_bias0, np.radians(params.gyro_bias0_deg),
                      params.sigma_zupt, rest_noise if use_rest else 0.0])
    h = params.hde
    hde = np.array([h.directions, np.radians(h.gate_deg), np.radians(h.sigma_deg), np.radians(h.straight_deg),
                    h.min_step, h.learn_steps], float)
    return (t, acc, np.ascontiguousarray(gyro, float), zv, stance, rest, initial_attitude(first),
            float(np.linalg.norm(first)), noise, hde)


def run_ins(t: np.ndarray, acc: np.ndarray, gyro: np.ndarray, zv: np.ndarray, stance: np.ndarray | None = None,
            rest: np.ndarray | None = None, rest_noise: float = 0.0, params: InsParams = InsParams(),
            init_samples: int = 20) -> InsResult:
    """Integrate the IMU with a ZUPT at every ``zv`` sample, a ZARU (noise ``rest_noise``, rad/s) at
    every ``rest`` sample (default none) and HDE at the end of every ``stance`` phase (default: the
    runs of ``zv``).

    The first ``init_samples`` must be at rest (callers start at a stance): their mean specific force
    fixes roll, pitch and the magnitude of gravity; yaw starts at 0 along the sensor's x axis.
    """
    args = filter_inputs(t, acc, gyro, zv, stance, rest, rest_noise, params, init_samples)
    pos, vel, yaw, bias, n_hde, offset = eskf.run_filter(*args)
    return InsResult(t=args[0], position=pos, velocity=vel, yaw=yaw, zv=args[3], stance=args[4], bias=bias,
                     hde_updates=int(n_hde), hde_offset=float(offset))

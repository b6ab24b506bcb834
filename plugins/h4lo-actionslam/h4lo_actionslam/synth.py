"""A foot-mounted IMU synthesised from a ground-truth walk (for tests and simulated sessions).

The foot lands once per ``stride_s`` seconds of travel along the path (and wherever the walker stops), rests for
``stance_s`` (or for the whole stop), and swings between footfalls along a minimum-jerk profile with
a lift, a pitch motion that starts at heel-off and stops at heel strike (angular rate jumps
there, as a real foot's does) and a faster roll wobble (so the foot never looks still mid-swing). Specific force and angular rate follow from the
foot's pose by central differences of the analytic profiles; white noise and a gyro bias are added.
Body frame: x forward, z up when the foot is flat; navigation frame z up, gravity −9.8 m/s² on z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ins import euler_to_matrix
from .zupt import GRAVITY


@dataclass
class FootImu:
    """Synthetic foot IMU samples and the footfalls that produced them."""

    t: np.ndarray          # (N,) s
    acc: np.ndarray        # (N, 3) m/s²
    gyro: np.ndarray       # (N, 3) rad/s
    footfalls: np.ndarray  # (F, 3) x, y, z of each footfall
    stance: np.ndarray     # (F, 2) start and end time of each stance


def _footfalls(t: np.ndarray, xyz: np.ndarray, stride_s: float, max_stride: float, stop_speed: float,
               stop_min_s: float):
    """Footfall positions and the times at which the walker reaches and leaves them.

    A stride covers what the walker travels in ``stride_s`` seconds (at most ``max_stride`` metres,
    at least 0.3 m), so strides shorten on stairs and when walking slowly."""
    seg = np.linalg.norm(np.diff(xyz[:, :2], axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    s_strict = s + 1e-9 * np.arange(len(s))  # invertible even where the walker stands
    speed = np.concatenate([[0.0], seg / np.maximum(np.diff(t), 1e-9)])
    slow = speed < stop_speed
    f = np.concatenate([[False], slow, [False]]).astype(np.int8)
    starts, ends = np.flatnonzero(np.diff(f) == 1), np.flatnonzero(np.diff(f) == -1)
    stops = [(a, b) for a, b in zip(starts, ends) if t[b - 1] - t[a] >= stop_min_s]
    targets: list[tuple[float, float, float]] = []  # (arc length, t_arrive, t_leave)
    pos, ti = 0.0, float(t[0])
    for a, b in stops + [(len(t) - 1, len(t))]:  # few stops: a loop over them is fine
        s_stop = s[a]
        while True:
            stride = float(np.clip(np.interp(ti + stride_s, t, s) - pos, 0.3, max_stride))
            if pos + stride >= s_stop - 0.3 * stride:
                break
            pos += stride
            ti = float(np.interp(pos, s_strict, t))
            targets.append((pos, ti, ti))
        pos, ti = s_stop, float(t[b - 1])
        targets.append((pos, float(t[a]), ti))
    arc = np.array([0.0] + [x[0] for x in targets])
    arrive = np.array([t[0]] + [x[1] for x in targets])
    leave = np.array([t[0]] + [x[2] for x in targets])
    keep = np.concatenate([[True], np.diff(arc) > 1e-6])  # drop a duplicate final footfall
    arc, arrive, leave = arc[keep], arrive[keep], np.maximum.accumulate(leave[keep])
    pts = np.column_stack([np.interp(arc, s, xyz[:, i]) for i in range(3)])
    return pts, arrive, leave


def _profile(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk progress m(u) and a bump b(u) (zero value and slope at both ends)."""
    m = u**3 * (10 - 15 * u + 6 * u * u)
    b = 16 * u * u * (1 - u) ** 2
    return m, b


def synthesise(t: np.ndarray, xyz: np.ndarray, rate_hz: float = 200.0, stride_s: float = 1.1,
               max_stride: float = 1.5,
               stance_s: float = 0.35, lift: float = 0.1, pitch_deg: float = 30.0, roll_deg: float = 5.0,
               acc_noise: float = 0.02, gyro_noise: float = 0.002,
               gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0), stop_speed: float = 0.05,
               stop_min_s: float = 0.5, seed: int = 0, still_s: float = 1.0, bias_from_s: float = -np.inf) -> FootImu:
    """A foot IMU for a walk given as ground-truth times ``t`` (N,) and positions ``xyz`` (N, 3).

    The recording starts with ``still_s`` seconds at rest before the first footfall's departure; the
    gyro bias is there from ``bias_from_s`` (walk time) on.
    """
    t = np.asarray(t, float)
    xyz = np.asarray(xyz, float)
    pts, arrive, leave = _footfalls(t, xyz, stride_s, max_stride, stop_speed, stop_min_s)
    arrive = arrive.copy()
    arrive[0] = t[0] - still_s
    # stance k: [arrive_k - stance/2, leave_k + stance/2], clipped so swings keep >= 0.25 s
    st_start = arrive - stance_s / 2
    st_end = leave + stance_s / 2
    st_start[0] = arrive[0]
    gap = st_start[1:] - st_end[:-1]
    short = gap < 0.25
    shrink = np.where(short, (0.25 - gap) / 2, 0.0)
    st_end[:-1] -= shrink
    st_start[1:] += shrink
    d = np.diff(pts, axis=0)
    yaw_f = np.arctan2(d[:, 1], d[:, 0])  # heading of each swing
    yaw_stance = np.concatenate([[yaw_f[0] if len(yaw_f) else 0.0], yaw_f])
    times = np.arange(st_start[0], st_end[-1], 1.0 / rate_hz)

    def pose(tt: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = np.clip(np.searchsorted(st_start, tt, side="right") - 1, 0, len(pts) - 1)
        in_swing = (tt >= st_end[k]) & (k < len(pts) - 1)
        kn = np.minimum(k + 1, len(pts) - 1)
        dur = np.where(in_swing, st_start[kn] - st_end[k], 1.0)
        u = np.clip(np.where(in_swing, (tt - st_end[k]) / dur, 0.0), 0.0, 1.0)
        m, b = _profile(u)
        p = pts[k] + (pts[kn] - pts[k]) * m[:, None]
        p[:, 2] += lift * b
        dy = np.angle(np.exp(1j * (yaw_stance[kn] - yaw_stance[k])))
        yaw = yaw_stance[k] + dy * m
        pitch = np.where(in_swing, np.radians(pitch_deg) * np.sin(2 * np.pi * u), 0.0)
        roll = np.where(in_swing, np.radians(roll_deg) * np.sin(4 * np.pi * u), 0.0)
        return p, yaw, pitch, roll

    h = 1e-4
    p0, y0, q0, r0 = pose(times)
    pp, yp, qp, rp = pose(times + h)
    pm, ym, qm, rm = pose(times - h)
    acc_n = (pp - 2 * p0 + pm) / h**2
    dy = np.angle(np.exp(1j * (yp - ym))) / (2 * h)
    dq = (qp - qm) / (2 * h)
    dr = (rp - rm) / (2 * h)
    C = euler_to_matrix(r0, q0, y0)  # (N, 3, 3)
    f_n = acc_n + np.array([0.0, 0.0, GRAVITY])
    acc_b = np.einsum("nji,nj->ni", C, f_n)
    # body rates from ZYX Euler rates
    gyro_b = np.column_stack([dr - dy * np.sin(q0),
                              dq * np.cos(r0) + dy * np.cos(q0) * np.sin(r0),
                              -dq * np.sin(r0) + dy * np.cos(q0) * np.cos(r0)])
    rng = np.random.default_rng(seed)
    acc_b += rng.normal(0.0, acc_noise, acc_b.shape)
    gyro_b += rng.normal(0.0, gyro_noise, gyro_b.shape) + (times >= bias_from_s)[:, None] * np.asarray(gyro_bias, float)
    return FootImu(t=times, acc=acc_b, gyro=gyro_b, footfalls=pts, stance=np.column_stack([st_start, st_end]))


def thigh_acc(t: np.ndarray, sitting: list[tuple[float, float]], noise: float = 0.02,
              seed: int = 1) -> np.ndarray:
    """Accelerometer (N, 3) of a thigh sensor (z along the thigh): vertical, or horizontal when sitting."""
    t = np.asarray(t, float)
    sit = np.zeros(len(t), bool)
    for a, b in sitting:  # few sitting intervals
        sit |= (t >= a) & (t <= b)
    acc = np.zeros((len(t), 3))
    acc[~sit, 2] = GRAVITY
    acc[sit, 0] = GRAVITY
    return acc + np.random.default_rng(seed).normal(0.0, noise, acc.shape)


def loop_walk(width: float = 10.0, height: float = 6.0, laps: int = 3, speed: float = 1.2,
              stop_s: float = 3.0, stop_corners: tuple[int, ...] = (2,), rate_hz: float = 20.0
              ) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth of a rectangular loop from (0, 0) walked ``laps`` times, stopping ``stop_s`` at
    corner ``stop_corner`` (0..3, counter-clockwise) on every lap: times (N,) and positions (N, 3)."""
    corners = np.array([[0, 0], [width, 0], [width, height], [0, height]], float)
    order = [corners[(i + 1) % 4] for i in range(4)] * laps
    knots_t, knots_p = [0.0], [corners[0]]
    for c in order:  # a few corners
        knots_t.append(knots_t[-1] + np.linalg.norm(c - knots_p[-1]) / speed)
        knots_p.append(c)
        if any(np.allclose(c, corners[k]) for k in stop_corners):
            knots_t.append(knots_t[-1] + stop_s)
            knots_p.append(c)
    kt, kp = np.array(knots_t), np.array(knots_p)
    t = np.arange(0.0, kt[-1], 1.0 / rate_hz)
    xy = np.column_stack([np.interp(t, kt, kp[:, 0]), np.interp(t, kt, kp[:, 1])])
    return t, np.column_stack([xy, np.zeros(len(t))])


def add_foot_imu(session, seed: int = 0, gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.002),
                 rate_hz: float = 200.0, bias_from_s: float = -np.inf) -> FootImu:
    """Write ``foot_imu`` (and ``thigh_imu`` for the sitting in its ``actions``) into a simulated
    session, from its ``ground_truth`` (gyro bias from ``bias_from_s`` on). Returns the foot IMU."""
    from h4lo.errors import H4loError

    if not session.has_stream("ground_truth"):
        raise H4loError(f"{session.path}: no ground_truth stream to synthesise a foot IMU from")
    gt = session.read_trajectory("ground_truth")
    imu = synthesise(gt.t, np.column_stack([gt.xy, gt.z]), rate_hz=rate_hz, gyro_bias=gyro_bias, seed=seed,
                     bias_from_s=bias_from_s)
    session.write_table("foot_imu", {"t": imu.t, "ax": imu.acc[:, 0], "ay": imu.acc[:, 1], "az": imu.acc[:, 2],
                                     "gx": imu.gyro[:, 0], "gy": imu.gyro[:, 1], "gz": imu.gyro[:, 2]},
                        device="foot-imu-sim", rate_hz=rate_hz, clock="session", raw=[], units="m/s2, rad/s")
    sitting = []
    if session.has_stream("actions"):
        act = session.read_table("actions")
        if "duration" in act:
            sitting = [(float(a), float(a + d)) for a, d, k in zip(act["t"], act["duration"], act["type"]) if k == "sit"]
    t_thigh = np.arange(imu.t[0], imu.t[-1], 1.0 / 50.0)
    acc = thigh_acc(t_thigh, sitting, seed=seed + 1)
    session.write_table("thigh_imu", {"t": t_thigh, "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2]},
                        device="thigh-imu-sim", rate_hz=50.0, clock="session", raw=[], units="m/s2")
    return imu

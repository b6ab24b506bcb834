"""Pedestrian dead reckoning (PDR) from a body-worn or hand-held IMU: steps from the accelerometer,
each step's length from its acceleration swing (Weinberg), its heading from the orientation
quaternion (a phone's rotation vector, a BNO055's fused orientation).

The result is a walk in the IMU's earth frame with unit step scale: :func:`displacements` gives the
walked vector between any two times. Its constant rotation to the building frame (magnetic north
against the plan's axes, how the device is carried) and its step-length scale are learnt from
training walks with known positions (:func:`fit_alignment`), so one motion model serves a phone
held flat and a helmet.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY = 9.80665
SMOOTH_HZ = 3.0          # low-pass corner of the acceleration magnitude (walking: 1.4-2.4 steps/s)
MIN_STEP_S = 0.3         # two steps are at least this far apart
MAX_STEP_S = 1.5         # longer without a step: standing
PEAK_MS2 = 0.6           # a step's peak above gravity (m/s^2, after smoothing)


@dataclass
class Steps:
    """Detected steps: time ``t`` (s), Weinberg ``length`` (``(a_max - a_min)^(1/4)``, unscaled) and
    ``heading`` (rad, counter-clockwise from the IMU earth frame's x axis)."""

    t: np.ndarray
    length: np.ndarray
    heading: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


def forward_heading(q: np.ndarray, forward: tuple[float, float, float] = (0.0, 1.0, 0.0)) -> np.ndarray:
    """Heading (rad) of the device axis ``forward`` (a phone's top edge: +y) rotated into the earth
    frame by unit quaternions ``q (N, 4)`` (w, x, y, z), projected on the horizontal plane."""
    w, x, y, z = (q[:, k] for k in range(4))
    R = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                  np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1)], 1)
    f = R @ np.asarray(forward, float)
    return np.arctan2(f[:, 1], f[:, 0])


def _lowpass(v: np.ndarray, rate_hz: float, hz: float) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth low-pass at ``hz`` (samples taken at about ``rate_hz``)."""
    from scipy.signal import butter, filtfilt

    if rate_hz <= 2.0 * hz or len(v) < 10:
        return v
    b, a = butter(2, hz / (rate_hz / 2.0))
    return filtfilt(b, a, v, padlen=min(len(v) - 1, 9))


def detect_steps(t: np.ndarray, acc: np.ndarray, quat: np.ndarray) -> Steps:
    """Steps of a walk from accelerometer ``acc (N, 3)`` (m/s^2, gravity included) and orientation
    ``quat (N, 4)`` at times ``t (N,)``: peaks of the smoothed acceleration magnitude at least
    ``PEAK_MS2`` above gravity and ``MIN_STEP_S`` apart; length from the swing between the
    surrounding valleys, heading = the forward axis' circular mean over the step."""
    from scipy.signal import find_peaks

    t = np.asarray(t, float)
    if len(t) < 3:
        return Steps(np.empty(0), np.empty(0), np.empty(0))
    rate = (len(t) - 1) / max(t[-1] - t[0], 1e-9)
    mag = _lowpass(np.linalg.norm(acc, axis=1) - GRAVITY, rate, SMOOTH_HZ)
    peaks, _ = find_peaks(mag, height=PEAK_MS2, distance=max(int(MIN_STEP_S * rate), 1))
    if len(peaks) == 0:
        return Steps(np.empty(0), np.empty(0), np.empty(0))
    bounds = np.r_[0, (peaks[1:] + peaks[:-1]) // 2, len(t)]
    length = np.array([(mag[bounds[i]:bounds[i + 1]].max() - mag[bounds[i]:bounds[i + 1]].min()) ** 0.25
                       for i in range(len(peaks))])
    head = forward_heading(np.asarray(quat, float))
    c, s = np.cos(head), np.sin(head)
    heading = np.array([np.arctan2(s[bounds[i]:bounds[i + 1]].mean(), c[bounds[i]:bounds[i + 1]].mean())
                        for i in range(len(peaks))])
    return Steps(t[peaks], length, heading)


def displacements(steps: Steps, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """The walked vector ``(K, 2)`` (IMU earth frame, unit scale) from ``t0`` to ``t1`` (K,): the
    sum of the steps taken in between (a step counts once its peak is passed)."""
    if len(steps) == 0:
        return np.zeros((len(np.atleast_1d(t0)), 2))
    v = steps.length[:, None] * np.column_stack([np.cos(steps.heading), np.sin(steps.heading)])
    cum = np.vstack([np.zeros((1, 2)), np.cumsum(v, axis=0)])
    i0 = np.searchsorted(steps.t, np.asarray(t0, float), side="right")
    i1 = np.searchsorted(steps.t, np.asarray(t1, float), side="right")
    return cum[i1] - cum[i0]


@dataclass
class Alignment:
    """From the PDR frame to the building frame: rotate by ``rotation`` (rad), scale by ``scale``
    (m per unit step); ``rms_m`` is the fit's residual per window."""

    rotation: float
    scale: float
    rms_m: float
    n: int

    def apply(self, d: np.ndarray) -> np.ndarray:
        z = self.scale * np.exp(1j * self.rotation) * (d[:, 0] + 1j * d[:, 1])
        return np.column_stack([z.real, z.imag])


def fit_alignment(pdr: np.ndarray, true: np.ndarray) -> Alignment:
    """Least-squares rotation and scale ``true ≈ s R(θ) pdr`` over displacement pairs ``(K, 2)``
    (complex regression: ``c = Σ conj(p) q / Σ |p|^2``), after dropping pairs whose residual is
    more than 3 robust standard deviations off (turns the surveyor made against the waypoints'
    straight lines)."""
    p = pdr[:, 0] + 1j * pdr[:, 1]
    q = true[:, 0] + 1j * true[:, 1]
    ok = np.isfinite(p) & np.isfinite(q) & (np.abs(p) > 0)
    if ok.sum() < 2:
        return Alignment(float("nan"), float("nan"), float("nan"), int(ok.sum()))
    for _ in range(3):
        c = np.sum(np.conj(p[ok]) * q[ok]) / np.sum(np.abs(p[ok]) ** 2)
        r = np.abs(q - c * p)
        mad = 1.4826 * np.median(r[ok]) + 1e-6
        keep = ok & (r <= 3.0 * mad)
        if keep.sum() < 2 or np.array_equal(keep, ok):
            break
        ok = keep
    r = np.abs(q[ok] - c * p[ok])
    return Alignment(float(np.angle(c)), float(np.abs(c)), float(np.sqrt(np.mean(r ** 2))), int(ok.sum()))


def session_steps(session) -> Steps | None:
    """The steps of a session's ``imu`` stream (columns ``t ax ay az qw qx qy qz``), or None when it
    has no such stream."""
    if not session.has_stream("imu"):
        return None
    imu = session.read_table("imu")
    if not all(c in imu for c in ("ax", "ay", "az", "qw", "qx", "qy", "qz")):
        return None
    acc = np.column_stack([imu["ax"], imu["ay"], imu["az"]]).astype(float)
    q = np.column_stack([imu["qw"], imu["qx"], imu["qy"], imu["qz"]]).astype(float)
    ok = np.isfinite(acc).all(axis=1) & np.isfinite(q).all(axis=1)
    return detect_steps(np.asarray(imu["t"], float)[ok], acc[ok], q[ok])

"""SE(2) poses and their algebra, trajectories and TUM files.

Poses are arrays of shape ``(..., 3)`` holding ``(x, y, yaw)`` in metres and radians; every function
works on a single pose or on a stack of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2 * np.pi)


def _wrap1(a: float) -> float:
    """``wrap_angle`` of one float."""
    return math.pi - (math.pi - a) % (2 * math.pi)


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return a ⊕ b: pose b expressed in the frame of which a is the pose."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape == (3,) and b.shape == (3,):  # one pose: plain floats (the front end's per-scan calls)
        (ax, ay, ath), (bx, by, bth) = a.tolist(), b.tolist()
        c, s = math.cos(ath), math.sin(ath)
        return np.array([ax + c * bx - s * by, ay + s * bx + c * by, _wrap1(ath + bth)])
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a: np.ndarray) -> np.ndarray:
    """Return ⊖a, so that compose(a, inverse(a)) is the identity."""
    a = np.asarray(a, dtype=float)
    if a.shape == (3,):
        ax, ay, ath = a.tolist()
        c, s = math.cos(ath), math.sin(ath)
        return np.array([-c * ax - s * ay, s * ax - c * ay, _wrap1(-ath)])
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return ⊖a ⊕ b, the pose of b in the frame of a."""
    return compose(inverse(a), b)


def transform_points(pose: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Map (N, 2) points from the frame of ``pose`` into the world frame."""
    pose = np.asarray(pose, dtype=float)
    pts = np.asarray(pts, dtype=float)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    rot = np.array([[c, -s], [s, c]])
    return pts @ rot.T + pose[:2]


def yaw_to_quaternion(yaw: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) as ``qx qy qz qw`` for rotations about z."""
    yaw = np.asarray(yaw, dtype=float)
    zeros = np.zeros_like(yaw)
    return np.stack([zeros, zeros, np.sin(yaw / 2), np.cos(yaw / 2)], axis=-1)


def quaternion_to_yaw(q: np.ndarray) -> np.ndarray:
    """Yaw (rotation about z) of quaternions given as ``qx qy qz qw`` (..., 4)."""
    q = np.asarray(q, dtype=float)
    qx, qy, qz, qw = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))


@dataclass
class Trajectory:
    """Timed SE(2) poses with a height per pose (floor height for 2D sessions)."""

    t: np.ndarray
    poses: np.ndarray
    z: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=np.float64)
        self.poses = np.asarray(self.poses, dtype=np.float64).reshape(-1, 3)
        self.z = np.zeros(len(self.t)) if self.z is None else np.asarray(self.z, dtype=np.float64)
        if not (len(self.t) == len(self.poses) == len(self.z)):
            raise ValueError("trajectory arrays differ in length")

    def __len__(self) -> int:
        return len(self.t)

    @property
    def xy(self) -> np.ndarray:
        """Positions (N, 2)."""
        return self.poses[:, :2]

    def distance(self) -> float:
        """Length of the horizontal path in metres."""
        return float(np.sum(np.linalg.norm(np.diff(self.xy, axis=0), axis=1)))


def format_tum(traj: Trajectory) -> str:
    """The trajectory as TUM text: ``t x y z qx qy qz qw`` per line."""
    q = yaw_to_quaternion(traj.poses[:, 2])
    rows = np.column_stack([traj.t, traj.poses[:, 0], traj.poses[:, 1], traj.z, q])
    lines = [
        f"{r[0]:.6f} {r[1]:.6f} {r[2]:.6f} {r[3]:.6f} {r[4]:.9f} {r[5]:.9f} {r[6]:.9f} {r[7]:.9f}"
        for r in rows
    ]
    return "# t x y z qx qy qz qw\n" + "\n".join(lines) + ("\n" if lines else "")


def read_tum(path: Path) -> Trajectory:
    """Read a TUM trajectory; a malformed line raises H4loError naming file and line."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise H4loError(f"{path}: cannot read trajectory ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise H4loError(f"{path}: not UTF-8 text (byte {exc.start}); expected a TUM trajectory") from None
    return parse_tum(text, str(path))


def parse_tum(text: str, where: str) -> Trajectory:
    """A TUM trajectory from its text: finite poses, strictly increasing times; H4loError naming
    ``where`` and the line otherwise."""
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 8:
            raise H4loError(
                f"{where}:{number}: expected 8 numbers 't x y z qx qy qz qw', got {len(parts)}"
            )
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise H4loError(f"{where}:{number}: expected numbers, got {line[:60]!r}") from None
    data = np.array(rows, dtype=float).reshape(-1, 8)
    if not np.all(np.isfinite(data)):
        bad = int(np.argmax(~np.all(np.isfinite(data), axis=1)))
        raise H4loError(f"{where}: pose {bad + 1} is not finite")
    if len(data) > 1 and np.any(np.diff(data[:, 0]) <= 0):
        bad = int(np.argmax(np.diff(data[:, 0]) <= 0)) + 2
        raise H4loError(f"{where}: timestamps not strictly increasing at pose {bad}")
    yaw = quaternion_to_yaw(data[:, 4:8])
    return Trajectory(t=data[:, 0], poses=np.column_stack([data[:, 1:3], yaw]), z=data[:, 3])


def fit_se2(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The rigid transform ``(x, y, yaw)`` minimising ``sum |T(src) - dst|²`` over (N, 2) points (Kabsch)."""
    src, dst = np.asarray(src, dtype=float), np.asarray(dst, dtype=float)
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ms, dst - md
    yaw = np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    c, s = np.cos(yaw), np.sin(yaw)
    t = md - np.array([c * ms[0] - s * ms[1], s * ms[0] + c * ms[1]])
    return np.array([t[0], t[1], yaw])


def interpolate_poses(t_traj: np.ndarray, poses: np.ndarray, t_query: np.ndarray,
                      max_gap: float) -> tuple[np.ndarray, np.ndarray]:
    """SE(2) poses at ``t_query``, linear in x/y and along the shortest yaw arc.

    A query outside the trajectory, or between two poses more than ``max_gap`` seconds apart
    (and not exactly at one of them), is invalid (its row is NaN and its mask entry False). Returns ``(poses (N, 3), valid (N,))``.
    """
    t_traj = np.asarray(t_traj, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    tq = np.asarray(t_query, dtype=np.float64)
    out = np.full((tq.size, 3), np.nan)
    if t_traj.size < 2:
        return out, np.zeros(tq.size, bool)
    i = np.clip(np.searchsorted(t_traj, tq, side="right") - 1, 0, t_traj.size - 2)
    t0, t1 = t_traj[i], t_traj[i + 1]
    valid = (tq >= t_traj[0]) & (tq <= t_traj[-1]) & (((t1 - t0) <= max_gap) | (tq == t0) | (tq == t1))
    w = np.where(t1 > t0, (tq - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0)
    p0, p1 = poses[i], poses[i + 1]
    dyaw = np.angle(np.exp(1j * (p1[:, 2] - p0[:, 2])))
    out[:, :2] = p0[:, :2] + w[:, None] * (p1[:, :2] - p0[:, :2])
    out[:, 2] = np.angle(np.exp(1j * (p0[:, 2] + w * dyaw)))
    out[~valid] = np.nan
    return out, valid

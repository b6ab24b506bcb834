"""The tag's lever arm: where on the surveyor (in the pose frame) the BLE tag sits."""
from __future__ import annotations

import numpy as np


def apply_lever_arm(poses: np.ndarray, lever: tuple[float, float]) -> np.ndarray:
    """Positions ``(N, 2)`` of a point fixed at ``lever`` (x forward, y left) in the pose frame."""
    poses = np.asarray(poses, dtype=np.float64)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    lx, ly = lever
    return np.column_stack([poses[:, 0] + c * lx - s * ly, poses[:, 1] + s * lx + c * ly])


def tag_lever_arm(session, lever_x: float, lever_y: float) -> tuple[float, float]:
    """The tag's position in the pose frame: the parameters when given (not NaN), else the
    ``lever_arm = [x, y]`` of the session's first device of type ``ble-tag``, else (0, 0)."""
    if np.isfinite(lever_x) or np.isfinite(lever_y):
        return (float(np.nan_to_num(lever_x)), float(np.nan_to_num(lever_y)))
    for d in session.manifest.get("devices", []):
        if d.get("type") == "ble-tag" and "lever_arm" in d:
            lx, ly = d["lever_arm"][:2]
            return (float(lx), float(ly))
    return (0.0, 0.0)

"""Trajectory accuracy: the relation metric of Kümmerle et al. (2009) and ATE after SE(2) alignment.

A relation ``t1 t2 x y z roll pitch yaw`` is the pose at ``t2`` in the frame of the pose at ``t1``.
Its error is ``ε = ⊖δ_ref ⊕ δ_est``; the translational error is ``|ε_xy|`` (m) and the rotational
error ``|ε_yaw|`` (deg). Every relation time must have a pose within ``tolerance`` seconds: one that
has none is an error, never skipped.

:class:`ScanFit` asks the scans themselves about a relation: how well one scan lies on another
at a relative pose, and where it lies best (independent of any SLAM's grids and submaps).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.optimize import minimize

from h4lo.errors import H4loError
from h4lo.geometry import Trajectory, fit_se2, relative, transform_points, wrap_angle


def read_relations(path: Path) -> np.ndarray:
    """Relations (R, 8) ``t1 t2 x y z roll pitch yaw``; H4loError naming the bad line."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise H4loError(f"{path}: cannot read relations ({exc})") from None
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        if len(parts) != 8:
            raise H4loError(f"{path}:{number}: expected 8 numbers 't1 t2 x y z roll pitch yaw', got {len(parts)}")
        try:
            row = [float(p) for p in parts]
        except ValueError:
            raise H4loError(f"{path}:{number}: expected numbers, got {line.strip()[:60]!r}") from None
        if not np.all(np.isfinite(row)):
            raise H4loError(f"{path}:{number}: expected finite numbers")
        rows.append(row)
    if not rows:
        raise H4loError(f"{path}: no relations")
    return np.array(rows)


def match_times(t: np.ndarray, query: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest time in sorted ``t`` for each query, and whether it is within tolerance."""
    idx = np.clip(np.searchsorted(t, query), 1, len(t) - 1)
    left = np.abs(query - t[idx - 1]) <= np.abs(t[idx] - query)
    idx = np.where(left, idx - 1, idx)
    return idx, np.abs(t[idx] - query) <= tolerance


def relation_errors(traj: Trajectory, relations: np.ndarray, tolerance: float = 1e-3,
                    source: str = "relations") -> dict:
    """Per-relation errors and their statistics; H4loError when a relation time has no pose."""
    if len(traj) < 2:
        raise H4loError(f"{source}: the trajectory has fewer than 2 poses")
    i1, ok1 = match_times(traj.t, relations[:, 0], tolerance)
    i2, ok2 = match_times(traj.t, relations[:, 1], tolerance)
    bad = ~(ok1 & ok2)
    if bad.any():
        k = int(np.argmax(bad))
        which = relations[k, 0] if not ok1[k] else relations[k, 1]
        raise H4loError(f"{source}: relation {k + 1} time {which:.6f} has no pose within "
                        f"{tolerance * 1e3:g} ms ({int(bad.sum())} such relations)")
    est = relative(traj.poses[i1], traj.poses[i2])
    ref = relations[:, [2, 3, 7]]
    err = relative(ref, est)
    trans = np.hypot(err[:, 0], err[:, 1])
    rot = np.degrees(np.abs(wrap_angle(err[:, 2])))
    return {
        "n": int(len(relations)),
        "trans_mean": float(trans.mean()), "trans_std": float(trans.std()),
        "rot_mean_deg": float(rot.mean()), "rot_std_deg": float(rot.std()),
        "trans_median": float(np.median(trans)), "trans_max": float(trans.max()),
        "trans": trans, "rot_deg": rot,
    }


def ate(traj: Trajectory, reference: Trajectory, max_gap: float = 1.0) -> dict:
    """Absolute trajectory error: reference positions interpolated at the estimate's times (inside
    the reference's span and no farther than ``max_gap`` s from a reference pose), SE(2)-aligned."""
    if len(reference) < 2 or len(traj) < 2:
        raise H4loError("ate: both trajectories need at least 2 poses")
    t = traj.t
    inside = (t >= reference.t[0]) & (t <= reference.t[-1])
    idx, near = match_times(reference.t, t, max_gap)
    use = inside & near
    if use.sum() < 3:
        raise H4loError(f"ate: only {int(use.sum())} poses overlap the reference in time (need 3)")
    ref_xy = np.column_stack([np.interp(t[use], reference.t, reference.xy[:, k]) for k in range(2)])
    est_xy = traj.xy[use]
    T = fit_se2(est_xy, ref_xy)
    c, s = np.cos(T[2]), np.sin(T[2])
    aligned = est_xy @ np.array([[c, s], [-s, c]]) + T[:2]
    err = np.linalg.norm(aligned - ref_xy, axis=1)
    return {"n": int(use.sum()), "rmse": float(np.sqrt(np.mean(err**2))), "mean": float(err.mean()),
            "median": float(np.median(err)), "max": float(err.max()),
            "alignment": {"x": float(T[0]), "y": float(T[1]), "yaw_deg": float(np.degrees(T[2]))}}


class ScanFit:
    """How well sensor-frame points lie on a reference scan: the mean squared distance (m²) to the
    reference's nearest point, each distance cut at ``cut`` m (a point on nothing the reference saw
    counts ``cut``), on a distance field of ``cell`` m."""

    def __init__(self, reference: np.ndarray, cell: float = 0.03, cut: float = 0.3) -> None:
        reference = np.asarray(reference, float).reshape(-1, 2)
        if len(reference) == 0:
            raise H4loError("scan fit: the reference scan has no points")
        self.cell, self.cut = cell, cut
        self.origin = reference.min(axis=0) - cut
        cols, rows = (np.ceil((reference.max(axis=0) + cut - self.origin) / cell).astype(int) + 1)
        free = np.ones((rows, cols), bool)
        c = ((reference - self.origin) / cell).astype(int)
        free[c[:, 1], c[:, 0]] = False
        self.distance = np.minimum(distance_transform_edt(free) * cell, cut)

    def fit(self, points: np.ndarray, pose: np.ndarray) -> float:
        """Mean squared cut distance of ``points`` placed at ``pose`` (x, y, yaw) in the reference's
        frame (``cut`` squared when there are none: nothing lies on the reference)."""
        if len(points) == 0:
            return self.cut**2
        c = np.floor((transform_points(np.asarray(pose, float), points) - self.origin) / self.cell).astype(int)
        rows, cols = self.distance.shape
        inside = (c[:, 0] >= 0) & (c[:, 1] >= 0) & (c[:, 0] < cols) & (c[:, 1] < rows)
        d = np.full(len(c), self.cut)
        d[inside] = self.distance[c[inside, 1], c[inside, 0]]
        return float(np.mean(d**2))

    def best(self, points: np.ndarray, starts: list[np.ndarray]) -> tuple[np.ndarray, float]:
        """The pose of best fit found by Nelder-Mead from each of ``starts`` (simplex 5 cm, 1°), and its fit."""
        step = np.diag([0.05, 0.05, np.radians(1.0)])
        found = []
        for start in starts:
            x0 = np.asarray(start, float)
            res = minimize(lambda x: self.fit(points, x), x0, method="Nelder-Mead",
                           options={"initial_simplex": np.vstack([x0, x0 + step]), "xatol": 1e-4, "fatol": 1e-7})
            found.append((res.x, float(res.fun)))
        pose, value = min(found, key=lambda f: f[1])
        return np.array([pose[0], pose[1], wrap_angle(pose[2])]), value

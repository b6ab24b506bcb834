"""The building frame: one frame for all sessions of a building.

A session's ``[frame]`` (``x``, ``y``, ``yaw_deg``, ``reference``) is the transform from its own
poses to the building frame named ``reference``: ``p_building = frame ⊕ p_session``. It is found
from (a) a known transform, (b) two or more control points (session coordinates -> building
coordinates, least squares), or (c) matching the session's occupancy map against a reference
session's map (rotation search, translation by FFT cross-correlation).
"""
from __future__ import annotations

import hashlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from h4lo.errors import H4loError
from h4lo.geometry import compose, fit_se2, transform_points
from h4lo.mapfiles import read_map


def frame_pose(manifest: Mapping) -> np.ndarray:
    """``[frame]`` transform ``(x, y, yaw)`` of a session manifest (identity when absent)."""
    f = manifest.get("frame") or {}
    return np.array([float(f.get("x", 0.0)), float(f.get("y", 0.0)),
                     np.deg2rad(float(f.get("yaw_deg", 0.0)))])


def building_pose(session) -> np.ndarray:
    """``[frame]`` transform ``(x, y, yaw)`` of a session (identity when absent)."""
    return frame_pose(session.manifest)


def to_building(session, poses: np.ndarray) -> np.ndarray:
    """Poses ``(N, 3)`` in the session's own frame, in its building frame."""
    poses = np.asarray(poses, float)
    return compose(np.broadcast_to(building_pose(session), poses.shape), poses)


def frame_id(session) -> str:
    """``[frame].reference`` of a session, else ``own:<name>`` (its own, unregistered frame)."""
    f = session.manifest.get("frame") or {}
    return str(f.get("reference") or f"own:{session.manifest.get('name', session.path.name)}")


def _name(session) -> str:
    return str(session.manifest.get("name", session.path.name))


def require_one_frame(sessions) -> str:
    """The one building frame of ``sessions``; H4loError naming each session in another frame and
    the ``h4lo frame`` command that puts it into the frame most of them share."""
    frames = [frame_id(s) for s in sessions]
    if len(set(frames)) <= 1:
        return frames[0] if frames else ""
    registered = [f for f in frames if not f.startswith("own:")]
    target = Counter(registered or frames).most_common(1)[0][0]
    ref = sessions[frames.index(target)]
    by_name = {_name(s): s for s in sessions}
    fixes = []
    for s, f in zip(sessions, frames):
        if f == target:
            continue
        owner = f[len("own:"):] if f.startswith("own:") else None
        if owner == _name(s):
            why = "is not registered"
        elif owner is not None:
            later = f" before {owner} was registered to {target!r}" if frame_id(by_name.get(owner, s)) == target else ""
            why = f"was framed to {owner}{later}, so it is still in {owner}'s own frame"
        else:
            why = f"is in {f!r}"
        fixes.append(f"{s.path} {why}: run 'h4lo frame {s.path} --to {ref.path}'")
    raise H4loError(f"the sessions are in different frames ({', '.join(sorted(set(frames)))}); " + "; ".join(fixes))


def parse_transform(text: str) -> np.ndarray:
    """``"x,y,deg"`` -> ``(x, y, yaw_rad)``; H4loError when malformed."""
    try:
        x, y, deg = (float(v) for v in text.split(","))
    except ValueError:
        raise H4loError(f"--transform {text!r}: expected x,y,deg (three numbers)") from None
    return np.array([x, y, np.deg2rad(deg)])


def read_control_points(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Control points file: CSV ``x,y,bx,by`` (session coordinates, building coordinates)."""
    from h4lo.tables import read_csv_table

    t = read_csv_table(Path(path), required=("x", "y", "bx", "by"))
    src = np.column_stack([t["x"], t["y"]])
    dst = np.column_stack([t["bx"], t["by"]])
    if len(src) < 2:
        raise H4loError(f"{path}: expected at least two control points, got {len(src)}")
    if not (np.isfinite(src).all() and np.isfinite(dst).all()):
        raise H4loError(f"{path}: control points must all be numbers")
    return src, dst


def checkpoint_control_points(session) -> tuple[np.ndarray, np.ndarray]:
    """Control points from the surveyor's checkpoints (``checkpoints.csv``: where they were, in
    building metres, at session times): the poses there (session coordinates, interpolated) and the
    checkpoints' positions."""
    from h4lo.evaluate.checkpoints import read_checkpoints
    from h4lo.geometry import interpolate_poses

    path = session.path / "checkpoints.csv"
    marks = read_checkpoints(path)
    if len(marks["t"]) < 2:
        raise H4loError(f"{path}: expected at least two checkpoints (t,x,y,floor), got {len(marks['t'])}")
    traj = session.poses()
    at, ok = interpolate_poses(traj.t, traj.poses, marks["t"], 2.0)
    if not ok.all():
        bad = marks["t"][~ok][0]
        raise H4loError(f"{path}: checkpoint at t={bad:g} s has no pose within 2 s")
    return at[:, :2], np.column_stack([marks["x"], marks["y"]])


def fit_points(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, float]:
    """Rigid 2D transform ``(x, y, yaw)`` mapping ``src`` onto ``dst`` in least squares (Kabsch),
    and the RMS residual (m)."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    if len(src) < 2 or np.linalg.norm(src - src.mean(0), axis=1).max() < 1e-9:
        raise H4loError("control points: expected at least two distinct points")
    pose = fit_se2(src, dst)
    res = dst - transform_points(pose, src)
    return pose, float(np.sqrt(np.mean(np.sum(res ** 2, axis=1))))


def read_map_points(map_dir: Path) -> tuple[np.ndarray, float]:
    """Occupied cells of ``map.pgm`` + ``map.yaml`` (ROS map_server) as world points, and the
    map's resolution."""
    yaml_path = Path(map_dir) / "map.yaml"
    if not yaml_path.is_file():
        raise H4loError(f"{map_dir}: no occupancy map (map.pgm + map.yaml); run 'h4lo poses' first")
    occ = read_map(yaml_path)
    rows, cols = np.nonzero(occ.image < 100)
    h = occ.image.shape[0]
    # Row 0 of the image is the top (largest y).
    pts = np.column_stack([occ.origin[0] + (cols + 0.5) * occ.resolution,
                           occ.origin[1] + (h - rows - 0.5) * occ.resolution])
    return pts, occ.resolution


@dataclass(frozen=True)
class MapMatch:
    """Result of :func:`match_maps`."""

    pose: np.ndarray       # (x, y, yaw): session map -> reference map
    score: float           # fraction of session cells landing on (blurred) reference cells
    runner_up: float       # best score at a rotation more than 10 degrees away


def match_maps(pts: np.ndarray, ref_pts: np.ndarray, res: float, step_deg: float = 2.0,
               blur_cells: float = 1.5) -> MapMatch:
    """Transform that lays occupied points ``pts`` onto ``ref_pts``: for each rotation (every
    ``step_deg``, then refined to a tenth of it), the best translation by FFT cross-correlation of
    rasterised images (the reference blurred by ``blur_cells``)."""
    from scipy.ndimage import gaussian_filter

    pts, ref_pts = np.asarray(pts, float), np.asarray(ref_pts, float)
    if len(pts) < 10 or len(ref_pts) < 10:
        raise H4loError("map matching: expected maps with at least 10 occupied cells each")
    c_pts, c_ref = pts.mean(0), ref_pts.mean(0)
    a, b = pts - c_pts, ref_pts - c_ref
    half = max(np.abs(a).max(), np.abs(b).max()) * 1.5 + 4 * res
    n = int(2 ** np.ceil(np.log2(2 * half / res)))
    ref_img = _raster(b, res, n)
    ref_img = gaussian_filter(ref_img, blur_cells)
    ref_f = np.fft.rfft2(ref_img)

    def score(deg: float) -> tuple[float, np.ndarray]:
        th = np.deg2rad(deg)
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        img = _raster(a @ R.T, res, n)
        corr = np.fft.irfft2(ref_f * np.conj(np.fft.rfft2(img)), s=(n, n))
        k = np.unravel_index(int(np.argmax(corr)), corr.shape)
        shift = np.array([(k[1] + n // 2) % n - n // 2, (k[0] + n // 2) % n - n // 2]) * res
        return float(corr[k] / max(img.sum(), 1.0)), shift

    coarse = np.arange(0.0, 360.0, step_deg)
    scores = np.array([score(d)[0] for d in coarse])
    best = float(coarse[int(np.argmax(scores))])
    far = np.abs(np.angle(np.exp(1j * np.deg2rad(coarse - best)))) > np.deg2rad(10)
    fine = best + np.arange(-step_deg, step_deg + 1e-9, step_deg / 10)
    results = [score(d) for d in fine]
    i = int(np.argmax([r[0] for r in results]))
    deg, (s, shift) = float(fine[i]), results[i]
    th = np.deg2rad(deg)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    t = c_ref + shift - R @ c_pts
    return MapMatch(np.array([t[0], t[1], np.angle(np.exp(1j * th))]), s,
                    float(scores[far].max()) if far.any() else 0.0)


def _raster(pts: np.ndarray, res: float, n: int) -> np.ndarray:
    """Points centred on 0 into an ``n x n`` image (x = column, y = row)."""
    ij = np.floor(pts / res).astype(np.int64) + n // 2
    keep = (ij >= 0).all(axis=1) & (ij < n).all(axis=1)
    img = np.zeros((n, n))
    np.add.at(img, (ij[keep, 1], ij[keep, 0]), 1.0)
    return np.minimum(img, 1.0)


def match_to(session, other) -> tuple[np.ndarray, str, dict]:
    """Transform that lays ``session``'s occupancy map onto the reference session ``other``'s, in
    ``other``'s building frame: ``(pose, frame name, detail)`` (score, runner-up, a warning when
    ambiguous). Writes nothing."""
    from h4lo.geometry import compose

    pts, res = read_map_points(session.derived_dir("poses"))
    ref_pts, _ = read_map_points(other.derived_dir("poses"))
    m = match_maps(pts, ref_pts, res)
    detail = {"score": round(m.score, 4), "runner_up": round(m.runner_up, 4), "to": str(other.path)}
    if m.score < 1.2 * m.runner_up:
        detail["warning"] = "ambiguous match (runner-up rotation nearly as good)"
    return compose(building_pose(other), m.pose), frame_id(other), detail


def require_one_source(to, points, checkpoints: bool, transform) -> None:
    """H4loError unless exactly one way of registering is given (``register``'s arguments, or the
    command's options before their files are read)."""
    if sum(v is not None for v in (to, points, transform)) + bool(checkpoints) != 1:
        raise H4loError("h4lo frame: give exactly one of --to REF_SESSION, --points FILE, --checkpoints, --transform x,y,deg")


def register(session, *, to=None, points: tuple[np.ndarray, np.ndarray] | None = None,
             checkpoints: bool = False, transform: np.ndarray | None = None, reference: str = "") -> dict:
    """Put ``session`` into a building frame and write ``[frame]`` (what ``h4lo frame`` does): by
    map matching ``to`` a reference session, by control ``points`` ``(session xy, building xy)``
    or those of its ``checkpoints`` (:func:`checkpoint_control_points`), or by a known
    ``transform`` ``(x, y, yaw)``. Returns the written frame as a dict."""
    require_one_source(to, points, checkpoints, transform)
    if checkpoints:
        points = checkpoint_control_points(session)
    name = reference or f"building:{session.manifest.get('name')}"
    detail: dict = {}
    if transform is not None:
        pose, method = np.asarray(transform, float), "transform"
    elif points is not None:
        pose, rms = fit_points(*points)
        method, detail = "control points", {"rms_m": round(rms, 4)}
    else:
        pose, name, detail = match_to(session, to)
        method = "map matching"
    set_frame(session, pose, name, method, detail)
    return {"x": float(pose[0]), "y": float(pose[1]), "yaw_deg": float(np.rad2deg(pose[2])),
            "reference": name, "method": method, **detail}


def set_frame(session, pose: np.ndarray, reference: str, method: str, detail: dict | None = None) -> None:
    """Write ``[frame]`` into the session's manifest, with the digest of the poses it was found on."""
    poses = poses_digest(session)
    session.update_manifest(frame={"x": float(pose[0]), "y": float(pose[1]),
                                   "yaw_deg": float(np.rad2deg(pose[2])), "reference": reference,
                                   "method": method, **(detail or {}), **({"poses": poses} if poses else {})})


def poses_digest(session) -> str | None:
    """A short hash of the session's derived trajectory, or None when it has no derived poses."""
    path = session.derived_dir("poses") / "trajectory.tum"
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16] if path.is_file() else None


def stale_frame(session) -> str | None:
    """Why ``[frame]`` no longer fits the session's poses (they changed after ``h4lo frame``), or None.

    The transform maps the poses it was found on; other poses (another plugin or parameters) start
    from another origin or drift otherwise, so the session must be registered again."""
    registered = (session.manifest.get("frame") or {}).get("poses")
    current = poses_digest(session)
    if not registered or not current or registered == current:
        return None
    return (f"{session.path}: [frame] was found on other poses than derived/poses/ now holds; "
            f"run 'h4lo frame' again")

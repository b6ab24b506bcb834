"""KISS-ICP odometry on 2D scans: lift to z = 0, time-stamp each point, register scan by scan.

Arrays in, arrays out: the scans arrive as flat ``Scans`` arrays, the result is one SE(2) pose
``(x, y, yaw)`` per scan, at the time of the scan's first point (``t[i]``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np
from scipy.spatial import cKDTree

from h4lo.geometry import compose, relative
from h4lo.slam import step_sigma
from h4lo_kiss_icp import fusion, kiss
from h4lo_kiss_icp.params import Params

MIN_POINTS = 8               # fewer valid returns than this: keep the prediction, do not register
MAX_EXTRAPOLATION = 3.0      # constant-velocity prediction over a gap: at most this many intervals
FULL_TURN = np.radians(300)  # scans whose angles span this much come from a spinning LiDAR
SECOND_GUESS_M = 0.1         # a result this far from the constant-velocity guess also tries that guess
AGREE_DEG, AGREE_M = 0.5, 0.1  # two registrations closer than this found the same minimum
INLIER_DISTANCE = 0.05       # m: a scan point this close to a map point fits the map


@dataclass
class Odometry:
    """Poses (N, 3) at the scan times, plus figures about the run."""

    poses: np.ndarray
    registered: np.ndarray   # (N,) bool: the scan was matched against the local map
    frames: list[np.ndarray]  # (M_i, 2) each scan's valid points, deskewed, in the sensor frame at t[i]
    seconds: float           # wall-clock time of the registration loop
    cpu_seconds: float       # processor time of this process during the loop (fair on a busy machine)
    deskewed: bool           # whether the scans were deskewed (per-point times known)
    fused: int = 0           # scans whose registration was weighed against the odometry's step
    refused: int = 0         # scans whose registration disagreed with the odometry beyond both noises

    @property
    def scans_per_second(self) -> float:
        """Scans per wall-clock second."""
        return len(self.poses) / self.seconds if self.seconds > 0 else float("inf")

    @property
    def scans_per_cpu_second(self) -> float:
        """Scans per second of processor time (what one free core would give with threads = 1)."""
        return len(self.poses) / self.cpu_seconds if self.cpu_seconds > 0 else float("inf")


def se2_to_matrix(pose: np.ndarray) -> np.ndarray:
    """4x4 homogeneous matrix of a planar pose (x, y, yaw)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = pose[:2]
    return m


def matrix_to_se2(m: np.ndarray) -> np.ndarray:
    """Planar part (x, y, yaw) of a 4x4 pose; roll, pitch and z are dropped."""
    return np.array([m[0, 3], m[1, 3], np.arctan2(m[1, 0], m[0, 0])])


def scale_motion(delta: np.ndarray, f: float) -> np.ndarray:
    """The motion ``delta`` (x, y, yaw) scaled by ``f`` along its screw: exp(f * log(delta))."""
    theta = delta[2]
    if abs(theta) < 1e-9:
        return np.array([f * delta[0], f * delta[1], 0.0])
    a, b = np.sin(theta) / theta, (1 - np.cos(theta)) / theta
    v = np.linalg.solve([[a, -b], [b, a]], delta[:2])           # log: twist of delta
    th = f * theta
    a2, b2 = np.sin(th) / th, (1 - np.cos(th)) / th
    return np.array([f * (a2 * v[0] - b2 * v[1]), f * (b2 * v[0] + a2 * v[1]), th])


def point_times(
    t: np.ndarray, offsets: np.ndarray, angle: np.ndarray, point_dt: np.ndarray | None, scan_duration: float
) -> np.ndarray | None:
    """Seconds after ``t[i]`` at which each point was measured, or None when it cannot be known.

    ``point_dt`` when the recording has it; otherwise from the point's position in its scan: point k
    of n is taken at k / n of the scan duration: ``scan_duration``, or for a spinning LiDAR whose
    scans cover a full turn, the interval to the next scan (it measures all the time). Partial scans
    (a 180-degree SICK) without ``point_dt`` or ``scan_duration`` have no known timing: None.
    """
    if point_dt is not None:
        return np.asarray(point_dt, dtype=np.float64)
    counts = np.diff(offsets)
    if scan_duration > 0:
        duration = np.full(len(t), scan_duration)
    else:
        if angular_coverage(angle[: offsets[min(len(t), 10)]]) < FULL_TURN:
            return None
        gaps = np.diff(t)
        period = float(np.median(gaps)) if len(gaps) else 0.0
        duration = np.append(gaps, period)
        duration = np.minimum(duration, MAX_EXTRAPOLATION * period) if period > 0 else duration
    scan_of_point = np.repeat(np.arange(len(t)), counts)
    index = np.arange(offsets[-1]) - offsets[scan_of_point]
    return index / np.maximum(counts[scan_of_point], 1) * duration[scan_of_point]


def angular_coverage(angle: np.ndarray) -> float:
    """The angle (rad) that the directions cover: a full turn minus the widest empty sector."""
    if len(angle) < 2:
        return 0.0
    a = np.sort(np.mod(angle.astype(np.float64), 2 * np.pi))
    return float(2 * np.pi - np.max(np.diff(np.append(a, a[0] + 2 * np.pi))))


def lift_points(angle: np.ndarray, rng: np.ndarray) -> np.ndarray:
    """(M, 3) points of the returns in the sensor frame, z = 0."""
    a = angle.astype(np.float64)
    r = rng.astype(np.float64)
    return np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros_like(r)])


def _config(k: dict, p: Params):
    cfg = k["config.config"]
    return k["config"].KISSConfig(
        data=cfg.DataConfig(max_range=p.max_range, min_range=p.min_range, deskew=p.deskew),
        registration=cfg.RegistrationConfig(
            max_num_iterations=p.max_iterations, convergence_criterion=p.convergence, max_num_threads=p.threads
        ),
        mapping=cfg.MappingConfig(voxel_size=p.voxel_size, max_points_per_voxel=p.max_points_per_voxel),
        adaptive_threshold=cfg.AdaptiveThresholdConfig(
            fixed_threshold=p.fixed_threshold or None,
            initial_threshold=p.initial_threshold,
            min_motion_th=p.min_motion,
        ),
    )


def run_odometry(
    t: np.ndarray,
    offsets: np.ndarray,
    angle: np.ndarray,
    rng: np.ndarray,
    point_dt: np.ndarray | None,
    params: Params,
    yaw: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    progress: Callable[[int, int], None] | None = None,
    commanded: bool = False,
) -> Odometry:
    """Register every scan against KISS-ICP's local voxel map; return the poses at the scan times.

    ``yaw`` (N,), when given, is an orientation sensor's yaw at the scan times (NaN where unknown):
    its change between scans replaces the constant-velocity rotation of the initial guess.
    ``prior`` (N, 3), when given, is another odometry (wheels) at the scan times (NaN where unknown):
    its motion between scans replaces the constant-velocity guess altogether, and with ``fuse_odometry``
    each registration is weighed against that motion (:mod:`h4lo_kiss_icp.fusion`); ``commanded``:
    the prior integrates motion commands, whose noise is ``command_sigma_*``.

    A scan measured before its time stamp (``point_dt`` <= 0: stamped at the revolution's end) is
    deskewed by the motion from the scan before, first the predicted one, then, after registration,
    the matched one, and registered again from there (a 2 Hz LiDAR on a turning robot sees 15-30
    degrees of turn within one revolution).
    """
    k = kiss.load()
    config = _config(k, params)
    preprocessor = k["preprocess"].get_preprocessor(config)
    registration = k["registration"].get_registration(config)
    local_map = k["mapping"].get_voxel_hash_map(config)
    threshold = k["threshold"].get_threshold_estimator(config)
    downsample = k["voxelization"].voxel_down_sample

    t = np.asarray(t, dtype=np.float64)
    n = len(t)
    offsets = np.asarray(offsets, dtype=np.int64)
    rng = np.asarray(rng)
    valid = (rng > 0) & (rng >= params.min_range) & (rng <= params.max_range) & np.isfinite(rng)
    xyz = lift_points(np.asarray(angle)[valid], rng[valid])
    times = point_times(t, offsets, np.asarray(angle), point_dt, params.scan_duration)
    deskew = params.deskew and times is not None
    dts = times[valid] if times is not None else np.zeros(len(xyz))
    kept = np.concatenate([[0], np.cumsum(valid)])[offsets]          # offsets into the valid points

    second_guess = params.second_guess_deg > 0 and (yaw is not None or prior is not None)
    poses = np.zeros((n, 3))
    frames = []
    registered = np.zeros(n, dtype=bool)
    fused = refused = 0
    pose = np.zeros(3)
    last_delta, last_gap = np.zeros(3), 0.0
    started, started_cpu = time.perf_counter(), time.process_time()
    for i in range(n):
        gap = t[i] - t[i - 1] if i else 0.0
        velocity = (last_delta, last_gap)
        delta = _predict(i - 1, i, t, velocity, yaw, prior) if i else np.zeros(3)
        guess = se2_to_matrix(pose) @ se2_to_matrix(delta)
        frame, stamps = xyz[kept[i] : kept[i + 1]], dts[kept[i] : kept[i + 1]]
        before = i > 0 and len(stamps) > 0 and float(np.median(stamps)) < 0   # measured before t[i]
        if before or i + 1 == n:   # the motion during this scan, for deskewing
            during, span = delta, gap
        else:
            during, span = _predict(i, i + 1, t, velocity, yaw, prior), t[i + 1] - t[i]
        if len(frame) >= MIN_POINTS:
            points = _deskew(preprocessor, frame, stamps, during, span, deskew)
            frame_map, source = _samples(downsample, points, params)
            sigma = threshold.get_threshold()
            align = partial(registration.align_points_to_map, voxel_map=local_map,
                            max_correspondance_distance=3 * sigma, kernel=sigma)
            new = align(points=source, initial_guess=guess)
            if second_guess and i > 1:
                plain = se2_to_matrix(pose) @ se2_to_matrix(_predict(i - 1, i, t, velocity, None, None))
                new, guess = _second_guess(new, guess, plain, partial(align, points=source), source, local_map,
                                           params.second_guess_deg)
            if before and deskew and params.recompensate:   # the shape the matched motion saw
                matched = matrix_to_se2(np.linalg.inv(se2_to_matrix(pose)) @ new)
                points = _deskew(preprocessor, frame, stamps, matched, gap, deskew)
                frame_map, source = _samples(downsample, points, params)
                new = align(points=source, initial_guess=new)
            new = se2_to_matrix(matrix_to_se2(new))                  # stay in the plane
            step = _prior_step(i, prior) if params.fuse_odometry else None
            if step is not None:
                new, agreed = _fused(new, pose, step, source, frame_map, params, commanded)
                fused, refused = fused + agreed, refused + (not agreed)
            threshold.update_model_deviation(np.linalg.inv(guess) @ new)
            local_map.update(frame_map, new)
            registered[i] = True
            new_pose = matrix_to_se2(new)
            frames.append(points[:, :2])
        else:
            new_pose = matrix_to_se2(guess)
            frames.append(frame[:, :2])
        if i:
            last_delta = matrix_to_se2(np.linalg.inv(se2_to_matrix(pose)) @ se2_to_matrix(new_pose))
            last_gap = gap
        pose = poses[i] = new_pose
        if progress is not None and (i % 200 == 0 or i == n - 1):
            progress(i + 1, n)
    return Odometry(poses=poses, registered=registered, frames=frames, seconds=time.perf_counter() - started,
                    cpu_seconds=time.process_time() - started_cpu, deskewed=deskew, fused=fused, refused=refused)


def _samples(downsample: Callable, points: np.ndarray, params: Params) -> tuple[np.ndarray, np.ndarray]:
    """A scan's points sampled for the map (0.5 x voxel) and, from those, for ICP (``source_voxel``)."""
    frame_map = downsample(points, params.voxel_size * 0.5)
    return frame_map, downsample(frame_map, params.source_voxel or params.voxel_size * 1.5)


def _predict(i: int, j: int, t: np.ndarray, velocity: tuple[np.ndarray, float], yaw: np.ndarray | None,
             prior: np.ndarray | None) -> np.ndarray:
    """Predicted motion from scan i to scan j: the prior's, else constant velocity (with the IMU's yaw)."""
    if prior is not None and np.isfinite(prior[i]).all() and np.isfinite(prior[j]).all():
        return relative(prior[i], prior[j])
    last_delta, last_gap = velocity
    ratio = min((t[j] - t[i]) / last_gap, MAX_EXTRAPOLATION) if last_gap > 0 else 0.0
    delta = scale_motion(last_delta, ratio)
    if yaw is not None and np.isfinite(yaw[i]) and np.isfinite(yaw[j]):
        delta[2] = np.angle(np.exp(1j * (yaw[j] - yaw[i])))
    return delta


def _prior_step(i: int, prior: np.ndarray | None) -> np.ndarray | None:
    """The prior's motion from scan i - 1 to scan i, or None where it is not known."""
    if prior is None or i == 0 or not (np.isfinite(prior[i - 1]).all() and np.isfinite(prior[i]).all()):
        return None
    return relative(prior[i - 1], prior[i])


def _fused(new: np.ndarray, pose: np.ndarray, step: np.ndarray, source: np.ndarray, frame_map: np.ndarray,
           params: Params, commanded: bool) -> tuple[np.ndarray, bool]:
    """The registered pose ``new`` (4x4) weighed against the odometry's ``step`` from ``pose``; and
    whether the two agreed within their noise."""
    scan_info = fusion.scan_information(source[:, :2], frame_map[:, :2], params.registration_sigma)
    odo_info = fusion.odometry_information(*step_sigma(step, params, commanded))  # grid's noise model
    result, agreed = fusion.fuse(matrix_to_se2(new), compose(pose, step), scan_info, odo_info)
    return se2_to_matrix(result), agreed


def _differ(a: np.ndarray, b: np.ndarray, degrees: float, metres: float) -> bool:
    """Whether two 4x4 poses differ by more than ``degrees`` in yaw or ``metres`` in the plane."""
    e = np.linalg.inv(a) @ b
    return abs(np.arctan2(e[1, 0], e[0, 0])) > np.radians(degrees) or np.hypot(e[0, 3], e[1, 3]) > metres


def _fit(pose: np.ndarray, points: np.ndarray, map_tree: cKDTree) -> int:
    """How many of the scan's ``points`` land within INLIER_DISTANCE of a map point at ``pose``."""
    xy = points[:, :2] @ pose[:2, :2].T + pose[:2, 3]
    distance, _ = map_tree.query(xy, distance_upper_bound=INLIER_DISTANCE)
    return int(np.count_nonzero(np.isfinite(distance)))


def _second_guess(new: np.ndarray, guess: np.ndarray, plain: np.ndarray, align: Callable, source: np.ndarray,
                  local_map, degrees: float) -> tuple[np.ndarray, np.ndarray]:
    """KISS-ICP converges to the minimum next to its guess. When that guess came from a prior (wheel
    odometry, IMU yaw) and the result ends far from the constant-velocity guess ``plain``, register
    from ``plain`` too and keep the result (with its guess) that puts more scan points on the map.

    A wheel odometry that slips in turns (MIT CSAIL: 15-40 degrees off in a scan) otherwise drags
    KISS-ICP into the wrong minimum. A good prior costs little: its result mostly lies near the
    constant-velocity guess, or both registrations agree and no map tree is built."""
    if not _differ(new, plain, degrees, SECOND_GUESS_M):
        return new, guess
    other = align(initial_guess=plain)
    if not _differ(new, other, AGREE_DEG, AGREE_M):
        return new, guess
    map_tree = cKDTree(local_map.point_cloud()[:, :2], balanced_tree=False, compact_nodes=False)
    return (other, plain) if _fit(other, source, map_tree) > _fit(new, source, map_tree) else (new, guess)


def _deskew(preprocessor, frame: np.ndarray, stamps: np.ndarray, delta: np.ndarray, gap: float, enabled: bool):
    """Points of one scan in the sensor frame at the scan's start time ``t[i]``.

    kiss-icp normalises the stamps to [0, 1] and deskews onto the time of the scan's last point,
    assuming the given motion spans the first to the last point; it gets the predicted motion over
    that span, and the result is then moved back to the scan's start.
    """
    first, last = float(stamps.min()), float(stamps.max())
    if not enabled or gap <= 0 or last <= first:
        return frame
    span = se2_to_matrix(scale_motion(delta, (last - first) / gap))
    at_last = preprocessor.preprocess(frame, stamps, span)
    to_start = se2_to_matrix(scale_motion(delta, last / gap))
    return at_last @ to_start[:3, :3].T + to_start[:3, 3]

"""Local SLAM: every scan is matched against the active submap and inserted into it.

Scans on another floor than the last (``floors``) start that floor's next submap at the predicted
pose: the poses stay one continuous trajectory (the stairs and lift are dead-reckoned), while no
submap and no match ever mixes two floors.

The initial guess of each scan comes from odometry when given, else from a constant-velocity model
(optionally with the yaw change of an IMU). Gauss-Newton refinement runs on the submap's grids,
coarse to fine; when its score stays below ``fallback_score`` a correlative branch-and-bound search
in a window around the guess recovers from a bad guess before refining again; it also runs, with
its window widened to ``search_sigmas`` standard deviations of the odometry's (or IMU's) motion,
whenever that angular window exceeds ``search_turn_deg`` (a robot turning 30° between 2 Hz scans
on odometry that is only good to a fifth of its turns). Cells never observed
count 0.5 (neither hit nor free), so a scan moving into unseen space is not pulled back into the
known part of the submap.

The front end notices its own slips: a match that disagrees with the odometry (or the IMU's yaw)
by more than ``slip_sigmas`` times their noise while it scores below the segment's recent matches,
or whose score collapses below them and below what unseen space scores, starts a new trajectory
segment (a good match that disagrees means the odometry slipped: MIT CSAIL's stalls and jumps). The scan keeps its best fit (a stalled odometry is as likely as
a slipped match), new submaps start from it, and the link to the previous segment is only as
strong as that disagreement: the back end re-attaches the segment by a search as wide as the
link's uncertainty, so that a wrong turn is not carried on into the rest of the map.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from h4lo.geometry import compose, relative, transform_points, wrap_angle
from h4lo.params import Params, param
from h4lo.slam.grid import voxel_filter
from h4lo.slam.matcher import Pyramid, refine, search
from h4lo.slam.submaps import Submap, SubmapBuilder, SubmapParams


@dataclass
class LocalParams(Params):
    """Parameters of the local SLAM (``poses.local.<name>``)."""

    voxel: float = param(0.05, "voxel filter of the points inserted into submaps (m)", gt=0)
    match_voxel: float = param(0.05, "voxel filter of the points used for matching (m)", gt=0)
    translation_weight: float = param(5.0, "pull of the matcher towards the predicted position", ge=0)
    rotation_weight: float = param(1.0, "pull of the matcher towards the predicted yaw", ge=0)
    fallback_score: float = param(0.5, "below this match score, run the correlative search", ge=0, le=1.01)
    fallback_margin: float = param(0.05, "keep the search's pose only when it scores this much better", ge=0)
    search_linear_window: float = param(0.5, "half-size of that search (m)", gt=0)
    search_angular_window_deg: float = param(30.0, "half-size of that search (deg)", gt=0)
    guess_margin: float = param(0.0, "the constant-velocity guess replaces the odometry's / IMU's only when "
                                     "its match scores this much better", ge=0)
    search_sigmas: float = param(3.0, "the search's window covers this many standard deviations of the "
                                      "odometry's / IMU's motion (at least the fixed windows above)", ge=0)
    search_turn_deg: float = param(10.0, "the search also runs when that angular window exceeds this (deg)", gt=0)
    slip_sigmas: float = param(4.0, "a match this many prior standard deviations off the odometry / IMU "
                                    "starts a new segment (0: never)", ge=0)
    prior_sigma_xy: float = param(0.03, "noise of the odometry's step (m) ...", gt=0)
    prior_sigma_step: float = param(0.1, "... plus this fraction of the step length", ge=0)
    prior_sigma_yaw_deg: float = param(1.0, "noise of the odometry's / IMU's turn (deg) ...", gt=0)
    prior_sigma_turn: float = param(0.1, "... plus this fraction of the turn", ge=0)
    command_sigma_step: float = param(0.2, "commanded odometry: the step's noise, as a fraction of the step "
                                           "(instead of prior_sigma_step)", ge=0)
    command_sigma_turn: float = param(0.3, "commanded odometry: the turn's noise, as a fraction of the turn "
                                           "(instead of prior_sigma_turn)", ge=0)
    slip_score_drop: float = param(0.15, "a score this far below the median of the segment's last scans "
                                         "starts a new segment", gt=0)
    slip_window: int = param(30, "scans in that median", ge=2)
    recompensate: bool = param(True, "motion-compensate each scan again by its matched motion and refine it "
                                     "once more (scans with point delays)")
    unknown: float = param(0.5, "probability of never observed cells in matching (0.5: neither hit nor free)",
                           gt=0, lt=1)
    levels: tuple[int, ...] = field(default=(2, 1), metadata={"help": "matching levels (pooling factors)"}, init=False)
    smoothing: float = field(default=0.5, init=False)
    refresh_every: int = field(default=4, init=False)
    iterations: int = field(default=6, init=False)
    coarse_iterations: int = field(default=3, init=False)


@dataclass
class LocalResult:
    """Front-end poses and scores, the submaps, the number of correlative searches, and the
    segments: ``breaks`` are the first scans of new segments, ``break_sigma`` (B, 3) the standard
    deviation (m, m, rad) of the motion that joins each to the scan before it."""

    poses: np.ndarray
    scores: np.ndarray
    submaps: list[Submap]
    searches: int
    inserted: np.ndarray  # (N,) bool: the scans inserted into the submaps (at their pose)
    breaks: list[int] = field(default_factory=list)
    break_sigma: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    scans: list[np.ndarray] = field(default_factory=list)  # the scans as matched (motion-compensated)

    def arrays(self) -> dict[str, np.ndarray]:
        """Everything but the submaps and the matched scans, which :func:`rebuild` makes again
        from these exactly."""
        return {"poses": self.poses, "scores": self.scores, "searches": np.array(self.searches),
                "inserted": self.inserted, "breaks": np.array(self.breaks, np.int64).reshape(-1),
                "break_sigma": np.asarray(self.break_sigma, float).reshape(-1, 3)}


def rebuild(arrays: dict[str, np.ndarray], t: np.ndarray, scans_xy: list[np.ndarray], params: LocalParams,
            submap_params: SubmapParams, odometry: np.ndarray | None = None, imu_yaw: np.ndarray | None = None,
            point_dt: list[np.ndarray] | None = None, floors: np.ndarray | None = None) -> LocalResult:
    """The local SLAM's result from its :meth:`LocalResult.arrays` and the same inputs (and
    floors): the scans are motion-compensated and inserted as the matching did (new submaps at
    every segment break and every floor change)."""
    poses = np.asarray(arrays["poses"], float)
    inserted = np.asarray(arrays["inserted"], bool)
    breaks = [int(b) for b in arrays["breaks"]]
    starts = set(breaks)
    builder = SubmapBuilder(submap_params.resolution, submap_params.scans, unknown=params.unknown)
    out_scans = list(scans_xy)
    prev = -1
    for k in range(len(scans_xy)):
        if point_dt is not None and prev >= 0:
            end = poses[k] if inserted[k] and params.recompensate else _predict(k, prev, t, poses, odometry, imu_yaw)[0]
            out_scans[k] = _compensated(k, prev, t, scans_xy[k], poses[prev], end, point_dt)
        if not inserted[k]:
            continue
        if k in starts:
            builder.restart()
        _insert(builder, k, poses[k], out_scans[k], params, 0 if floors is None else int(floors[k]))
        prev = k
    builder.finish_all()
    return LocalResult(poses, np.asarray(arrays["scores"], float), builder.submaps, int(arrays["searches"]),
                       inserted, breaks, np.asarray(arrays["break_sigma"], float).reshape(-1, 3), out_scans)


def _compensated(k: int, prev: int, t: np.ndarray, scan: np.ndarray, start: np.ndarray, end: np.ndarray,
                 point_dt: list[np.ndarray] | None) -> np.ndarray:
    """Scan k motion-compensated by the steady motion from pose ``start`` (of scan ``prev``) to
    ``end``, the predicted or the matched pose (unchanged without point delays)."""
    if point_dt is None or prev < 0 or not len(scan) or t[k] <= t[prev]:
        return scan
    return deskew(scan, point_dt[k], relative(start, end) / (t[k] - t[prev]))


def _insert(builder: SubmapBuilder, k: int, pose: np.ndarray, scan: np.ndarray, params: LocalParams,
            floor: int, filtered: np.ndarray | None = None) -> None:
    """Insert scan k at its pose (``filtered``: the scan's voxel filter by ``params.voxel`` when
    already made)."""
    pts = voxel_filter(scan, params.voxel) if filtered is None else filtered
    builder.insert(k, pose, transform_points(pose, pts), floor)


def run_local_slam(
    t: np.ndarray,
    scans_xy: list[np.ndarray],
    params: LocalParams,
    submap_params: SubmapParams,
    odometry: np.ndarray | None = None,
    imu_yaw: np.ndarray | None = None,
    progress: Callable[[int, int], None] | None = None,
    point_dt: list[np.ndarray] | None = None,
    floors: np.ndarray | None = None,
    commanded: bool = False,
) -> LocalResult:
    """Poses (N, 3) of sensor-frame scans by scan-to-submap matching; empty scans are carried;
    ``floors`` (N,) the floor of every scan (None: all on one): a scan on a new floor starts that
    floor's submaps at its predicted pose.

    ``commanded``: the odometry integrates the motion the robot was told to make, not what its
    wheels measured (see :func:`_prior_sigma` and :func:`_predict`).

    With ``point_dt`` (each point's delay after its scan's time, s) every scan is first motion
    compensated: a point measured τ later is moved by τ times the predicted motion per second, so
    a slow LiDAR that turns with the robot (2 Hz: 15° of turn within one revolution) is matched as
    the shape it saw, not smeared along the turn."""
    n = len(scans_xy)
    poses = np.zeros((n, 3))
    scores = np.zeros(n)
    inserted = np.zeros(n, bool)
    builder = SubmapBuilder(submap_params.resolution, submap_params.scans, unknown=params.unknown)
    win = int(np.ceil(params.search_linear_window / submap_params.resolution))
    depth = max(int(np.ceil(np.log2(2 * win + 1))) - 1, 0)
    ang = np.radians(params.search_angular_window_deg)
    searches = 0
    breaks: list[int] = []
    sigmas: list[np.ndarray] = []
    prev = -1  # index of the last scan with a pose from matching
    out_scans = list(scans_xy)
    recompensate = params.recompensate and point_dt is not None
    same_voxels = params.voxel == params.match_voxel and not recompensate  # insert the matched points
    for k in range(n):
        scan = scans_xy[k]
        guesses = _predict(k, prev, t, poses, odometry, imu_yaw, commanded)
        scan = out_scans[k] = _compensated(k, prev, t, scan, poses[prev], guesses[0], point_dt)
        floor = 0 if floors is None else int(floors[k])
        if len(scan) == 0:
            poses[k] = guesses[0]
            continue
        if builder.active and builder.active[-1].floor != floor:
            builder.finish_all()  # a new floor: its own submaps from here
        sub = builder.matching()
        pts = voxel_filter(scan, params.match_voxel)
        sigma = _prior_sigma(k, prev, odometry, imu_yaw, params, commanded) if prev >= 0 else None
        if sub is None:
            pose, score = guesses[0], 1.0
        else:
            levels = sub.matching_levels(params.levels, params.smoothing, params.refresh_every)
            pose, score = guesses[0], -1.0
            for i, guess in enumerate(guesses):
                cand, _ = refine(levels, pts, guess, guess, params.translation_weight, params.rotation_weight,
                                 params.iterations, coarse_iterations=params.coarse_iterations)
                cand_score = sub.grid.score(transform_points(cand, pts))
                # the constant-velocity guess against the odometry's must score clearly better
                if cand_score > score + (params.guess_margin if i else 0.0):
                    pose, score = cand, cand_score
            lin, yaw_win = _search_window(sigma, params)
            if score < params.fallback_score or yaw_win > np.radians(params.search_turn_deg):
                searches += 1
                found = search(Pyramid.build(sub.grid, depth), pts, pose, max(lin, params.search_linear_window),
                               max(yaw_win, ang), 0.0)
                if found is not None:
                    p2, _ = refine(levels[-1:], pts, found[0], found[0], params.translation_weight,
                                   params.rotation_weight)
                    s2 = sub.grid.score(transform_points(p2, pts))
                    if s2 > score + params.fallback_margin:
                        pose, score = p2, s2
            if recompensate:  # the shape the matched motion saw
                pts = voxel_filter(_compensated(k, prev, t, scans_xy[k], poses[prev], pose, point_dt),
                                   params.match_voxel)
                pose, _ = refine(levels, pts, pose, pose, params.translation_weight, params.rotation_weight,
                                 params.iterations, coarse_iterations=params.coarse_iterations)
                score = sub.grid.score(transform_points(pose, pts))
        slip = _slip(k, prev, breaks[-1] if breaks else 0, pose, score, scores, poses, odometry, imu_yaw, sigma,
                     params) if sub is not None else None
        if slip is not None:  # the better fit is kept; loop closure decides between the two
            breaks.append(k)
            sigmas.append(slip)
            builder.restart()
        if recompensate:
            scan = out_scans[k] = _compensated(k, prev, t, scans_xy[k], poses[prev], pose, point_dt)
        poses[k], scores[k] = pose, score
        prev = k
        _insert(builder, k, pose, scan, params, floor, pts if same_voxels else None)
        inserted[k] = True
        if progress is not None and k % 100 == 0:
            progress(k, n)
    builder.finish_all()
    return LocalResult(poses, scores, builder.submaps, searches, inserted, breaks, np.array(sigmas).reshape(-1, 3), out_scans)


def deskew(points: np.ndarray, dt: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """Sensor-frame points measured ``dt`` s after the scan's time, moved into the frame of that
    time under a steady motion ``rate`` (dx, dy, dyaw per second in the sensor frame)."""
    step = np.asarray(dt, float)[:, None] * np.asarray(rate, float)[None, :]
    c, s = np.cos(step[:, 2]), np.sin(step[:, 2])
    x, y = points[:, 0], points[:, 1]
    return np.column_stack([step[:, 0] + c * x - s * y, step[:, 1] + s * x + c * y])


def _prior_sigma(k: int, prev: int, odometry: np.ndarray | None, imu_yaw: np.ndarray | None,
                 params: LocalParams, commanded: bool = False) -> tuple[float, float] | None:
    """Standard deviation (m, rad) of the odometry's motion (or the IMU's turn: m = 0) from scan
    ``prev`` to scan k; None without either. Commanded motion is as good as the robot's response
    to its commands (``command_sigma_*``: the BLE robot's turns come out 0.7-1.9 times the
    commanded turn), measured motion as its wheels (``prior_sigma_*``)."""
    if odometry is not None:
        return step_sigma(relative(odometry[prev], odometry[k]), params, commanded)
    if imu_yaw is not None:
        turn = wrap_angle(imu_yaw[k] - imu_yaw[prev])
        return 0.0, np.radians(params.prior_sigma_yaw_deg) + params.prior_sigma_turn * abs(turn)
    return None


def step_sigma(step: np.ndarray, params, commanded: bool = False) -> tuple[float, float]:
    """Standard deviation (m, rad) of an odometry step (x, y, yaw) under the noise model of
    ``params`` (any parameters with ``prior_sigma_*`` and ``command_sigma_*``, as
    :class:`LocalParams`): ``prior_sigma_xy`` plus a fraction of the step, ``prior_sigma_yaw_deg``
    plus a fraction of the turn; the fractions of commanded motion when ``commanded``."""
    per_step, per_turn = ((params.command_sigma_step, params.command_sigma_turn) if commanded
                          else (params.prior_sigma_step, params.prior_sigma_turn))
    return (params.prior_sigma_xy + per_step * np.hypot(step[0], step[1]),
            np.radians(params.prior_sigma_yaw_deg) + per_turn * abs(wrap_angle(step[2])))


def _search_window(sigma: tuple[float, float] | None, params: LocalParams) -> tuple[float, float]:
    """Half-sizes (m, rad) of the correlative search covering ``search_sigmas`` standard deviations
    of the prior's motion of standard deviation ``sigma`` (see :func:`_prior_sigma`; (0, 0) without one)."""
    if sigma is None:
        return 0.0, 0.0
    return min(params.search_sigmas * sigma[0], 2.0), min(params.search_sigmas * sigma[1], np.pi)


def _slip(k: int, prev: int, start: int, pose: np.ndarray, score: float, scores: np.ndarray, poses: np.ndarray,
          odometry: np.ndarray | None, imu_yaw: np.ndarray | None, sigma: tuple[float, float] | None,
          params: LocalParams) -> np.ndarray | None:
    """The standard deviation (m, m, rad) of the link to a new segment when scan k's match slipped
    (disagrees with odometry / IMU beyond their noise, ``sigma`` = :func:`_prior_sigma`, or its score
    collapsed), else None."""
    if params.slip_sigmas <= 0 or prev < 0:
        return None
    recent = scores[max(prev - params.slip_window + 1, start) : prev + 1]  # this segment's
    recent = recent[recent > 0]
    # a scan in unseen space scores about ``unknown``; below it (and well below the recent scores)
    # its points lie where the submap saw free space: the match contradicts the map
    enough = len(recent) >= params.slip_window // 2
    typical = float(np.median(recent)) if enough else 0.0
    collapsed = enough and score < min(typical - params.slip_score_drop, params.unknown - params.slip_score_drop / 3)
    off_xy = off_yaw = 0.0
    if odometry is not None:
        err = relative(relative(odometry[prev], odometry[k]), relative(poses[prev], pose))
        off_xy = np.hypot(err[0], err[1]) / sigma[0]
        off_yaw = abs(wrap_angle(err[2])) / sigma[1]
    elif imu_yaw is not None:
        off_yaw = abs(wrap_angle(pose[2] - poses[prev][2] - wrap_angle(imu_yaw[k] - imu_yaw[prev]))) / sigma[1]
    # a prior that disagrees with a match as good as the recent ones has itself slipped (wheel
    # odometry stalls, then jumps): only a disagreement with a weaker match is the front end's
    weaker = enough and score < typical - params.slip_score_drop / 3
    if not collapsed and not (weaker and max(off_xy, off_yaw) > params.slip_sigmas):
        return None
    # the link is as uncertain as the disagreement (at least the prior's noise, a few times over)
    worst = max(off_xy, off_yaw, params.slip_sigmas)
    return np.array([params.prior_sigma_xy, params.prior_sigma_xy, np.radians(params.prior_sigma_yaw_deg)]) * worst


def _predict(k: int, prev: int, t: np.ndarray, poses: np.ndarray, odometry: np.ndarray | None,
             imu_yaw: np.ndarray | None, commanded: bool = False) -> list[np.ndarray]:
    """Initial guesses of scan k from the last matched scan ``prev``: from odometry when given,
    and from constant velocity (kept as a second guess only when it differs from the first, which
    catches odometry that stalls and then jumps). Commanded odometry does not stall (it is what
    the robot was told, at the time it was told), so it is the only guess: a robot driven by short
    turn commands between 2 Hz scans is rarely still turning at the rate of the last interval."""
    if prev < 0:
        return [np.zeros(3)]
    guesses = []
    if odometry is not None:
        guesses.append(compose(poses[prev], relative(odometry[prev], odometry[k])))
    cv = poses[prev].copy()
    before = prev - 1
    if before >= 0 and t[prev] > t[before]:
        v = relative(poses[before], poses[prev]) * min((t[k] - t[prev]) / (t[prev] - t[before]), 3.0)
        v[2] = wrap_angle(v[2])
        cv = compose(poses[prev], v)
    if imu_yaw is not None:
        for g in guesses + [cv]:
            g[2] = wrap_angle(poses[prev][2] + wrap_angle(imu_yaw[k] - imu_yaw[prev]))
    if commanded and guesses:
        return guesses
    if not guesses or np.hypot(*(cv[:2] - guesses[0][:2])) > 0.05 or abs(wrap_angle(cv[2] - guesses[0][2])) > 0.035:
        guesses.append(cv)
    return guesses

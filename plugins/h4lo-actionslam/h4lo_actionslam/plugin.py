"""Poses plugins ``zupt`` (foot-IMU dead reckoning) and ``actionslam`` (action-landmark FastSLAM)."""

from __future__ import annotations

import json
from dataclasses import dataclass, fields

import numpy as np

from h4lo.errors import H4loError
from h4lo.params import param
from h4lo.geometry import Trajectory, format_tum, wrap_angle
from h4lo.stage import API_VERSION, StageResult
from h4lo.session import Session
from h4lo.tables import format_csv_table

from .actions import ACTION_TYPES, ActionParams, recognise
from .ins import run_ins
from .rbpf import FilterParams, ParticleFilter
from .steps import Steps, extract_steps
from .units import check_acc, check_gyro
from .zupt import runs, zero_velocity


@dataclass
class ZuptParams:
    """Parameters of the ``zupt`` plugin (and the dead-reckoning part of ``actionslam``)."""

    stream: str = "foot_imu"
    detector: str = param("shoe", "shoe (GLRT) or ared")
    window: int = param(5, "detector window, samples")
    shoe_threshold: float = param(5e4, "SHOE GLRT threshold γ (statistic in units of the noise variances)")
    ared_threshold: float = param(0.1, "ARED threshold on the mean |ω|² ((rad/s)²)")
    adaptive: bool = param(True, "threshold follows the gait (see docs)")
    adapt_span_s: float = param(1.5, "... over this window, s")
    adapt_fraction: float = param(0.2, "... this far (log scale) from the local stance to swing level")
    sigma_a: float = param(0.01, "detector accelerometer noise, m/s²")
    sigma_g_deg: float = param(0.1, "detector gyroscope noise, deg/s")
    sigma_acc: float = param(0.5, "filter accelerometer noise, m/s²")
    sigma_gyro_deg: float = param(0.5, "filter gyroscope noise, deg/s")
    sigma_zupt: float = param(0.01, "zero-velocity pseudo-measurement noise, m/s")
    max_gap_s: float = param(0.1, "a longer gap between IMU samples is an error")
    x0: float = param(0.0, "pose of the first stance in the output frame (m, m, deg)")
    y0: float = 0.0
    yaw0_deg: float = 0.0
    start_floor: int = param(0, "floor index of the start")
    floor_height: float = param(3.0, "m, height of one floor (floors follow from stair landmarks)")

    def __post_init__(self):
        if self.detector not in ("shoe", "ared"):
            raise ValueError(f"expected detector 'shoe' or 'ared', got {self.detector!r}")
        if self.window < 1:
            raise ValueError(f"expected window >= 1 sample, got {self.window}")
        if not 0 < self.adapt_fraction < 1:
            raise ValueError(f"expected 0 < adapt_fraction < 1, got {self.adapt_fraction!r}")
        for name in ("shoe_threshold", "ared_threshold", "adapt_span_s", "sigma_a", "sigma_g_deg", "sigma_acc",
                     "sigma_gyro_deg", "sigma_zupt", "max_gap_s", "floor_height"):
            if not getattr(self, name) > 0:
                raise ValueError(f"expected {name} > 0, got {getattr(self, name)!r}")


@dataclass
class ActionSlamParams(ZuptParams):
    """Parameters of ``actionslam``: dead reckoning, action recognition and the particle filter."""

    still_min_s: float = ActionParams.still_min_s
    sit_angle_deg: float = ActionParams.sit_angle_deg
    sit_min_s: float = ActionParams.sit_min_s
    stair_window_s: float = ActionParams.stair_window_s
    stair_var_m2: float = ActionParams.stair_var_m2
    stair_min_s: float = ActionParams.stair_min_s
    stair_end_tol_m: float = ActionParams.stair_end_tol_m
    stair_min_rise_m: float = ActionParams.stair_min_rise_m
    stair_max_step_m: float = ActionParams.stair_max_step_m
    thigh_stream: str = param("thigh_imu", "optional thigh accelerometer (t ax ay az) for sitting")
    particles: int = FilterParams.particles
    min_particles: int = FilterParams.min_particles
    heading_sigma0_deg: float = FilterParams.heading_sigma0_deg
    heading_k_deg: float = FilterParams.heading_k_deg
    pos_sigma0: float = FilterParams.pos_sigma0
    pos_k: float = FilterParams.pos_k
    z_sigma0: float = FilterParams.z_sigma0
    z_k: float = FilterParams.z_k
    obs_sigma: float = FilterParams.obs_sigma
    landmark_sigma0: float = FilterParams.landmark_sigma0
    new_landmark_p0: float = FilterParams.new_landmark_p0
    z_gate: float = FilterParams.z_gate
    merge_gate: float = FilterParams.merge_gate
    merge_max_axis: float = FilterParams.merge_max_axis
    neff_ratio: float = FilterParams.neff_ratio
    kld_epsilon: float = FilterParams.kld_epsilon
    kld_delta: float = FilterParams.kld_delta
    bin_xy: float = FilterParams.bin_xy
    bin_heading_deg: float = FilterParams.bin_heading_deg
    output: str = FilterParams.output
    seed: int = FilterParams.seed

    def __post_init__(self):
        super().__post_init__()
        if self.output not in ("best", "mean"):
            raise ValueError(f"expected output 'best' or 'mean', got {self.output!r}")
        if not 1 <= self.min_particles <= self.particles:
            raise ValueError(f"expected 1 <= min_particles <= particles, got {self.min_particles}, {self.particles}")
        if not (0 < self.kld_epsilon < 1 and 0 < self.kld_delta < 1):
            raise ValueError("expected 0 < kld_epsilon < 1 and 0 < kld_delta < 1")
        if not 0 < self.neff_ratio <= 1:
            raise ValueError(f"expected 0 < neff_ratio <= 1, got {self.neff_ratio}")
        for name in ("still_min_s", "sit_min_s", "stair_window_s", "stair_var_m2", "stair_min_s", "stair_min_rise_m", "stair_max_step_m",
                     "obs_sigma", "landmark_sigma0", "new_landmark_p0", "z_gate", "merge_gate",
                     "merge_max_axis", "bin_xy", "bin_heading_deg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"expected {name} > 0, got {getattr(self, name)!r}")

    def sub(self, cls):
        """The fields of ``cls`` (ActionParams or FilterParams) taken from these parameters."""
        return cls(**{f.name: getattr(self, f.name) for f in fields(cls)})


# -- shared pieces -------------------------------------------------------------------------------
def read_imu(session: Session, params: ZuptParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """The foot IMU as (t, acc, gyro), checked for units, gaps and repeated samples."""
    where = f"{session.path / session.streams().get(params.stream, {}).get('file', params.stream)}"
    table = session.read_table(params.stream)
    missing = [c for c in ("ax", "ay", "az", "gx", "gy", "gz") if c not in table]
    if missing:
        raise H4loError(f"{where}: missing column(s) {', '.join(missing)}; expected t ax ay az gx gy gz")
    t = table["t"]
    acc = np.column_stack([table["ax"], table["ay"], table["az"]])
    gyro = np.column_stack([table["gx"], table["gy"], table["gz"]])
    finite = np.all(np.isfinite(acc), axis=1) & np.all(np.isfinite(gyro), axis=1)
    if not finite.all():
        raise H4loError(f"{where}:{int(np.argmax(~finite)) + 2}: IMU sample is empty or not finite")
    if len(t) < 50:
        raise H4loError(f"{where}: only {len(t)} IMU samples; expected a walk of at least a few seconds")
    check_acc(acc, "m/s2", where)
    check_gyro(gyro, acc, "rad/s", where)
    keep = np.concatenate([[True], np.diff(t) > 0])
    t, acc, gyro = t[keep], acc[keep], gyro[keep]
    dt = np.diff(t)
    if np.any(dt > params.max_gap_s):
        i = int(np.argmax(dt > params.max_gap_s))
        raise H4loError(f"{where}: gap of {dt[i]:.3f} s in the IMU stream after t = {t[i]!r}; the INS "
                        f"cannot bridge more than max_gap_s = {params.max_gap_s} s")
    return t, acc, gyro, {"repeated_samples_dropped": int((~keep).sum())}


def dead_reckoning(session: Session, params: ZuptParams) -> tuple[Steps, dict]:
    """Zero-velocity detection, the ZUPT-aided INS and the step sequence of the session."""
    t, acc, gyro, info = read_imu(session, params)
    rate = 1.0 / float(np.median(np.diff(t)))
    threshold = params.shoe_threshold if params.detector == "shoe" else params.ared_threshold
    zv = zero_velocity(acc, gyro, rate, params.detector, params.window, threshold, params.adaptive,
                       params.sigma_a, np.radians(params.sigma_g_deg), adapt_span_s=params.adapt_span_s,
                       adapt_fraction=params.adapt_fraction)
    starts, ends = runs(zv)
    if len(starts) == 0:
        raise H4loError(f"{session.path}: stream {params.stream!r} never stands still; expected a foot "
                        "IMU that rests between steps")
    a = int(starts[0])  # the INS starts at the first stance: its roll and pitch come from gravity there
    ins = run_ins(t[a:], acc[a:], gyro[a:], zv[a:], sigma_acc=params.sigma_acc,
                  sigma_gyro=np.radians(params.sigma_gyro_deg), sigma_zupt=params.sigma_zupt,
                  init_samples=int(min(20, ends[0] - a)))
    steps = extract_steps(ins)
    if len(steps) < 2:
        raise H4loError(f"{session.path}: stream {params.stream!r} has {len(steps)} stance phase(s); "
                        "expected a walk (is the IMU on the foot?)")
    info.update(rate_hz=round(rate, 3), zero_velocity_fraction=round(float(zv.mean()), 4))
    return steps, info


def to_output_frame(params: ZuptParams, xyz: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotate/translate positions (relative to the first stance) and yaws into the output frame."""
    a = np.radians(params.yaw0_deg)
    c, s = np.cos(a), np.sin(a)
    rel = xyz - xyz[0]
    out = np.column_stack([params.x0 + c * rel[:, 0] - s * rel[:, 1],
                           params.y0 + s * rel[:, 0] + c * rel[:, 1], rel[:, 2]])
    return out, wrap_angle(yaw + a)


def floors_from_stairs(labels: np.ndarray, z: np.ndarray, start_floor: int, floor_height: float) -> np.ndarray:
    """Floor of each step: changes only at stair landmarks, by the height gained since the start."""
    at_stairs = np.isin(labels.astype(str), ["stair_low", "stair_high"])
    level = np.round((z - z[0]) / floor_height).astype(int) + start_floor
    idx = np.where(at_stairs, np.arange(len(z)), 0)
    idx = np.maximum.accumulate(idx)
    return np.where(at_stairs[idx], level[idx], start_floor)


def steps_csv(t, xyz, yaw, floors, labels) -> str:
    return format_csv_table({"t": t, "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "yaw": yaw,
                             "floor": floors.astype(np.int64), "action": np.asarray(labels, str)})


def trajectory_tum(t, xyz, yaw) -> str:
    return format_tum(Trajectory(t, np.column_stack([xyz[:, :2], yaw]), xyz[:, 2]))


class Zupt:
    """Dead reckoning of a foot-mounted IMU with zero-velocity updates (one pose per step)."""

    name = "zupt"
    needs = ("foot_imu",)
    priority = 10
    api_version = API_VERSION
    Params = ZuptParams

    def run(self, session: Session, params: ZuptParams, progress) -> StageResult:
        """trajectory.tum, steps.csv and zupt.tum (the same path) from the session's foot IMU."""
        progress(0, 2)
        steps, info = dead_reckoning(session, params)
        progress(1, 2)
        xyz, yaw = to_output_frame(params, steps.position, steps.heading)
        labels = np.full(len(steps), "", dtype=object)
        floors = np.full(len(steps), params.start_floor)
        tum = trajectory_tum(steps.t, xyz, yaw)
        progress(2, 2)
        return StageResult(
            files={"trajectory.tum": tum, "zupt.tum": tum, "steps.csv": steps_csv(steps.t, xyz, yaw, floors, labels)},
            summary={"steps": len(steps), "distance_m": round(float(steps.length.sum()), 3), **info})


class ActionSlam:
    """ActionSLAM: ZUPT steps, recognised actions as landmarks of a Rao-Blackwellised particle filter."""

    name = "actionslam"
    needs = ("foot_imu",)
    priority = 20
    api_version = API_VERSION
    Params = ActionSlamParams

    def run(self, session: Session, params: ActionSlamParams, progress) -> StageResult:
        """trajectory.tum, landmarks.json, steps.csv and the plain ZUPT path zupt.tum."""
        steps, info = dead_reckoning(session, params)
        total = len(steps) + 1
        progress(1, total)
        labels = recognise(steps, params.sub(ActionParams), thigh_inclination(session, params, steps))
        result = ParticleFilter(params.sub(FilterParams)).run(steps, labels, lambda d, _: progress(1 + d, total))
        zupt_xyz, zupt_yaw = to_output_frame(params, steps.position, steps.heading)
        start = result.poses[0, :3]
        xyz, yaw = to_output_frame(params, result.poses[:, :3] - start, result.poses[:, 3])
        floors = floors_from_stairs(labels, xyz[:, 2], params.start_floor, params.floor_height)
        landmarks = []
        if result.landmarks:
            lm_xyz = np.array([[lm["x"], lm["y"], lm["z"]] for lm in result.landmarks]) - start
            lm_xyz, lm_alpha = to_output_frame(params, np.vstack([np.zeros(3), lm_xyz]),
                                               np.array([0.0] + [lm["alpha"] for lm in result.landmarks]))
            for lm, p, alpha in zip(result.landmarks, lm_xyz[1:], lm_alpha[1:]):
                floor = params.start_floor + int(np.round(p[2] / params.floor_height))
                landmarks.append({"id": lm["id"], "type": lm["type"], "x": float(p[0]), "y": float(p[1]),
                                  "z": float(p[2]), "floor": floor, "a": lm["a"], "b": lm["b"],
                                  "alpha": float(alpha), "n_obs": lm["n_obs"]})
        counts = {a: int(np.sum(labels == a)) for a in ACTION_TYPES}
        return StageResult(
            files={"trajectory.tum": trajectory_tum(steps.t, xyz, yaw),
                   "zupt.tum": trajectory_tum(steps.t, zupt_xyz, zupt_yaw),
                   "landmarks.json": json.dumps({"landmarks": landmarks}, indent=1),
                   "steps.csv": steps_csv(steps.t, xyz, yaw, floors, labels)},
            summary={"steps": len(steps), "distance_m": round(float(steps.length.sum()), 3),
                     "actions": counts, "landmarks": len(landmarks), "resamples": result.resamples,
                     "particles_final": int(result.n_particles[-1]), "floors": sorted(set(floors.tolist())),
                     **info})


def thigh_inclination(session: Session, params: ActionSlamParams, steps: Steps) -> np.ndarray | None:
    """Mean thigh angle from vertical (deg) during each stance, when the session has a thigh sensor."""
    if not session.has_stream(params.thigh_stream):
        return None
    table = session.read_table(params.thigh_stream)
    if not all(c in table for c in ("ax", "ay", "az")):
        raise H4loError(f"{session.path}: stream {params.thigh_stream!r} needs columns t ax ay az")
    acc = np.column_stack([table["ax"], table["ay"], table["az"]])
    angle = np.degrees(np.arccos(np.clip(acc[:, 2] / np.maximum(np.linalg.norm(acc, axis=1), 1e-9), -1, 1)))
    t0 = steps.t - steps.stance
    lo = np.searchsorted(table["t"], t0)
    hi = np.searchsorted(table["t"], steps.t, side="right")
    c = np.concatenate([[0.0], np.cumsum(angle)])
    n = hi - lo
    return np.where(n > 0, (c[hi] - c[lo]) / np.maximum(n, 1), 0.0)

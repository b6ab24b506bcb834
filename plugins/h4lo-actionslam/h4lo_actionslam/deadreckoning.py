"""Foot-IMU dead reckoning from arrays: stance and rest detection, the INS from the first stance, steps."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.errors import H4loError

from .ins import InsParams, InsResult, run_ins
from .steps import Steps, extract_steps
from .zupt import Detection, DetectorParams, detect, runs


@dataclass
class Track:
    """Dead reckoning of one recording; ``ins`` starts at sample ``start`` (the first stance)."""

    ins: InsResult
    steps: Steps
    zv: np.ndarray        # (N,) zero-velocity flags of the whole recording
    stance: np.ndarray    # (N,) stance phases
    rest: np.ndarray      # (N,) samples at rest (ZARU)
    start: int
    info: dict


def dead_reckon(t: np.ndarray, acc: np.ndarray, gyro: np.ndarray, detector: DetectorParams = DetectorParams(),
                ins: InsParams = InsParams(), where: str = "IMU", found: Detection | None = None) -> Track:
    """Detect stances and rest (unless ``found`` holds them already), run the INS from the first
    stance and cut it into steps."""
    rate = 1.0 / float(np.median(np.diff(t)))
    found = detect(acc, gyro, rate, detector) if found is None else found
    zv, stance, rest = found.zv, found.stance, found.rest
    starts, ends = runs(zv)
    if len(starts) == 0:
        raise H4loError(f"{where}: the IMU never stands still; expected a foot IMU that rests between steps")
    a = int(starts[0])  # the INS starts at the first zero velocity: roll and pitch come from gravity there
    init = int(min(ends[0] - a, round(rate)))
    result = run_ins(t[a:], acc[a:], gyro[a:], zv[a:], stance[a:], rest[a:], found.gyro_noise, ins, init_samples=init)
    steps = extract_steps(result)
    if len(steps) < 2:
        raise H4loError(f"{where}: {len(steps)} stance phase(s); expected a walk (is the IMU on the foot?)")
    info = {"rate_hz": round(rate, 3), "zero_velocity_fraction": round(float(zv.mean()), 4),
            "rest_fraction": round(float(rest.mean()), 4), "gyro_noise_deg_s": round(float(np.degrees(found.gyro_noise)), 4),
            "hde_updates": result.hde_updates}
    return Track(result, steps, zv, stance, rest, a, info)

"""Steps from a ZUPT-aided INS: one step per stance phase, measured between consecutive stances."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.geometry import wrap_angle

from .ins import InsResult
from .zupt import runs


@dataclass
class Steps:
    """The step sequence (one row per stance phase; row 0 is the first stance, with zero motion).

    ``position`` is the INS position at the last zero-velocity sample of each stance; the motion
    fields of row i describe the swing from stance i-1 to stance i.
    """

    t: np.ndarray            # (S,) time of the stance end, s
    start: np.ndarray        # (S,) sample index of the stance start
    end: np.ndarray          # (S,) sample index of the stance end (exclusive)
    position: np.ndarray     # (S, 3) INS position at the stance, m
    length: np.ndarray       # (S,) horizontal step length, m
    heading: np.ndarray      # (S,) direction of the horizontal displacement, rad (INS frame)
    dheading: np.ndarray     # (S,) heading change from the previous step, rad
    dz: np.ndarray           # (S,) height change, m
    stance: np.ndarray       # (S,) stance duration, s
    interval: np.ndarray     # (S,) time since the previous stance ended, s

    def __len__(self) -> int:
        return len(self.t)


def extract_steps(ins: InsResult) -> Steps:
    """Cut the INS output into steps at its stance phases; a step's pose is that of the last
    zero-velocity sample of its stance (the foot at rest), or of the stance's end if it has none."""
    starts, ends = runs(ins.stance)
    if len(starts) == 0:
        empty = np.zeros(0)
        return Steps(empty, starts, ends, np.zeros((0, 3)), empty, empty, empty, empty, empty, empty)
    still = np.where(ins.zv & ins.stance, np.arange(len(ins.t)), -1)
    last = np.maximum.reduceat(still, starts)  # the last ZUPT sample of each stance, -1 if none
    last = np.where(last >= starts, last, ends - 1)
    pos = ins.position[last]
    t_end = ins.t[last]
    d = np.diff(pos, axis=0, prepend=pos[:1])
    length = np.hypot(d[:, 0], d[:, 1])
    heading = np.arctan2(d[:, 1], d[:, 0])
    # a standing foot keeps the previous heading
    moving = length > 0.05
    idx = np.where(moving, np.arange(len(heading)), 0)
    idx = np.maximum.accumulate(idx)
    heading = np.where(moving[idx], heading[idx], ins.yaw[last])
    dheading = wrap_angle(np.diff(heading, prepend=heading[:1]))
    stance = ins.t[last] - ins.t[starts]
    interval = np.diff(t_end, prepend=t_end[0]) - stance
    interval[0] = 0.0
    return Steps(t=t_end, start=starts, end=ends, position=pos, length=length, heading=heading,
                 dheading=dheading, dz=d[:, 2], stance=stance, interval=np.maximum(interval, 0.0))

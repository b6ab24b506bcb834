"""Floors of a multi-floor walk, shared by the poses plugins: the floor changes found in the
helmet's IMU (:mod:`h4lo.floors.vertical`, :mod:`h4lo.floors.detect`), the floor and height of
every pose, and the files that carry them to the stages after (:mod:`h4lo.floors.files`).

A poses plugin calls :func:`session_floors` (IMU + the manifest's floors -> a :class:`FloorTrack`),
cuts its scans by ``track.floor_at(t)`` (one map and pose graph per floor), writes
``track.z_at(t)`` as the poses' z and adds :func:`floor_files` to its result.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from h4lo.floors.detect import Climb, FloorTrack, Transition, assign_floors, climbs
from h4lo.floors.vertical import VerticalMotion, vertical_motion, vertical_specific_force
from h4lo.params import Params, param

__all__ = ["Climb", "FloorParams", "FloorTrack", "Transition", "VerticalMotion", "detect_floors",
           "floor_tracker", "session_floor_tracker", "session_floors"]


@dataclass
class FloorParams(Params):
    """How floor changes are found (``poses.floors.<name>``)."""

    detect: bool = param(True, "find floor changes in the IMU (false: the whole walk on start_floor)")
    start_floor: int = param(0, "index of the floor the walk starts on")
    min_storey: float = param(2.5, "the lowest storey a building has (m, floor to floor): the storey height "
                                   "is learnt from the walk's climbs, but never below this", gt=0)
    climb_speed: float = param(0.1, "vertical speed (m/s, 2-s mean) above which the walk climbs", gt=0)


def detect_floors(imu: dict, params: FloorParams, known: dict[int, float] | None = None,
                  where: str = "imu", verdicts: dict[float, bool] | None = None) -> tuple[FloorTrack, list[Climb]]:
    """The floor track of a walk from its IMU table (``t ax ay az`` [+ ``qw qx qy qz``]) and the
    floors known before (index -> height), with the climbs it was cut from (``verdicts``: see
    :func:`h4lo.floors.detect.assign_floors`)."""
    track_of, found = floor_tracker(imu, params, known, where)
    return track_of(verdicts), found


def floor_tracker(imu: dict, params: FloorParams, known: dict[int, float] | None = None,
                  where: str = "imu") -> tuple[Callable[[dict[float, bool] | None], FloorTrack], list[Climb]]:
    """The walk's climbs, found once in its IMU table, and the floor track they give for any
    ``verdicts`` (see :func:`detect_floors`)."""
    known = dict(known or {})
    if len(imu.get("t", ())):  # rows the format allows without the accelerometer are left out
        ok = np.all([np.isfinite(np.asarray(imu[k], float)) for k in ("ax", "ay", "az")], axis=0)
        imu = {k: np.asarray(v)[ok] for k, v in imu.items()}
    if not params.detect or len(imu.get("t", ())) < 2:
        return (lambda verdicts=None: FloorTrack(params.start_floor,
                                                 {params.start_floor: known.get(params.start_floor, 0.0), **known})), []
    motion = vertical_motion(imu["t"], vertical_specific_force(imu, where), climb_speed=params.climb_speed)
    found = climbs(motion, min_rise=0.35 * params.min_storey)
    return (lambda verdicts=None: assign_floors(found, params.start_floor, known, params.min_storey, motion,
                                                verdicts)), found


def session_floor_tracker(session, params: FloorParams) -> Callable[[dict[float, bool] | None], FloorTrack]:
    """The floor track of a session for any verdicts (the ambiguous climbs decided otherwise, see
    :func:`h4lo.slam.climbs.lidar_verdicts`): its ``imu`` stream (none: one floor), read and cut
    into climbs once, against the heights of the manifest's ``[[floors]]``."""
    known = {int(f.get("index", i)): float(f.get("height", 0.0)) for i, f in enumerate(session.floors())}
    imu = session.read_table("imu") if session.has_stream("imu") else {}
    return floor_tracker(imu, params, known, str(session.stream_path("imu")) if imu else "imu")[0]


def session_floors(session, params: FloorParams, verdicts: dict[float, bool] | None = None) -> FloorTrack:
    """The floor track of a session (see :func:`session_floor_tracker`)."""
    return session_floor_tracker(session, params)(verdicts)

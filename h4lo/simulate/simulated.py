"""``simulate_walk``: a building, a walk through it with ground truth, and every sensor's output."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from h4lo.errors import H4loError
from h4lo.geometry import Trajectory, wrap_angle
from h4lo.session import Scans
from h4lo.simulate.building import MAX_FLOORS, Building, make_building, raycast
from h4lo.simulate.sensors import (
    LIDAR_MAX_RANGE,
    RadioModel,
    make_radio,
    place_access_points,
    simulate_imu,
    simulate_lidar,
    simulate_rss,
    simulate_wrist,
)
from h4lo.simulate.walk import WalkTruth, simulate_truth


@dataclass
class SimulatedWalk:
    """A simulated survey walk: the building, the ground truth and the sensor streams (in memory)."""

    seed: int
    floors: int
    minutes: float
    lift: bool
    building: Building
    walk: WalkTruth  # everything about the motion at 100 Hz
    truth: Trajectory  # helmet pose at 100 Hz, z = floor height (continuous on the stairs)
    actions: dict[str, np.ndarray]  # t type x y floor duration
    scans: Scans
    imu: dict[str, np.ndarray]
    rss: dict[str, np.ndarray]  # t ap tag rssi, session clock
    wrist_acc: dict[str, np.ndarray]  # t ax ay az, wearable clock
    access_points: dict[str, dict]  # id -> x y z floor
    wrist_clock_offset_s: float  # t_session = t_wrist + offset
    radio: RadioModel

    def raycast(self, pose: np.ndarray, angles: np.ndarray | None = None, floor: int = 0,
                max_range: float = LIDAR_MAX_RANGE) -> np.ndarray:
        """Noise-free ranges from ``pose`` (x, y, yaw) along sensor ``angles`` (default 360 at 1 deg).

        0 means no wall within ``max_range``, as in ``Scans``.
        """
        pose = np.asarray(pose, dtype=float)
        if angles is None:
            angles = np.radians(np.arange(360.0))
        angles = np.asarray(angles, dtype=float).reshape(-1)
        order = np.argsort(wrap_angle(angles), kind="stable")  # sweep order is the fast case
        origins = np.broadcast_to(pose[:2], (len(angles), 2))
        dist = np.empty(len(angles))
        dist[order], _ = raycast(self.building.segments(floor), origins, pose[2] + angles[order], max_range)
        return np.where(np.isfinite(dist), dist, 0.0)


def validate_arguments(seed: int, floors: int, minutes: float, access_points: int) -> None:
    """Raise H4loError (one line) on an argument the simulator cannot honour."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise H4loError(f"--seed: expected a whole number >= 0, got {seed!r}")
    if isinstance(floors, bool) or floors not in range(1, MAX_FLOORS + 1):
        raise H4loError(f"--floors: expected 1 to {MAX_FLOORS}, got {floors!r}")
    if not isinstance(minutes, (int, float)) or not math.isfinite(minutes) or minutes <= 0:
        raise H4loError(f"--minutes: expected a number of minutes > 0, got {minutes!r}")
    if minutes > 120:
        raise H4loError(f"--minutes: expected at most 120 minutes, got {minutes!r}")
    if not isinstance(access_points, (int, np.integer)) or not 6 <= access_points <= 12:
        raise H4loError(f"--access-points: expected a whole number from 6 to 12, got {access_points!r}")


def _streams(seed: int, floors: int) -> list[np.random.Generator]:
    """The independent random streams of a walk: building, radio, walk, LiDAR, IMU, RSS, wrist."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence([int(seed), int(floors)]).spawn(7)]


def simulate_motion(seed: int = 0, floors: int = 1, minutes: float = 2.0,
                    lift: bool = False) -> tuple[Building, WalkTruth, dict[str, np.ndarray]]:
    """The building, the walk and the helmet IMU of ``simulate_walk`` with the same arguments
    (identical arrays), without the LiDAR and the radio (which take most of the time)."""
    validate_arguments(seed, floors, minutes, 8)
    rngs = _streams(seed, floors)
    building = make_building(rngs[0], floors, lift=lift)
    walk = simulate_truth(building, rngs[2], float(minutes) * 60.0)
    return building, walk, simulate_imu(walk, rngs[4])


def simulate_walk(seed: int = 0, floors: int = 1, minutes: float = 2.0, access_points: int = 8,
                  lift: bool = False) -> SimulatedWalk:
    """Simulate a building (from ``seed`` and ``floors``; with ``lift``, a lift shaft too) and a
    walk of ``minutes`` through it (changing floors by the stairs, or half of the time by the lift).

    The same arguments always give identical output. The building depends only on ``seed`` and
    ``floors`` (and ``lift``, which adds the shaft and nothing else), the access points also on
    ``access_points``, so walks of different lengths share them.
    """
    validate_arguments(seed, floors, minutes, access_points)
    rngs = _streams(seed, floors)
    building = make_building(rngs[0], floors, lift=lift)
    aps = place_access_points(building, np.random.default_rng(
        np.random.SeedSequence([int(seed), int(floors), int(access_points)])), access_points)
    radio = make_radio(building, aps, rngs[1])
    walk = simulate_truth(building, rngs[2], float(minutes) * 60.0)
    truth = Trajectory(t=walk.t, poses=np.column_stack([walk.xy, wrap_angle(walk.yaw)]), z=walk.z)
    wrist, offset = simulate_wrist(walk, rngs[6])
    return SimulatedWalk(
        seed=int(seed), floors=int(floors), minutes=float(minutes), lift=bool(lift and floors > 1),
        building=building, walk=walk,
        truth=truth, actions=walk.actions, scans=simulate_lidar(walk, building, rngs[3]),
        imu=simulate_imu(walk, rngs[4]), rss=simulate_rss(walk, building, aps, radio, rngs[5]),
        wrist_acc=wrist, access_points=aps, wrist_clock_offset_s=offset, radio=radio,
    )

"""The occupancy probabilities of a whole run (one map per floor; their files: ``h4lo.mapfiles``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.geometry import transform_points
from h4lo.mapfiles import OccupancyMap, map_files
from h4lo.slam.grid import ProbabilityGrid



@dataclass
class ProbabilityMap:
    """Occupancy probabilities (rows = +y) with an observed mask; ``origin`` = lower-left corner."""

    resolution: float
    origin: np.ndarray
    probability: np.ndarray
    known: np.ndarray

    def occupancy(self) -> OccupancyMap:
        """The map as its ``map.pgm`` image (occupied / free / unknown)."""
        return OccupancyMap.from_probabilities(self.probability, self.known, self.resolution, self.origin)


def build_map(
    poses: np.ndarray,
    scans_xy: list[np.ndarray],
    resolution: float = 0.05,
    min_distance: float = 0.2,
    min_angle: float = np.radians(5.0),
) -> ProbabilityMap:
    """Insert the scans at their poses (skipping scans that barely moved) into one grid, sized
    once for all of them (in two threads, each filling half the rows)."""
    grid = ProbabilityGrid(resolution, hit=0.55, miss=0.49, p_min=0.12, p_max=0.97, margin=1.0)
    last = None
    chosen = []
    for pose, pts in zip(poses, scans_xy):
        if len(pts) == 0:
            continue
        if last is not None:
            moved = np.hypot(*(pose[:2] - last[:2]))
            turned = abs(np.arctan2(np.sin(pose[2] - last[2]), np.cos(pose[2] - last[2])))
            if moved < min_distance and turned < min_angle:
                continue
        chosen.append((pose, transform_points(pose, pts)))
        last = pose
    grid.insert_all(np.array([pose for pose, _ in chosen]).reshape(-1, 3), [pts for _, pts in chosen])
    prob = 1.0 / (1.0 + np.exp(-grid.logodds))
    return ProbabilityMap(resolution, grid.origin.copy(), prob.astype(np.float32), grid.known.copy())


def floor_map_files(maps: dict[int, ProbabilityMap]) -> dict[str, bytes | str]:
    """The maps of a walk's floors: ``map.pgm``/``map.yaml`` for floor 0, and
    ``map_floor<k>.pgm``/``map_floor<k>.yaml`` for every floor when it visits another one."""
    files = map_files(maps[0].occupancy()) if 0 in maps else {}
    if set(maps) != {0}:
        for floor, prob in sorted(maps.items()):
            files.update(map_files(prob.occupancy(), f"map_floor{floor}"))
    return files

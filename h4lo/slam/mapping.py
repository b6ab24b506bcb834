"""The occupancy map of a whole run (one per floor), and its files in the ROS map_server convention."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.geometry import transform_points
from h4lo.slam.grid import ProbabilityGrid

OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196


@dataclass
class OccupancyMap:
    """Occupancy probabilities (rows = +y) with an observed mask; ``origin`` = lower-left corner."""

    resolution: float
    origin: np.ndarray
    probability: np.ndarray
    known: np.ndarray


def build_map(
    poses: np.ndarray,
    scans_xy: list[np.ndarray],
    resolution: float = 0.05,
    min_distance: float = 0.2,
    min_angle: float = np.radians(5.0),
) -> OccupancyMap:
    """Insert the scans at their poses (skipping scans that barely moved) into one grid."""
    grid = ProbabilityGrid(resolution, hit=0.55, miss=0.49, p_min=0.12, p_max=0.97, margin=1.0)
    last = None
    for pose, pts in zip(poses, scans_xy):
        if len(pts) == 0:
            continue
        if last is not None:
            moved = np.hypot(*(pose[:2] - last[:2]))
            turned = abs(np.arctan2(np.sin(pose[2] - last[2]), np.cos(pose[2] - last[2])))
            if moved < min_distance and turned < min_angle:
                continue
        grid.insert(pose[:2], transform_points(pose, pts))
        last = pose
    prob = 1.0 / (1.0 + np.exp(-grid.logodds))
    return OccupancyMap(resolution, grid.origin.copy(), prob.astype(np.float32), grid.known.copy())


def map_files(occupancy: OccupancyMap, stem: str = "map") -> dict[str, bytes | str]:
    """``<stem>.pgm`` (P5: 0 occupied, 254 free, 205 unknown) and ``<stem>.yaml`` for map_server."""
    p = occupancy.probability
    img = np.full(p.shape, 205, np.uint8)
    img[occupancy.known & (p > OCCUPIED_THRESH)] = 0
    img[occupancy.known & (p < FREE_THRESH)] = 254
    img = img[::-1]  # image rows run from the top (+y) down
    h, w = img.shape
    pgm = f"P5\n# h4lo occupancy map\n{w} {h}\n255\n".encode() + img.tobytes()
    ox, oy = (float(v) for v in occupancy.origin)
    yaml = (
        f"image: {stem}.pgm\n"
        f"resolution: {occupancy.resolution:g}\n"
        f"origin: [{ox:.6f}, {oy:.6f}, 0.0]\n"
        "negate: 0\n"
        f"occupied_thresh: {OCCUPIED_THRESH}\n"
        f"free_thresh: {FREE_THRESH}\n"
    )
    return {f"{stem}.pgm": pgm, f"{stem}.yaml": yaml}


def floor_map_files(maps: dict[int, OccupancyMap]) -> dict[str, bytes | str]:
    """The maps of a walk's floors: ``map.pgm``/``map.yaml`` for floor 0, and
    ``map_floor<k>.pgm``/``map_floor<k>.yaml`` for every floor when it visits another one."""
    files = map_files(maps[0]) if 0 in maps else {}
    if set(maps) != {0}:
        for floor, occupancy in sorted(maps.items()):
            files.update(map_files(occupancy, f"map_floor{floor}"))
    return files

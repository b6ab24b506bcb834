"""Walls between the access points and the states, counted on the floors' occupancy maps (the
poses stage's ``map_floor<k>.yaml``, ``map.yaml`` for floor 0): the multi-wall term of the
path-loss prior (:func:`h4lo.fingerprint.model.path_loss_prior`)."""

from __future__ import annotations

import numpy as np

from h4lo.frame import building_pose
from h4lo.mapfiles import OCCUPIED, OccupancyMap, in_frame, read_map

STEP_CELLS = 0.25   # samples along a line of sight per map cell (a wall one cell thick is never stepped over)
LINES = 256         # lines of sight per block of the sampling (bounds the temporaries)


def floor_maps(session, floors: np.ndarray) -> dict[int, OccupancyMap]:
    """The occupancy map of each of ``floors`` that the session's poses stage wrote, in the
    building frame (a floor without one is left out)."""
    poses = session.derived_dir("poses")
    out = {}
    for f in np.unique(np.asarray(floors, np.int64)).tolist():
        names = [f"map_floor{f}.yaml"] + (["map.yaml"] if f == 0 else [])
        path = next((poses / n for n in names if (poses / n).is_file()), None)
        if path is not None:
            out[f] = in_frame(read_map(path), building_pose(session))
    return out


def wall_mask(occ: OccupancyMap) -> np.ndarray:
    """The occupied cells (rows = +y), closed by one cell so that a wall's speckle is one wall."""
    from scipy.ndimage import binary_closing

    occupied = occ.image[::-1] == OCCUPIED
    return binary_closing(occupied, structure=np.ones((3, 3), bool), border_value=0) | occupied


def walls_crossed(occ: OccupancyMap, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """How many walls (runs of occupied cells) the straight lines from ``a (N, 2)`` to
    ``b (N, 2)`` enter, sampled ``1 / STEP_CELLS`` times per cell; a run the line starts in
    (an access point on its wall) is not counted, and nothing outside the map is a wall."""
    a, b = np.asarray(a, float).reshape(-1, 2), np.asarray(b, float).reshape(-1, 2)
    mask = wall_mask(occ)
    h, w = mask.shape
    res = occ.resolution
    n_steps = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / (STEP_CELLS * res)).astype(np.int64), 1) + 1
    out = np.zeros(len(a), np.int64)
    for lo in range(0, len(a), LINES):
        k = n_steps[lo:lo + LINES]
        line = np.repeat(np.arange(len(k)), k)
        frac = (np.arange(len(line)) - np.repeat(np.cumsum(k) - k, k)) / np.repeat(k - 1, k)
        p = a[lo + line] + frac[:, None] * (b[lo + line] - a[lo + line])
        col = np.floor((p[:, 0] - occ.origin[0]) / res).astype(np.int64)
        row = np.floor((p[:, 1] - occ.origin[1]) / res).astype(np.int64)
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        wall = np.zeros(len(p), bool)
        wall[inside] = mask[row[inside], col[inside]]
        enters = wall[1:] & ~wall[:-1] & (line[1:] == line[:-1])
        out[lo:lo + LINES] = np.bincount(line[1:][enters], minlength=len(k))
    return out


def wall_counts(session, centres: np.ndarray, floor: np.ndarray, ap_pos: np.ndarray | None) -> np.ndarray | None:
    """``(S, A)`` walls between each state (on its floor's map) and each access point (its
    position projected onto the state's floor), or None without access point positions or
    without a map of every state's floor."""
    if ap_pos is None:
        return None
    floor = np.asarray(floor, np.int64)
    maps = floor_maps(session, floor)
    if not maps or any(f not in maps for f in np.unique(floor).tolist()):
        return None
    centres, ap_xy = np.asarray(centres, float), np.asarray(ap_pos, float)[:, :2]
    S, A = len(centres), len(ap_xy)
    out = np.zeros((S, A), np.int64)
    for f, occ in maps.items():
        on = np.flatnonzero(floor == f)
        a = np.broadcast_to(ap_xy[None], (len(on), A, 2)).reshape(-1, 2)
        b = np.broadcast_to(centres[on][:, None], (len(on), A, 2)).reshape(-1, 2)
        out[on] = walls_crossed(occ, a, b).reshape(len(on), A)
    return out

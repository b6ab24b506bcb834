"""Multi-floor localisation scores: horizontal error statistics (with CE95), the Indoor Location
Competition / IPIN score (horizontal error + 15 m per floor of difference, mean and 75th
percentile), floor hit rate, room hit rate where rooms are named, per floor; and scoring
estimates at checkpoints (``checkpoints.csv``: ``t,x,y,floor``, building frame), for sessions
without a continuous ground truth.
"""
from __future__ import annotations


import numpy as np

from h4lo.evaluate.localisation import error_stats

FLOOR_PENALTY_M = 15.0
"""The competition's (and IPIN's) cost of one floor of difference, in metres."""

def room_index(xy: np.ndarray, floor: np.ndarray, rooms: list[dict]) -> np.ndarray:
    """Index into ``rooms`` of the room containing each point on its floor (-1 = none; the first
    room wins where rooms overlap)."""
    from matplotlib.path import Path as Polygon

    xy = np.asarray(xy, float).reshape(-1, 2)
    floor = np.asarray(floor)
    out = np.full(len(xy), -1, np.int64)
    ok = np.isfinite(xy).all(axis=1)
    for i in range(len(rooms) - 1, -1, -1):
        on = ok & (floor == rooms[i]["floor"])
        if on.any():
            inside = Polygon(np.asarray(rooms[i]["polygon"], float)).contains_points(xy[on])
            out[np.flatnonzero(on)[inside]] = i
    return out


def _scores(h: np.ndarray, est_floor: np.ndarray, true_floor: np.ndarray, est_room: np.ndarray | None,
            true_room: np.ndarray | None, penalty: float) -> dict:
    stats = {k: v for k, v in error_stats(h).items() if k != "cdf"}
    if len(h) == 0:
        return {**stats, "score_mean": None, "score_p75": None, "floor_hit_rate": None}
    score = h + penalty * np.abs(est_floor - true_floor)
    stats.update(score_mean=float(score.mean()), score_p75=float(np.percentile(score, 75)),
                 floor_hit_rate=float(np.mean(est_floor == true_floor)))
    if est_room is not None:
        named = true_room >= 0
        stats["n_in_rooms"] = int(named.sum())
        stats["room_hit_rate"] = float(np.mean(est_room[named] == true_room[named])) if named.any() else None
    return stats


def localisation_scores(est_xy: np.ndarray, est_floor: np.ndarray, true_xy: np.ndarray,
                        true_floor: np.ndarray, rooms: list[dict] | None = None,
                        penalty: float = FLOOR_PENALTY_M) -> dict:
    """Scores of estimates against the truth, overall and ``per_floor`` (by the true floor).

    Rows where either position is not finite are left out (counted as ``missing``). The
    horizontal error ignores floors; ``score`` = horizontal error + ``penalty`` x |floor
    difference|. With ``rooms`` (``name``, ``floor``, ``polygon``), ``room_hit_rate`` is the
    fraction of the rows whose true position is in a named room that are estimated in that room."""
    est_xy, true_xy = np.asarray(est_xy, float).reshape(-1, 2), np.asarray(true_xy, float).reshape(-1, 2)
    est_floor, true_floor = np.asarray(est_floor, np.int64), np.asarray(true_floor, np.int64)
    ok = np.isfinite(est_xy).all(axis=1) & np.isfinite(true_xy).all(axis=1)
    h = np.linalg.norm(est_xy - true_xy, axis=1)
    er = tr = None
    if rooms:
        er, tr = room_index(est_xy, est_floor, rooms), room_index(true_xy, true_floor, rooms)
    pick = lambda a, m: None if a is None else a[m]  # noqa: E731
    out = _scores(h[ok], est_floor[ok], true_floor[ok], pick(er, ok), pick(tr, ok), penalty)
    out["missing"] = int(np.sum(~ok))
    out["per_floor"] = {}
    for f in np.unique(true_floor[ok]):
        m = ok & (true_floor == f)
        out["per_floor"][str(int(f))] = _scores(h[m], est_floor[m], true_floor[m], pick(er, m), pick(tr, m), penalty)
    return out


def estimates_at(t_est: np.ndarray, xy: np.ndarray, floor: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Estimated positions at times ``t``: linear between the two estimates around each time,
    held before the first and after the last; the floor of the nearest estimate in time. Rows
    without a position (unexplained observations) are skipped."""
    t_est, xy, floor = np.asarray(t_est, float), np.asarray(xy, float).reshape(-1, 2), np.asarray(floor)
    ok = np.isfinite(xy).all(axis=1) & np.isfinite(t_est)
    t_est, xy, floor = t_est[ok], xy[ok], floor[ok]
    t = np.asarray(t, float)
    if len(t_est) == 0:
        return np.full((len(t), 2), np.nan), np.full(len(t), -1, np.int64)
    order = np.argsort(t_est, kind="stable")
    t_est, xy, floor = t_est[order], xy[order], floor[order]
    at = np.column_stack([np.interp(t, t_est, xy[:, k]) for k in (0, 1)])
    i = np.clip(np.searchsorted(t_est, t), 1, max(len(t_est) - 1, 1))
    nearest = np.where((i < len(t_est)) & (np.abs(t_est[np.minimum(i, len(t_est) - 1)] - t)
                                          < np.abs(t - t_est[i - 1])), i, i - 1)
    nearest = np.clip(nearest, 0, len(t_est) - 1)
    return at, floor[nearest].astype(np.int64)


def score_checkpoints(estimates: dict, checkpoints: dict, rooms: list[dict] | None = None,
                      penalty: float = FLOOR_PENALTY_M) -> dict:
    """Scores of an estimates table (``t x y floor``) at the checkpoints' times (see
    :func:`estimates_at`), as :func:`localisation_scores` returns them."""
    at, fl = estimates_at(estimates["t"], np.column_stack([estimates["x"], estimates["y"]]),
                          estimates["floor"], checkpoints["t"])
    return localisation_scores(at, fl, np.column_stack([checkpoints["x"], checkpoints["y"]]),
                               checkpoints["floor"], rooms, penalty)

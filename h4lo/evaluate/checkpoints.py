"""Checkpoints: where the surveyor was at a given time (marked on the plan), and the localisation
error there. The session file ``checkpoints.csv`` has the columns ``t,x,y,floor`` (session clock,
building-frame metres, floor index)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from h4lo.errors import H4loError
from h4lo.evaluate.localisation import error_stats
from h4lo.tables import Table, format_csv_table, read_csv_table

CHECKPOINTS = "checkpoints.csv"
COLUMNS = ("t", "x", "y", "floor")
MAX_DT_S = 2.0  # an estimate further than this in time from a checkpoint does not score it


def read_checkpoints(path: Path) -> Table:
    """``checkpoints.csv`` (``t x y floor``, sorted by t), validated row by row; an empty table when
    the file is absent."""
    path = Path(path)
    if not path.is_file():
        return {"t": np.zeros(0), "x": np.zeros(0), "y": np.zeros(0), "floor": np.zeros(0, np.int64)}
    table = read_csv_table(path, required=COLUMNS)
    for col in COLUMNS:
        bad = np.flatnonzero(~np.isfinite(np.asarray(table[col], float)))
        if len(bad):
            raise H4loError(f"{path}:{int(bad[0]) + 2}: column {col!r} must hold numbers in every row "
                            "(expected t,x,y,floor)")
    floor = np.asarray(table["floor"], float)
    bad = np.flatnonzero(floor != np.round(floor))
    if len(bad):
        raise H4loError(f"{path}:{int(bad[0]) + 2}: floor {floor[bad[0]]!r} is not an integer floor index")
    order = np.argsort(table["t"], kind="stable")
    return {"t": np.asarray(table["t"], float)[order], "x": np.asarray(table["x"], float)[order],
            "y": np.asarray(table["y"], float)[order], "floor": floor.astype(np.int64)[order]}


def write_checkpoints(path: Path, table: Table) -> None:
    """Write ``checkpoints.csv`` atomically."""
    from h4lo.files import atomic_write

    atomic_write(Path(path), format_csv_table({k: table[k] for k in COLUMNS}))


def add_checkpoint(path: Path, t: float, x: float, y: float, floor: int) -> Table:
    """Add (or move, at the same time to a millisecond) the checkpoint at time ``t``."""
    if not all(np.isfinite(v) for v in (t, x, y)):
        raise H4loError(f"checkpoint: expected finite t, x and y, got {t!r}, {x!r}, {y!r}")
    table = read_checkpoints(path)
    keep = np.abs(table["t"] - t) > 1e-3
    out = {"t": np.r_[table["t"][keep], t], "x": np.r_[table["x"][keep], x], "y": np.r_[table["y"][keep], y],
           "floor": np.r_[table["floor"][keep], int(floor)].astype(np.int64)}
    order = np.argsort(out["t"], kind="stable")
    out = {k: v[order] for k, v in out.items()}
    write_checkpoints(path, out)
    return out


def delete_checkpoint(path: Path, t: float) -> Table:
    """Remove the checkpoint at time ``t`` (to a millisecond); H4loError when there is none."""
    table = read_checkpoints(path)
    keep = np.abs(table["t"] - t) > 1e-3
    if keep.all():
        raise H4loError(f"{path}: no checkpoint at t = {t}")
    out = {k: v[keep] for k, v in table.items()}
    write_checkpoints(path, out)
    return out


def checkpoint_errors(est_t: np.ndarray, est_xy: np.ndarray, est_floor: np.ndarray, checkpoints: Table,
                      max_dt: float = MAX_DT_S) -> dict:
    """Localisation error at each checkpoint: the estimate nearest in time (within ``max_dt``)
    against the checkpoint's position. Returns ``{"checkpoints": [{t, x, y, floor, est_x, est_y,
    est_floor, dt, error}], "floor_hits": int, **error_stats}`` (error None where no estimate
    is near in time; a wrong floor still scores its planar error)."""
    est_t = np.asarray(est_t, float)
    order = np.argsort(est_t, kind="stable")
    est_t, est_xy, est_floor = est_t[order], np.asarray(est_xy, float)[order], np.asarray(est_floor)[order]
    rows, errors, floor_hits = [], [], 0
    for t, x, y, f in zip(checkpoints["t"], checkpoints["x"], checkpoints["y"], checkpoints["floor"]):
        row = {"t": float(t), "x": float(x), "y": float(y), "floor": int(f),
               "est_x": None, "est_y": None, "est_floor": None, "dt": None, "error": None}
        if len(est_t):
            i = int(np.clip(np.searchsorted(est_t, t), 1, len(est_t) - 1)) if len(est_t) > 1 else 0
            if len(est_t) > 1 and abs(est_t[i - 1] - t) <= abs(est_t[i] - t):
                i -= 1
            dt = float(est_t[i] - t)
            if abs(dt) <= max_dt and np.isfinite(est_xy[i]).all():
                err = float(np.hypot(est_xy[i, 0] - x, est_xy[i, 1] - y))
                row.update(est_x=float(est_xy[i, 0]), est_y=float(est_xy[i, 1]), est_floor=int(est_floor[i]),
                           dt=round(dt, 3), error=err)
                errors.append(err)
                floor_hits += int(est_floor[i] == f)
        rows.append(row)
    stats = error_stats(np.array(errors))
    stats.pop("cdf", None)
    return {"checkpoints": rows, "floor_hits": floor_hits, **stats}


ESTIMATE_STAGES = ("localisation", "fingerprints")  # where a session's estimates are, first found


def session_estimates(session) -> tuple[str | None, Table | None]:
    """The stage holding the session's estimates (``derived/localisation``, else the fingerprint
    stage's self-evaluation) and its ``estimates.csv``; ``(None, None)`` without any."""
    for stage in ESTIMATE_STAGES:
        path = session.derived_dir(stage) / "estimates.csv"
        if path.is_file():
            return stage, read_csv_table(path, required=("t", "x", "y", "floor"))
    return None, None


def session_checkpoint_errors(session, estimates: tuple[str | None, Table | None] | None = None) -> dict:
    """The checkpoints of ``session`` scored against its ``estimates`` (default
    :func:`session_estimates`), with ``stage`` naming where they are; unscored without any."""
    table = read_checkpoints(session.path / CHECKPOINTS)
    stage, est = estimates if estimates is not None else session_estimates(session)
    if est is None:
        return {"stage": None, **checkpoint_errors(np.zeros(0), np.zeros((0, 2)), np.zeros(0), table)}
    return {"stage": stage, **checkpoint_errors(est["t"], np.column_stack([est["x"], est["y"]]), est["floor"], table)}

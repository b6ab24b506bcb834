"""What the exporters write: a session's RSS observations with the surveyor's position, or a
model's radio map as one fingerprint per state."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError

BIN_S = 1.0   # s: rows of a session without a ``scan`` column are grouped into bins this long


@dataclass
class Fingerprints:
    """``rss (B, A)`` dBm (NaN = not heard) over ``aps`` with time, tag, position and floor per
    row (NaN / -1 where unknown); ``kind`` per access point (``wifi``, ``ibeacon``, ``ble``)."""

    aps: list[str]
    kind: list[str]
    t: np.ndarray
    tag: np.ndarray
    rss: np.ndarray
    xy: np.ndarray
    floor: np.ndarray


def session_fingerprints(session) -> Fingerprints:
    """One fingerprint per scan (rows sharing ``scan``) or per ``BIN_S`` bin, positioned by the
    session's poses (building frame) when it has them, or by its checkpoint at the same time."""
    from h4lo.geometry import interpolate_poses
    from h4lo.rss import read_rss
    from h4lo.fingerprint.model import bin_observations
    from h4lo.frame import to_building

    rows = read_rss(session)[0]
    aps = sorted(set(np.asarray(rows["ap"]).astype(str).tolist()))
    obs = bin_observations(rows["t"], rows["ap"], rows["tag"], rows["rssi"], aps, BIN_S, rows.get("scan"))
    kinds = dict(zip(np.asarray(rows["ap"]).astype(str), np.asarray(rows.get("kind", np.full(len(rows["t"]), "ble"))).astype(str)))
    xy = np.full((len(obs), 2), np.nan)
    floor = np.full(len(obs), -1, np.int64)
    if session.has_derived("poses"):
        traj = session.poses()
        poses = to_building(session, traj.poses)
        at, ok = interpolate_poses(traj.t, poses, obs.t, 1.0)
        xy[ok] = at[ok, :2]
        floor[ok] = session.floor_of(np.interp(obs.t[ok], traj.t, traj.z)) if ok.any() else []
    cp_path = session.path / "checkpoints.csv"
    if cp_path.is_file():   # a surveyed position at a fingerprint's own time is exact (poses are rounded)
        from h4lo.evaluate.checkpoints import read_checkpoints
        cp = read_checkpoints(cp_path)
        i = np.clip(np.searchsorted(cp["t"], obs.t), 0, max(len(cp["t"]) - 1, 0))
        hit = (np.abs(cp["t"][i] - obs.t) <= 1e-6) if len(cp["t"]) else np.zeros(len(obs), bool)
        xy[hit] = np.column_stack([cp["x"], cp["y"]])[i[hit]]
        floor[hit] = cp["floor"][i[hit]]
    return Fingerprints(aps, [kinds[a] for a in aps], obs.t, obs.tag, obs.rss, xy, floor)


def model_fingerprints(model_dir: Path) -> Fingerprints:
    """One fingerprint per state of a model: the mean RSS of every access point the state's
    training data (or its pooled neighbourhood) heard, NaN elsewhere."""
    from h4lo.fingerprint.model import load_model

    rm, _ = load_model(model_dir)
    heard = rm.n > 0
    kind = ["ibeacon" if a.count(":") == 2 and len(a) > 20 else ("wifi" if a.count(":") == 5 else "ble") for a in rm.aps]
    return Fingerprints(list(rm.aps), kind, np.zeros(rm.n_states), np.full(rm.n_states, "model"),
                        np.where(heard, np.round(rm.mean, 1), np.nan), rm.centres, rm.floor)


def fingerprints_of(source: Path) -> tuple[Fingerprints, object | None]:
    """Fingerprints of a model folder (``model.json``) or a session folder, and the session
    (None for a model)."""
    from h4lo.session import Session

    source = Path(source)
    if (source / "model.json").is_file():
        return model_fingerprints(source), None
    if (source / "session.toml").is_file():
        s = Session.open(source)
        return session_fingerprints(s), s
    raise H4loError(f"{source}: neither a fingerprint model (model.json) nor a session (session.toml)")

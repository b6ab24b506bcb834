"""What the session page draws, read from the session's artefacts, everything in the building frame
(``[frame]`` applied; the identity when the session is not registered)."""
from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from h4lo.errors import H4loError
from h4lo.evaluate.checkpoints import ESTIMATE_STAGES
from h4lo.frame import building_pose, stale_frame, to_building
from h4lo.geometry import transform_points
from h4lo.jsonfiles import read_json
from h4lo.session import Session
from h4lo.states import files
from h4lo.states.files import read_states
from h4lo.tables import Table

MAX_PATH_POINTS = 6000     # the path is thinned to this many points for the page
COVERAGE_CELL_M = 1.0      # cell side of the RSS coverage layer


def _r(values: np.ndarray, digits: int) -> list:
    return np.round(np.asarray(values, float), digits).tolist()


def session_view(session: Session) -> dict[str, Any]:
    """What the session page draws first: floors and plans, frame, rooms, path, states, whether
    there is a pose graph and which stage holds a localisation. Each part is None when its artefact
    is missing. The loop closures, the streams' health and the localisation come on demand
    (:func:`loops_view`, :func:`streams_health`, :func:`localisation_view`)."""
    frame = building_pose(session)
    m = session.manifest
    view: dict[str, Any] = {
        "name": m.get("name", session.path.name),
        "frame": m.get("frame"),
        "frame_pose": [float(frame[0]), float(frame[1]), float(frame[2])],
        "frame_stale": stale_frame(session),
        "floors": [_floor(session, f) for f in session.floors()],
        "rooms": m.get("rooms", []),
        "path": None, "states": None,
        "has_graph": (session.derived_dir("poses") / "graph.json").is_file(),
        "localisation_stage": next((st for st in ESTIMATE_STAGES
                                    if (session.derived_dir(st) / "estimates.csv").is_file()), None),
        "access_points": [{"id": k, **v} for k, v in session.access_points().items()],
    }
    if session.has_derived("poses"):
        view["path"] = _path(session)
        view["poses_plugin"] = session.read_provenance("poses").get("plugin")
    if session.has_derived("states"):
        view["states"] = _states(session)
    return view


def _floor(session: Session, f: dict) -> dict[str, Any]:
    index = int(f.get("index", 0))
    out = {"index": index, "name": f.get("name", f"floor {index}"), "height": f.get("height", 0.0),
           "plan": f.get("plan"), "plan_extent": f.get("plan_extent"), "geojson": f.get("geojson"), "map": None}
    occ = _map_meta(session, index)
    if occ is not None:
        out["map"] = occ
    return out


def map_yaml(session: Session, floor: int) -> Path | None:
    """The floor's occupancy map (``map_floor<k>.yaml``, ``map.yaml`` for floor 0), or None."""
    d = session.derived_dir("poses")
    for name in (f"map_floor{floor}.yaml",) + (("map.yaml",) if floor == 0 else ()):
        if (d / name).is_file():
            return d / name
    return None


def _map_meta(session: Session, floor: int) -> dict | None:
    from h4lo.mapfiles import read_map

    path = map_yaml(session, floor)
    if path is None:
        return None
    occ = read_map(path)
    h, w = occ.image.shape
    return {"resolution": occ.resolution, "origin": list(occ.origin), "width": w, "height": h,
            "version": int(path.stat().st_mtime_ns)}


def map_png(session: Session, floor: int) -> bytes:
    """The floor's occupancy map as an RGBA PNG: walls dark, free space a light veil, unknown clear."""
    from PIL import Image

    from h4lo.mapfiles import read_map

    path = map_yaml(session, floor)
    if path is None:
        raise H4loError(f"{session.path}: no occupancy map of floor {floor}")
    img = read_map(path).image
    rgba = np.zeros(img.shape + (4,), np.uint8)
    occupied, free = img < 100, img > 230
    rgba[occupied] = (20, 30, 60, 255)
    rgba[free] = (255, 255, 255, 110)
    out = io.BytesIO()
    Image.fromarray(rgba, "RGBA").save(out, format="PNG", optimize=False, compress_level=3)
    return out.getvalue()


def _path(session: Session) -> dict:
    traj = session.poses()
    poses = to_building(session, traj.poses)
    step = max(1, int(np.ceil(len(traj) / MAX_PATH_POINTS)))
    keep = np.r_[np.arange(0, len(traj), step), len(traj) - 1] if len(traj) else np.zeros(0, int)
    keep = np.unique(keep)
    floors = session.floor_of(traj.z[keep]) if len(keep) else np.zeros(0, int)
    return {"t": _r(traj.t[keep], 3), "x": _r(poses[keep, 0], 3), "y": _r(poses[keep, 1], 3),
            "floor": floors.astype(int).tolist(), "n": len(traj)}


def _states(session: Session) -> dict:
    st = read_states(session.derived_dir("states") / "states.json")
    rooms = st.room or [""] * len(st)
    kinds = st.kind or ["path"] * len(st)
    states = [{"id": int(i), "x": float(x), "y": float(y), "size": float(size), "floor": int(f), "n_samples": int(ns),
               "n_poses": int(npo), "kind": k, "room": r}
              for i, x, y, size, f, ns, npo, k, r in zip(st.id, st.x, st.y, st.size, st.floor, st.n_samples,
                                                         st.n_poses, kinds, rooms)]
    return {"states": states, "adjacency": st.adjacency.tolist(), "unlabelled": st.unlabelled,
            "plugin": session.read_provenance("states").get("plugin")}


def loops_view(session: Session) -> dict:
    """The loop closures of the pose graph (their ends in the building frame) and the rejected ones."""
    from h4lo.loops import list_loops
    from h4lo.session_edits import rejected_loops

    frame = building_pose(session)
    loops = list_loops(session)
    ends = transform_points(frame, np.array([[lp.x_from, lp.y_from, lp.x_to, lp.y_to] for lp in loops]).reshape(-1, 2))
    rows = [{**vars(lp), "x_from": float(a[0]), "y_from": float(a[1]), "x_to": float(b[0]), "y_to": float(b[1])}
            for lp, a, b in zip(loops, ends[0::2], ends[1::2])]
    try:
        rejected = rejected_loops(session)
    except H4loError:
        rejected = []
    return {"loops": rows, "rejected": rejected}


def localisation_view(session: Session) -> dict[str, Any]:
    """The localised track (thinned to ``MAX_PATH_POINTS``, confidence ``p`` per estimate) and the
    checkpoints scored against it; ``localisation`` is None without estimates."""
    from h4lo.evaluate.checkpoints import session_checkpoint_errors, session_estimates

    stage, est = session_estimates(session)
    scored = session_checkpoint_errors(session, (stage, est))
    if est is None:
        return {"localisation": None, "checkpoints": scored}
    placed = np.flatnonzero(np.isfinite(est["x"]) & np.isfinite(est["y"]))  # unexplained samples have none
    _, first = np.unique(est["t"][placed], return_index=True)  # one estimate per time
    keep = placed[first[::max(1, int(np.ceil(len(first) / MAX_PATH_POINTS)))]]
    p = np.nan_to_num(est["p"][keep], nan=0.0) if "p" in est else np.full(len(keep), 0.5)
    out = {"stage": stage, "t": _r(est["t"][keep], 3), "x": _r(est["x"][keep], 3), "y": _r(est["y"][keep], 3),
           "floor": np.asarray(est["floor"][keep]).astype(int).tolist(), "p": _r(p, 3), "has_truth": "error" in est}
    ev = session.derived_dir(stage) / "evaluation.json"
    if ev.is_file():
        try:
            out["evaluation"] = {k: v for k, v in read_json(ev).items() if k != "cdf"}
        except H4loError:
            pass
    return {"localisation": out, "checkpoints": scored}


def streams_health(session: Session) -> list[dict]:
    """Per stream: samples, span, median rate and the longest gap; the recorder's drops by stream."""
    from h4lo.report.artefacts import read_scan_times, read_time_column

    drops: dict[str, int] = {}
    if session.has_stream("drops") and session.stream_path("drops").is_file():
        try:
            table = session.read_table("drops")
            for name, count in zip(table.get("stream", []), table.get("count", [])):
                drops[str(name)] = drops.get(str(name), 0) + int(count)
        except H4loError:
            pass
    rows = []
    for name, entry in sorted(session.streams().items()):
        if name == "drops":
            continue
        path = session.path / entry["file"]
        row = {"name": name, "kind": entry["kind"], "rate_hz": entry.get("rate_hz"),
               "reference": bool(entry.get("reference")), "drops": drops.get(name, 0)}
        try:
            t = read_scan_times(path) if entry["kind"] == "scans" else read_time_column(path)
        except (H4loError, FileNotFoundError) as exc:
            rows.append({**row, "problem": str(exc)})
            continue
        if len(t) > 1:
            gaps = np.diff(np.unique(t))
            row.update(n=int(len(t)), span_s=round(float(t[-1] - t[0]), 2),
                       median_rate_hz=round(float(1.0 / np.median(gaps)), 2) if len(gaps) and np.median(gaps) > 0 else None,
                       max_gap_s=round(float(gaps.max()), 3) if len(gaps) else None)
        else:
            row.update(n=int(len(t)))
        rows.append(row)
    return rows


def state_detail(session: Session, state: int) -> dict[str, Any]:
    """A state's RSS samples (count, time span) and per-AP means, from ``labels.csv``."""
    labels = read_labels(session)
    pick = labels["state"] == state
    aps = labels["ap"][pick]
    rssi = labels["rssi"][pick]
    per_ap = []
    for ap in np.unique(aps):
        r = rssi[aps == ap]
        per_ap.append({"ap": str(ap), "n": int(len(r)), "mean": round(float(np.mean(r)), 2),
                       "std": round(float(np.std(r)), 2)})
    t = labels["t"][pick]
    return {"state": state, "n_samples": int(pick.sum()), "per_ap": per_ap,
            "t_first": float(t.min()) if len(t) else None, "t_last": float(t.max()) if len(t) else None,
            "samples": [{"t": round(float(a), 3), "ap": str(b), "rssi": float(c)}
                        for a, b, c in list(zip(t, aps, rssi))[:200]]}


def read_labels(session: Session) -> Table:
    """``derived/states/labels.csv``; H4loError when missing."""
    path = session.derived_dir("states") / "labels.csv"
    if not path.is_file():
        raise H4loError(f"{path}: no labels yet (run the states stage)")
    return files.read_labels(path)


def coverage(session: Session, ap: str | None) -> dict[str, Any]:
    """Mean RSS of one access point per ``COVERAGE_CELL_M`` cell (building frame), and the APs heard."""
    labels = read_labels(session)
    aps = sorted({str(a) for a in labels["ap"]})
    if ap is None:
        ap = aps[0] if aps else None
    pick = (labels["ap"] == ap) & np.isfinite(labels["x"]) & np.isfinite(labels["y"])
    cells = np.floor(np.column_stack([labels["x"][pick], labels["y"][pick]]) / COVERAGE_CELL_M).astype(np.int64)
    floor = np.asarray(labels["floor"][pick]).astype(np.int64)
    out = []
    if len(cells):
        keys, inverse = np.unique(np.column_stack([cells, floor]), axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        sums = np.bincount(inverse, weights=labels["rssi"][pick])
        counts = np.bincount(inverse)
        out = [{"x": float(k[0] * COVERAGE_CELL_M), "y": float(k[1] * COVERAGE_CELL_M), "floor": int(k[2]),
                "rssi": round(float(s / c), 1), "n": int(c)} for k, s, c in zip(keys, sums, counts)]
    return {"ap": ap, "aps": aps, "cell": COVERAGE_CELL_M, "cells": out}

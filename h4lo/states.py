"""Location states from a trajectory: the H4LO buffer algorithm (``buffer``) and regular cells
(``grid``), their adjacency, and the labelling of RSS samples with states.

A state is a square of side ``size`` (its hard boundary) centred at ``(x, y)`` on one floor.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from h4lo.errors import H4loError
from h4lo.params import Params, param
from h4lo.frame import building_pose, frame_id


@dataclass
class StateSet:
    """States of one or more floors: centres ``(S, 2)``, ``floor (S,)``, side ``size`` (m)."""

    centres: np.ndarray
    floor: np.ndarray
    size: float
    adjacency: np.ndarray          # (E, 2) int, i < j, unique
    n_path: int = -1               # states [0, n_path) come from the path, the rest fill the layout
    kind: np.ndarray | None = None  # "path" or "fill" per state, when edits reordered them
    room: list[str] | None = None  # the room each state's centre lies in ("" = none)

    def __len__(self) -> int:
        return len(self.centres)


def buffer_centres(xy: np.ndarray, size: float, buffer: float) -> np.ndarray:
    """The H4LO buffer algorithm on one floor's path ``xy (N, 2)``.

    Walking the path in order, a new state is centred on the pose whenever the pose lies outside
    the buffer (the square of side ``size + 2 * buffer``) of every existing state.
    """
    xy = np.asarray(xy, dtype=np.float64)
    reach = size / 2.0 + buffer
    centres = np.empty((0, 2))
    last = -1
    i = 0
    n = len(xy)
    while i < n:
        if last >= 0:
            # Skip, in one vectorised step, the run of poses still inside the last state's buffer.
            d = np.max(np.abs(xy[i:] - centres[last]), axis=1)
            out = np.flatnonzero(d > reach)
            if out.size == 0:
                break
            i += int(out[0])
        d_all = np.max(np.abs(centres - xy[i]), axis=1) if len(centres) else np.empty(0)
        inside = np.flatnonzero(d_all <= reach)
        if inside.size:
            last = int(inside[np.argmin(d_all[inside])])
        else:
            centres = np.vstack([centres, xy[i]])
            last = len(centres) - 1
        i += 1
    return centres


def grid_centres(xy: np.ndarray, size: float) -> np.ndarray:
    """Centres of the regular cells of side ``size`` (aligned to the origin) that ``xy`` visits."""
    cells = np.unique(np.floor(np.asarray(xy, float) / size).astype(np.int64), axis=0)
    return (cells + 0.5) * size


def assign(xy: np.ndarray, floor: np.ndarray, states: StateSet, reach: float) -> np.ndarray:
    """State of each point: the nearest centre on its floor with Chebyshev distance ``<= reach``,
    else -1. Vectorised with a KD-tree."""
    from scipy.spatial import cKDTree

    xy = np.asarray(xy, dtype=np.float64)
    floor = np.asarray(floor)
    out = np.full(len(xy), -1, dtype=np.int64)
    ok = np.isfinite(xy).all(axis=1)
    for f in np.unique(states.floor):
        idx_s = np.flatnonzero(states.floor == f)
        sel = np.flatnonzero(ok & (floor == f))
        if sel.size == 0:
            continue
        tree = cKDTree(states.centres[idx_s])
        d, j = tree.query(xy[sel], p=np.inf, distance_upper_bound=reach + 1e-9)
        hit = np.isfinite(d)
        out[sel[hit]] = idx_s[j[hit]]
    return out


def adjacency(states: StateSet, path_states: np.ndarray, touch: float) -> np.ndarray:
    """Edges ``(E, 2)`` between consecutive distinct states of the path (a -1 breaks it) and
    between states on one floor whose centres are at most ``touch`` apart (Chebyshev)."""
    from scipy.spatial import cKDTree

    s = np.asarray(path_states)
    change = np.flatnonzero((s[1:] != s[:-1]) & (s[1:] >= 0) & (s[:-1] >= 0))
    edges = [np.column_stack([s[change], s[change + 1]])]
    for f in np.unique(states.floor):
        idx = np.flatnonzero(states.floor == f)
        pairs = cKDTree(states.centres[idx]).query_pairs(touch + 1e-9, p=np.inf, output_type="ndarray")
        if len(pairs):
            edges.append(idx[pairs])
    e = np.concatenate(edges).astype(np.int64) if edges else np.empty((0, 2), np.int64)
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0) if len(e) else np.empty((0, 2), np.int64)


def fill_centres(polygon: np.ndarray, path_centres: np.ndarray, spacing: float, reach: float,
                 aligned: bool) -> np.ndarray:
    """Centres of a regular grid (``spacing``; aligned to the origin when ``aligned``) inside
    ``polygon`` and further than ``reach`` (Chebyshev) from every path state."""
    from matplotlib.path import Path as Polygon
    from scipy.spatial import cKDTree

    lo, hi = polygon.min(axis=0), polygon.max(axis=0)
    start = (np.floor(lo / spacing) + 0.5) * spacing if aligned else lo + spacing / 2.0
    gx, gy = (np.arange(a, b, spacing) for a, b in zip(start, hi))
    c = np.column_stack([np.repeat(gx, len(gy)), np.tile(gy, len(gx))])
    c = c[Polygon(polygon).contains_points(c)]
    if len(path_centres) and len(c):
        d, _ = cKDTree(path_centres).query(c, p=np.inf)
        c = c[d > reach + 1e-9]
    return c


def make_states(xy: np.ndarray, floor: np.ndarray, method: str, size: float,
                buffer: float = 0.0, fill_polygon: np.ndarray | None = None) -> tuple[StateSet, np.ndarray]:
    """States from a path (per floor) and the state of every path point (-1 = none).

    ``method`` is ``"buffer"`` (touching = buffers touch: centres within ``size + 2*buffer``) or
    ``"grid"`` (touching = 8-neighbour cells). With ``fill_polygon`` (the layout of the lowest
    floor), the polygon's area the path never reached is covered with further states (spacing
    ``size + 2*buffer``, or the grid's cells); they follow the path states."""
    xy = np.asarray(xy, dtype=np.float64)
    floor = np.asarray(floor, dtype=np.int64)
    ok = np.isfinite(xy).all(axis=1)
    centres, floors = [], []
    for f in np.unique(floor[ok]):
        pts = xy[ok & (floor == f)]
        c = buffer_centres(pts, size, buffer) if method == "buffer" else grid_centres(pts, size)
        centres.append(c)
        floors.append(np.full(len(c), f))
    st = StateSet(np.concatenate(centres) if centres else np.empty((0, 2)),
                  np.concatenate(floors) if floors else np.empty(0, np.int64), size,
                  np.empty((0, 2), np.int64))
    reach = size / 2.0 + buffer if method == "buffer" else size / 2.0
    path_states = assign(xy, floor, st, reach)
    st.n_path = len(st)
    if fill_polygon is not None and len(st):
        f0 = int(st.floor.min())
        extra = fill_centres(np.asarray(fill_polygon, float), st.centres[st.floor == f0], 2.0 * reach, reach,
                             aligned=method == "grid")
        st.centres = np.vstack([st.centres, extra])
        st.floor = np.r_[st.floor, np.full(len(extra), f0)]
    touch = size + 2.0 * buffer if method == "buffer" else size
    st.adjacency = adjacency(st, path_states, touch)
    return st, path_states


def states_json(st: StateSet, n_samples: np.ndarray, n_poses: np.ndarray, unlabelled: int,
                extra: dict | None = None) -> str:
    """``states.json`` text as in docs/architecture.md."""
    doc = {
        "states": [{"id": int(i), "x": float(c[0]), "y": float(c[1]), "size": float(st.size),
                    "floor": int(f), "n_samples": int(ns), "n_poses": int(npo),
                    "kind": str(st.kind[i]) if st.kind is not None else
                    ("path" if st.n_path < 0 or i < st.n_path else "fill"),
                    **({"room": st.room[i]} if st.room is not None else {})}
                   for i, (c, f, ns, npo) in enumerate(zip(st.centres, st.floor, n_samples, n_poses))],
        "adjacency": st.adjacency.tolist(),
        "unlabelled": int(unlabelled),
    }
    doc.update(extra or {})
    return json.dumps(doc, indent=1)


def apply_state_edits(st: StateSet, path_states: np.ndarray, xy: np.ndarray, floor: np.ndarray, reach: float,
                      touch: float, split: list, merge: list, exclude: list) -> tuple[StateSet, np.ndarray, StateSet, np.ndarray, int]:
    """The surveyor's edits (:mod:`h4lo.state_edits`) on a state set: the edited set and its path
    states, the set samples are assigned to (after the splits) with the map from its ids to the
    edited ids, and the number of edits that found no state."""
    from h4lo import state_edits as ed

    kinds = np.array(["path" if st.n_path < 0 or i < st.n_path else "fill" for i in range(len(st))], dtype=object)
    centres, floors, parent, unmatched = ed.split_states(st.centres, st.floor, xy, path_states, st.size, reach, split)
    by_split = StateSet(centres, floors, st.size, np.empty((0, 2), np.int64))
    split_path = assign(xy, floor, by_split, reach)
    result = ed.merge_and_exclude(centres, floors, split_path, reach, merge, exclude)
    edited_path = ed.remap(split_path, result.final_id)
    edited = StateSet(result.centres, result.floor, st.size, np.empty((0, 2), np.int64),
                      kind=kinds[parent[result.kept]])
    edited.adjacency = adjacency(edited, edited_path, touch)
    return edited, edited_path, by_split, result.final_id, unmatched + result.unmatched


# ----------------------------------------------------------------------------- sessions
def lever_arm(session, lever_x: float, lever_y: float) -> tuple[float, float]:
    """The tag's position in the pose frame: the parameters when given (not NaN), else the
    ``lever_arm = [x, y]`` of the session's first device of type ``ble-tag``, else (0, 0)."""
    if np.isfinite(lever_x) or np.isfinite(lever_y):
        return (float(np.nan_to_num(lever_x)), float(np.nan_to_num(lever_y)))
    for d in session.manifest.get("devices", []):
        if d.get("type") == "ble-tag" and "lever_arm" in d:
            lx, ly = d["lever_arm"][:2]
            return (float(lx), float(ly))
    return (0.0, 0.0)


@dataclass
class SessionPaths:
    """One session's tag path (building frame) and its RSS rows with interpolated positions."""

    path_xy: np.ndarray
    path_floor: np.ndarray
    rss: dict
    rss_xy: np.ndarray
    rss_floor: np.ndarray
    rss_valid: np.ndarray
    clock: dict


def session_paths(session, lever: tuple[float, float], max_gap: float) -> SessionPaths:
    """Tag path and RSS positions of a session, on the session clock and in the building frame."""
    from h4lo.align import apply_lever_arm, check_rss, interpolate_poses, stream_clock
    from h4lo.geometry import compose

    traj = session.poses()
    poses = compose(np.broadcast_to(building_pose(session), traj.poses.shape), traj.poses)
    rss = session.read_table("rss")
    for col in ("ap", "tag", "rssi"):
        if col not in rss:
            raise H4loError(f"{session.stream_path('rss')}:1: missing column {col!r}")
    clock, clock_report = stream_clock(session, "rss")
    t = clock.to_session(rss["t"])
    check_rss(t, rss["ap"], rss["tag"], rss["rssi"], str(session.stream_path("rss")), tuple(rss[c] for c in ("rx", "packet") if c in rss))
    rss = {**rss, "t": t}
    at, valid = interpolate_poses(traj.t, poses, t, max_gap)
    z = np.interp(t, traj.t, traj.z) if len(traj) else np.zeros(len(t))
    xy = np.full((len(t), 2), np.nan)
    if valid.any():
        xy[valid] = apply_lever_arm(at[valid], lever)
    return SessionPaths(apply_lever_arm(poses, lever), session.floor_of(traj.z), rss, xy,
                        session.floor_of(z) if len(z) else np.zeros(0, np.int64), valid, clock_report)


def layout_polygon(session) -> np.ndarray:
    """The session's wall polygon (``streams/layout.csv``) in the building frame."""
    from h4lo.geometry import transform_points
    from h4lo.tables import read_csv_table

    path = session.path / "streams" / "layout.csv"
    if not path.is_file():
        raise H4loError(f"{path}: no layout polygon; 'fill' needs streams/layout.csv (x, y)")
    t = read_csv_table(path, required=("x", "y"))
    if len(t["x"]) < 3:
        raise H4loError(f"{path}: expected a polygon of at least 3 points")
    return transform_points(building_pose(session), np.column_stack([t["x"], t["y"]]))


def label_sessions(sessions: list, method: str, size: float, buffer: float, assign_mode: str,
                   lever_xy: tuple[float, float], max_gap: float, progress=lambda d, t: None,
                   fill: bool = False, edits: "StateEditParams | None" = None) -> list:
    """One state set for all ``sessions`` (their paths walked in order) and, per session, a
    StageResult with ``states.json`` and ``labels.csv``. With ``fill``, the first session's
    layout polygon is covered with states where the paths never went; ``edits`` (split, merge,
    exclude) are applied next, and each state takes the name of the first session's room its
    centre lies in."""
    from h4lo.rooms import room_names, rooms
    from h4lo.state_edits import remap

    from h4lo.stage import StageResult
    from h4lo.tables import format_csv_table

    frames = {frame_id(s) for s in sessions}
    if len(frames) > 1:
        raise H4loError(f"{sessions[0].path}: the sessions are in different frames ({', '.join(sorted(frames))}); "
                        f"put them into one building frame with 'h4lo frame' first")
    paths = []
    for i, s in enumerate(sessions):
        paths.append(session_paths(s, lever_arm(s, *lever_xy), max_gap))
        progress(i + 1, len(sessions) + 1)
    sep = np.full((1, 2), np.nan)
    xy = np.concatenate([np.concatenate([p.path_xy, sep]) for p in paths])
    fl = np.concatenate([np.r_[p.path_floor, -1] for p in paths])
    st, path_states = make_states(xy, fl, method, size, buffer,
                                  layout_polygon(sessions[0]) if fill else None)
    if len(st) == 0:
        raise H4loError(f"{sessions[0].path}: the poses give no states (empty trajectory?)")
    by_assign, final_id, unmatched = st, None, 0
    if edits is not None and (edits.split or edits.merge or edits.exclude):
        state_reach = size / 2.0 + buffer if method == "buffer" else size / 2.0
        touch = size + 2.0 * buffer if method == "buffer" else size
        st, path_states, by_assign, final_id, unmatched = apply_state_edits(
            st, path_states, xy, fl, state_reach, touch, edits.split, edits.merge, edits.exclude)
    st.room = room_names(rooms(sessions[0]), st.centres, st.floor)
    reach = np.inf if assign_mode == "nearest" else size / 2.0
    results = []
    n_poses = np.bincount(path_states[path_states >= 0], minlength=len(st))
    for s, p in zip(sessions, paths):
        lab = assign(p.rss_xy, p.rss_floor, by_assign, reach)
        if final_id is not None:
            lab = remap(lab, final_id)
        lab[~p.rss_valid] = -1
        n_samples = np.bincount(lab[lab >= 0], minlength=len(st))
        unl = int(np.sum(lab < 0))
        cols = {"t": p.rss["t"], "ap": p.rss["ap"], "tag": p.rss["tag"], "rssi": p.rss["rssi"],
                "x": p.rss_xy[:, 0], "y": p.rss_xy[:, 1],
                "floor": np.where(p.rss_valid, p.rss_floor, -1), "state": lab}
        extra = {"method": method, "frame": frame_id(s), "lever_arm": list(lever_arm(s, *lever_xy)),
                 "unlabelled_no_pose": int(np.sum(~p.rss_valid)), "rss_clock": p.clock,
                 "sessions": [str(x.manifest.get("name")) for x in sessions]}
        summary = {"states": len(st), "edges": int(len(st.adjacency)), "samples": int(len(lab)),
                   "labelled": int(len(lab) - unl), "unlabelled": unl,
                   "unlabelled_no_pose": int(np.sum(~p.rss_valid))}
        if edits is not None and (edits.split or edits.merge or edits.exclude):
            summary["edits_unmatched"] = unmatched
        results.append(StageResult(files={"states.json": states_json(st, n_samples, n_poses, unl, extra),
                                          "labels.csv": format_csv_table(cols)}, summary=summary))
    progress(len(sessions) + 1, len(sessions) + 1)
    return results


# ----------------------------------------------------------------------------- plugins
@dataclass
class StateEditParams(Params):
    """A surveyor's edits of the states (see :mod:`h4lo.state_edits`), each naming its states by a
    point (building metres) and a floor."""

    split: list[list[float]] = param([], "states to split: [x, y, floor, angle_deg] (the line through x, y)")
    merge: list[list[float]] = param([], "states to merge: [x1, y1, x2, y2, floor] (the second joins the first)")
    exclude: list[list[float]] = param([], "states to drop: [x, y, floor] (their samples are unlabelled)")

    def check(self) -> None:
        from h4lo.state_edits import check_edits

        check_edits(self.split, self.merge, self.exclude)


@dataclass
class BufferParams(StateEditParams):
    """Parameters of the ``buffer`` states plugin."""

    size: float = param(0.6, "side of each state's square hard boundary (m)", gt=0)
    buffer: float = param(0.2, "buffer distance around the boundary (m)", ge=0)
    max_gap: float = param(1.0, "RSS samples further than this (s) from two poses stay unlabelled", gt=0)
    lever_x: float = param(float("nan"), "tag position in the pose frame, x forward (m); NaN = manifest", finite=False)
    lever_y: float = param(float("nan"), "tag position in the pose frame, y left (m); NaN = manifest, else 0", finite=False)
    assign: str = param("boundary", "boundary: a sample in no state's square is unlabelled; nearest: nearest state",
                        choices=("boundary", "nearest"))
    fill: bool = param(False, "also cover the layout polygon where the path never went")


@dataclass
class GridParams(StateEditParams):
    """Parameters of the ``grid`` states plugin."""

    size: float = param(0.6, "cell side (m)", gt=0)
    max_gap: float = param(1.0, "RSS samples further than this (s) from two poses stay unlabelled", gt=0)
    lever_x: float = param(float("nan"), "tag position in the pose frame, x forward (m); NaN = manifest", finite=False)
    lever_y: float = param(float("nan"), "tag position in the pose frame, y left (m); NaN = manifest, else 0", finite=False)
    fill: bool = param(False, "also cover the layout polygon's unvisited cells")


class BufferStates:
    """States plugin ``buffer``: the H4LO buffer algorithm."""

    name = "buffer"
    api_version = 1
    Params = BufferParams

    def run(self, session, params: BufferParams, progress=lambda d, t: None):
        return self.run_many([session], params, progress)[0]

    def run_many(self, sessions: list, params: BufferParams, progress=lambda d, t: None) -> list:
        """One state set shared by several sessions (same building frame); a result per session."""
        return label_sessions(sessions, "buffer", params.size, params.buffer, params.assign,
                              (params.lever_x, params.lever_y), params.max_gap, progress, params.fill, params)


class GridStates:
    """States plugin ``grid``: regular square cells."""

    name = "grid"
    api_version = 1
    Params = GridParams

    def run(self, session, params: GridParams, progress=lambda d, t: None):
        return self.run_many([session], params, progress)[0]

    def run_many(self, sessions: list, params: GridParams, progress=lambda d, t: None) -> list:
        """One grid shared by several sessions; a result per session."""
        return label_sessions(sessions, "grid", params.size, 0.0, "boundary",
                              (params.lever_x, params.lever_y), params.max_gap, progress, params.fill, params)

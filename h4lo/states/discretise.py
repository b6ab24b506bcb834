"""States from a path, on arrays: a path cut into states by a plugin's :class:`Cutting` (its
centres: the H4LO buffer algorithm in :mod:`h4lo.states.buffer`, regular cells in
:mod:`h4lo.states.grid`), filling a layout polygon, the adjacency of states and the assignment of
points to states.

A state is a square of side ``size`` (its hard boundary) centred at ``(x, y)`` on one floor.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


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


@dataclass(frozen=True)
class Cutting:
    """How a states plugin cuts a path into square states of side ``size``."""

    method: str                                   # the plugin's name, recorded in states.json
    size: float                                   # side of a state's square hard boundary (m)
    centres: Callable[[np.ndarray], np.ndarray]   # one floor's path (N, 2) -> state centres (S, 2)
    reach: float          # a path point within this Chebyshev distance of a centre belongs to it
    touch: float          # states on one floor whose centres are this close are adjacent
    aligned_fill: bool    # fill states on cells aligned to the origin (else to the layout's corner)
    label_reach: float    # an RSS sample farther than this from every centre stays unlabelled


def make_states(xy: np.ndarray, floor: np.ndarray, cutting: Cutting,
                fill_polygon: np.ndarray | None = None) -> tuple[StateSet, np.ndarray]:
    """States from a path (per floor) and the state of every path point (-1 = none).

    With ``fill_polygon`` (the layout of the lowest floor), the polygon's area the path never
    reached is covered with further states (spacing ``2 * reach``); they follow the path states."""
    xy = np.asarray(xy, dtype=np.float64)
    floor = np.asarray(floor, dtype=np.int64)
    ok = np.isfinite(xy).all(axis=1)
    centres, floors = [], []
    for f in np.unique(floor[ok]):
        c = cutting.centres(xy[ok & (floor == f)])
        centres.append(c)
        floors.append(np.full(len(c), f))
    st = StateSet(np.concatenate(centres) if centres else np.empty((0, 2)),
                  np.concatenate(floors) if floors else np.empty(0, np.int64), cutting.size,
                  np.empty((0, 2), np.int64))
    path_states = assign(xy, floor, st, cutting.reach)
    st.n_path = len(st)
    if fill_polygon is not None and len(st):
        f0 = int(st.floor.min())
        extra = fill_centres(np.asarray(fill_polygon, float), st.centres[st.floor == f0], 2.0 * cutting.reach,
                             cutting.reach, aligned=cutting.aligned_fill)
        st.centres = np.vstack([st.centres, extra])
        st.floor = np.r_[st.floor, np.full(len(extra), f0)]
    st.adjacency = adjacency(st, path_states, cutting.touch)
    return st, path_states

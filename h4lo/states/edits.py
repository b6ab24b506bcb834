"""A surveyor's edits of the states: split one in two, merge two, exclude one.

Each edit names its states by a point (building frame, metres) and a floor, not by id: ids change
when the poses do, points stay where the surveyor saw the state. The states plugins apply them
after making the states, in the order split, merge, exclude (parameters ``split``, ``merge``,
``exclude``), so ``h4lo run`` reproduces what the workbench did.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.params import Params, param
from h4lo.states.discretise import StateSet, adjacency, assign

SPLIT_FIELDS = 4    # x, y, floor, angle_deg: the line through (x, y) at that angle divides the state
MERGE_FIELDS = 5    # x1, y1, x2, y2, floor: the state at the second point joins the one at the first
EXCLUDE_FIELDS = 3  # x, y, floor: the state there is dropped (its samples are unlabelled)


def check_edits(split: list, merge: list, exclude: list) -> None:
    """ValueError("expected ...") unless every edit has its number of finite values."""
    for name, items, n in (("split", split, SPLIT_FIELDS), ("merge", merge, MERGE_FIELDS),
                           ("exclude", exclude, EXCLUDE_FIELDS)):
        for item in items:
            if len(item) != n or not np.isfinite(np.asarray(item, float)).all():
                raise ValueError(f"expected each {name} edit to be {n} numbers, got {item!r}")


@dataclass
class StateEditParams(Params):
    """A surveyor's edits of the states, each naming its states by a point (building metres) and a
    floor."""

    split: list[list[float]] = param([], "states to split: [x, y, floor, angle_deg] (the line through x, y)")
    merge: list[list[float]] = param([], "states to merge: [x1, y1, x2, y2, floor] (the second joins the first)")
    exclude: list[list[float]] = param([], "states to drop: [x, y, floor] (their samples are unlabelled)")

    def check(self) -> None:
        check_edits(self.split, self.merge, self.exclude)

    def any(self) -> bool:
        """Whether there is an edit at all."""
        return bool(self.split or self.merge or self.exclude)


@dataclass
class EditResult:
    """Edited state centres and floors, the states kept (ids before these edits), the map from
    those ids to the final ids (-1 = excluded) and how many edits found no state at their point."""

    centres: np.ndarray
    floor: np.ndarray
    kept: np.ndarray
    final_id: np.ndarray
    unmatched: int


def state_at(centres: np.ndarray, floor: np.ndarray, x: float, y: float, f: int, reach: float) -> int:
    """The state whose square (Chebyshev ``reach``) holds ``(x, y)`` on floor ``f``, nearest
    first; -1 when none."""
    on = np.flatnonzero(floor == int(f))
    if not len(on):
        return -1
    d = np.max(np.abs(centres[on] - [x, y]), axis=1)
    best = int(np.argmin(d))
    return int(on[best]) if d[best] <= reach + 1e-9 else -1


def split_states(centres: np.ndarray, floor: np.ndarray, path_xy: np.ndarray, path_state: np.ndarray,
                 size: float, reach: float, splits: list) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Each split state keeps one side of its line and a new state (appended) takes the other; the
    two centres are the means of the state's path points on each side (``size/4`` either side of
    the line when a side has none). Returns centres, floors, the original state each comes from
    and the number of unmatched splits."""
    centres, floor = centres.copy(), floor.copy()
    parent = np.arange(len(centres))
    unmatched = 0
    for x, y, f, deg in splits:
        s = state_at(centres, floor, x, y, f, reach)
        if s < 0:
            unmatched += 1
            continue
        normal = np.array([-np.sin(np.radians(deg)), np.cos(np.radians(deg))])
        pts = path_xy[path_state == s]
        side = (pts - [x, y]) @ normal > 0
        halves = []
        for keep, sign in ((side, 1.0), (~side, -1.0)):
            halves.append(pts[keep].mean(axis=0) if keep.any() else np.array([x, y]) + sign * normal * size / 4)
        centres[s] = halves[0]
        centres = np.vstack([centres, halves[1]])
        floor = np.r_[floor, floor[s]]
        parent = np.r_[parent, parent[s]]
    return centres, floor, parent, unmatched


def merge_and_exclude(centres: np.ndarray, floor: np.ndarray, path_state: np.ndarray, reach: float,
                      merge: list, exclude: list) -> EditResult:
    """Final ids after the merges (the second state's samples join the first, whose centre moves to
    the pose-weighted mean of both) and the exclusions, renumbered in order."""
    n = len(centres)
    owner = np.arange(n)
    centres = centres.copy()
    weight = np.bincount(path_state[path_state >= 0], minlength=n).astype(float) + 1e-9
    unmatched = 0
    for x1, y1, x2, y2, f in merge:
        a, b = (state_at(centres, floor, px, py, f, reach) for px, py in ((x1, y1), (x2, y2)))
        a, b = (owner[a] if a >= 0 else -1), (owner[b] if b >= 0 else -1)
        if a < 0 or b < 0 or a == b:
            unmatched += 1
            continue
        centres[a] = (centres[a] * weight[a] + centres[b] * weight[b]) / (weight[a] + weight[b])
        weight[a] += weight[b]
        owner[owner == b] = a
    alive = owner == np.arange(n)
    for x, y, f in exclude:
        s = state_at(np.where(alive[:, None], centres, np.inf), floor, x, y, f, reach)
        if s < 0:
            unmatched += 1
            continue
        alive[s] = False
        owner[owner == s] = -1
    new_id = np.full(n, -1)
    new_id[alive] = np.arange(int(alive.sum()))
    final = np.where(owner >= 0, new_id[np.maximum(owner, 0)], -1)
    return EditResult(centres[alive], floor[alive], np.flatnonzero(alive), final, unmatched)


def remap(ids: np.ndarray, final_id: np.ndarray) -> np.ndarray:
    """State ids (-1 kept) through ``final_id``."""
    ids = np.asarray(ids)
    return np.where(ids >= 0, final_id[np.maximum(ids, 0)], -1)


@dataclass
class EditedStates:
    """A state set after the edits: the set and the state of every path point, the set samples are
    assigned to (after the splits) with the map from its ids to the edited ids, and the number of
    edits that found no state."""

    states: StateSet
    path_states: np.ndarray
    by_split: StateSet
    final_id: np.ndarray
    unmatched: int


def apply_state_edits(st: StateSet, path_states: np.ndarray, xy: np.ndarray, floor: np.ndarray, reach: float,
                      touch: float, edits: StateEditParams) -> EditedStates:
    """The surveyor's ``edits`` on a state set ``st`` cut from the path ``xy``, ``floor``
    (``reach``: a point's distance to its state's centre; ``touch``: adjacency)."""
    kinds = np.array(["path" if st.n_path < 0 or i < st.n_path else "fill" for i in range(len(st))], dtype=object)
    centres, floors, parent, unmatched = split_states(st.centres, st.floor, xy, path_states, st.size, reach,
                                                      edits.split)
    by_split = StateSet(centres, floors, st.size, np.empty((0, 2), np.int64))
    split_path = assign(xy, floor, by_split, reach)
    result = merge_and_exclude(centres, floors, split_path, reach, edits.merge, edits.exclude)
    edited_path = remap(split_path, result.final_id)
    edited = StateSet(result.centres, result.floor, st.size, np.empty((0, 2), np.int64),
                      kind=kinds[parent[result.kept]])
    edited.adjacency = adjacency(edited, edited_path, touch)
    return EditedStates(edited, edited_path, by_split, result.final_id, unmatched + result.unmatched)

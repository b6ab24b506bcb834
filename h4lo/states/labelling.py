"""One state set over the walks of several sessions of a building, and each session's RSS samples
labelled with it: the shared body of the states plugins that cut the path into squares
(``buffer``, ``grid``; see :class:`PathStates`)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Iterator

import numpy as np

from h4lo.errors import H4loError
from h4lo.frame import building_pose
from h4lo.params import param
from h4lo.rooms import room_names, rooms
from h4lo.stage import PluginBase, Progress, StageResult, no_progress
from h4lo.states.discretise import Cutting, assign, make_states
from h4lo.states.edits import StateEditParams, apply_state_edits, remap
from h4lo.states.files import states_json
from h4lo.states.inputs import TagParams, session_paths, tag_levers, tag_path
from h4lo.tables import format_csv_table

if TYPE_CHECKING:
    from h4lo.session import Session


def layout_polygon(session) -> np.ndarray:
    """The session's wall polygon (``streams/layout.csv``) in the building frame."""
    from h4lo.geometry import transform_points
    from h4lo.tables import read_csv_table

    path = session.resolve("streams/layout.csv")
    if not path.is_file():
        raise H4loError(f"{path}: no layout polygon; 'fill' needs streams/layout.csv (x, y)")
    t = read_csv_table(path, required=("x", "y"))
    if len(t["x"]) < 3:
        raise H4loError(f"{path}: expected a polygon of at least 3 points")
    return transform_points(building_pose(session), np.column_stack([t["x"], t["y"]]))


def label_sessions(sessions: list[Session], cutting: Cutting, params: LabelParams,
                   progress: Progress = no_progress) -> Iterator[StageResult]:
    """One state set for all ``sessions`` (their paths walked in order, cut by ``cutting``) and,
    per session in order, a StageResult with ``states.json`` and ``labels.csv``. With
    ``params.fill``, the first session's layout polygon is covered with states where the paths
    never went; the surveyor's edits (split, merge, exclude) are applied next, and each state takes
    the name of the first session's room its centre lies in.

    Two passes keep memory bounded over hundreds of sessions: the paths (poses only) make the
    states, then each session's RSS is read, labelled and yielded before the next is read."""
    levers = tag_levers(sessions, params)
    total = 2 * len(sessions) + 1
    xy_parts, floor_parts, connector_parts, known = [], [], [], False
    for i, (s, lever) in enumerate(zip(sessions, levers)):
        xy, floor, connector = tag_path(s, lever)
        known |= connector is not None
        xy_parts += [xy, np.full((1, 2), np.nan)]  # a gap between sessions: no state spans two walks
        floor_parts += [floor, np.full(1, -1)]
        connector_parts += [np.full(len(floor), "", dtype=object) if connector is None else connector, [""]]
        progress(i + 1, total)
    xy, fl = np.concatenate(xy_parts), np.concatenate(floor_parts)
    conn = np.concatenate(connector_parts).astype(object) if known else None  # kinds of floor change
    del xy_parts, floor_parts, connector_parts
    st, path_states = make_states(xy, fl, cutting, layout_polygon(sessions[0]) if params.fill else None, conn)
    if len(st) == 0:
        raise H4loError(f"{sessions[0].path}: the poses give no states (empty trajectory?)")
    by_assign, final_id, unmatched = st, None, 0
    if params.any():
        edited = apply_state_edits(st, path_states, xy, fl, cutting.reach, cutting.touch, params)
        st, path_states, by_assign, final_id, unmatched = (edited.states, edited.path_states, edited.by_split,
                                                           edited.final_id, edited.unmatched)
    del xy, fl
    st.room = room_names(rooms(sessions[0]), st.centres, st.floor)
    n_poses = np.bincount(path_states[path_states >= 0], minlength=len(st))
    names = [str(x.manifest.get("name")) for x in sessions]
    shape = {"states": len(st), "edges": int(len(st.adjacency)), "floors": int(len(np.unique(st.floor))),
             "connectors": int(np.isin(st.kinds(), ("stairs", "lift")).sum())}  # the same for every session
    for i, (s, lever) in enumerate(zip(sessions, levers)):
        p = session_paths(s, lever, params.max_gap)
        lab = assign(p.rss_xy, p.rss_floor, by_assign, cutting.label_reach)
        if final_id is not None:
            lab = remap(lab, final_id)
        cols = p.labels(lab)
        lab = cols["state"]
        n_samples = np.bincount(lab[lab >= 0], minlength=len(st))
        unl = int(np.sum(lab < 0))
        extra = {"method": cutting.method, **p.about(), "sessions": names}
        summary = {**shape, "samples": int(len(lab)), "labelled": int(len(lab) - unl), "unlabelled": unl,
                   "unlabelled_no_pose": int(np.sum(~p.rss_valid))}
        if params.any():
            summary["edits_unmatched"] = unmatched
        progress(len(sessions) + i + 1, total)
        yield StageResult(files={"states.json": states_json(st, n_samples, n_poses, unl, extra),
                                 "labels.csv": format_csv_table(cols)}, summary=summary)
    progress(total, total)


@dataclass
class LabelParams(TagParams, StateEditParams):
    """The parameters every path-states plugin has: where the tag was, when a sample has a pose
    (:class:`TagParams`), the surveyor's edits (:class:`StateEditParams`) and whether the layout
    is filled."""

    fill: bool = param(False, "also cover the layout polygon where the path never went")


class PathStates(PluginBase):
    """Base of the states plugins that cut the walked path into square states.

    A subclass declares its ``name`` (a class keyword), sets ``Params`` (a :class:`LabelParams`)
    and says how it cuts in :meth:`cutting`; labelling the sessions' RSS samples is shared."""

    name: ClassVar[str]
    Params: ClassVar[type[LabelParams]]

    def cutting(self, params: Any) -> Cutting:
        """How these parameters cut a path into states."""
        raise NotImplementedError

    def run_many(self, sessions: list[Session], params: Any, progress: Progress = no_progress) -> Iterator[StageResult]:
        """One state set shared by ``sessions`` (one building frame); a result per session, in order."""
        return label_sessions(sessions, self.cutting(params), params, progress)

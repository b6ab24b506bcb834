"""What every states plugin reads from its sessions, done once for all of them: the path of the
wearer's tag and the RSS samples placed on it.

- on the session clock: the RSS rows come through :func:`h4lo.rss.read_rss` (a gateway or
  wearable clock's offset applied, estimated when unknown);
- in the building frame: the poses go through :func:`h4lo.frame.to_building` (``[frame]``), and
  the sessions are checked to share one frame (:func:`h4lo.frame.require_one_frame`);
- at the tag, not the helmet: the lever arm of the parameters or the manifest
  (:mod:`h4lo.lever_arm`);
- only where a pose is near: a sample more than ``max_gap`` seconds from two poses has none.

A plugin calls :func:`tag_paths` with its parameters (a :class:`TagParams`), cuts the paths into
states, and writes each session's labels with :meth:`SessionPaths.labels`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from h4lo.floors.files import CHANGES, read_floor_changes
from h4lo.frame import frame_id, require_one_frame, to_building
from h4lo.geometry import interpolate_poses
from h4lo.lever_arm import apply_lever_arm, tag_lever_arm
from h4lo.params import Params, param
from h4lo.rss import read_rss
from h4lo.stage import Progress, no_progress

if TYPE_CHECKING:
    from h4lo.session import Session


@dataclass
class TagParams(Params):
    """Where the tag was and when a sample has a pose: the parameters every states plugin needs."""

    max_gap: float = param(1.0, "RSS samples further than this (s) from two poses stay unlabelled", gt=0)
    lever_x: float = param(float("nan"), "tag position in the pose frame, x forward (m); NaN = manifest", finite=False)
    lever_y: float = param(float("nan"), "tag position in the pose frame, y left (m); NaN = manifest, else 0", finite=False)


@dataclass
class SessionPaths:
    """One session's tag path and its RSS rows placed on it (session clock, building frame)."""

    path_xy: np.ndarray  # (P, 2) the tag at every pose
    path_floor: np.ndarray  # (P,) floor index of every pose
    path_connector: np.ndarray | None  # (P,) "stairs", "lift" or "" per pose; None: floor changes unknown
    rss: dict  # the RSS rows (t ap tag rssi ...), t on the session clock
    rss_xy: np.ndarray  # (N, 2) the tag at every RSS sample (NaN without a pose)
    rss_floor: np.ndarray  # (N,) floor index at every RSS sample
    rss_valid: np.ndarray  # (N,) whether the sample has a pose within max_gap
    clock: dict  # how the RSS clock was put on the session clock
    frame: str = ""  # the building frame (``[frame].reference`` or ``own:<name>``)
    lever: tuple[float, float] = (0.0, 0.0)  # the tag in the pose frame (x forward, y left)

    def labels(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """The columns of ``labels.csv`` (:data:`h4lo.states.files.LABEL_COLUMNS`) for a state per
        RSS sample; a sample without a pose gets state -1 and floor -1."""
        state = np.where(self.rss_valid, np.asarray(state), -1)
        return {"t": self.rss["t"], "ap": self.rss["ap"], "tag": self.rss["tag"], "rssi": self.rss["rssi"],
                "x": self.rss_xy[:, 0], "y": self.rss_xy[:, 1],
                "floor": np.where(self.rss_valid, self.rss_floor, -1), "state": state}

    def about(self) -> dict[str, Any]:
        """What ``states.json`` records of how the samples were placed."""
        return {"frame": self.frame, "lever_arm": list(self.lever), "rss_clock": self.clock,
                "unlabelled_no_pose": int(np.sum(~self.rss_valid))}


def tag_path(session: Session, lever: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The tag's path ``(P, 2)`` in the building frame, the floor of every pose and the kind of
    floor change under way at each (:func:`connectors`) — poses only: no RSS read, for a first pass
    over many sessions."""
    traj = session.poses()
    return _path(session, traj, to_building(session, traj.poses), lever)


def _path(session: Session, traj, poses: np.ndarray, lever: tuple[float, float]):
    """The tag at every pose (``poses``: the trajectory in the building frame), its floor and the
    kind of floor change under way."""
    return apply_lever_arm(poses, lever), session.floor_of(traj.z), connectors(session, traj.t)


def session_paths(session: Session, lever: tuple[float, float], max_gap: float) -> SessionPaths:
    """Tag path and RSS positions of a session, on the session clock and in the building frame."""
    traj = session.poses()
    poses = to_building(session, traj.poses)
    rss, clock_report = read_rss(session)
    t = rss["t"]
    at, valid = interpolate_poses(traj.t, poses, t, max_gap)
    z = np.interp(t, traj.t, traj.z) if len(traj) else np.zeros(len(t))
    xy = np.full((len(t), 2), np.nan)
    if valid.any():
        xy[valid] = apply_lever_arm(at[valid], lever)
    return SessionPaths(*_path(session, traj, poses, lever), rss, xy,
                        session.floor_of(z) if len(z) else np.zeros(0, np.int64), valid, clock_report,
                        frame_id(session), lever)


def connectors(session: Session, t: np.ndarray) -> np.ndarray | None:
    """The kind of floor change (``stairs``, ``lift``; ``""`` for none) under way at each time
    ``t``, from the poses stage's ``floor_changes.csv``; None when it wrote none."""
    path = session.derived_dir("poses") / CHANGES
    if not path.is_file():
        return None
    out = np.full(len(t), "", dtype=object)
    for change in read_floor_changes(path):
        out[(t >= change.t) & (t <= change.t_end)] = change.kind
    return out


def tag_levers(sessions: list[Session], params: TagParams) -> list[tuple[float, float]]:
    """The lever arm of every session (that of ``params``, else its manifest's), after checking
    that the sessions share one building frame."""
    require_one_frame(sessions)
    return [tag_lever_arm(session, params.lever_x, params.lever_y) for session in sessions]


def tag_paths(sessions: list[Session], params: TagParams, progress: Progress = no_progress) -> list[SessionPaths]:
    """:func:`session_paths` of every session, with the lever arms of :func:`tag_levers`."""
    paths = []
    for i, (session, lever) in enumerate(zip(sessions, tag_levers(sessions, params))):
        paths.append(session_paths(session, lever, params.max_gap))
        progress(i + 1, len(sessions))
    return paths

"""States plugin ``kmeans``: k-means clusters of the walked positions as location states."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from scipy.cluster.vq import kmeans2

from h4lo.errors import H4loError
from h4lo.params import Params, param
from h4lo.stage import API_VERSION, Progress, StageResult
from h4lo.session import Session
from h4lo.tables import format_csv_table


@dataclass
class KMeansParams(Params):
    """Parameters of the k-means states plugin."""

    k: int = param(20, "number of states per floor", ge=2)
    seed: int = param(0, "seed of the k-means initialisation")


class KMeansStates:
    """Location states as k-means clusters of the poses, per floor."""

    name = "kmeans"
    api_version = API_VERSION
    Params = KMeansParams

    def run_many(self, sessions: list[Session], params: KMeansParams, progress: Progress) -> list[StageResult]:
        """Cluster the poses of every session into one state set; label each session's RSS samples."""
        trajs = [s.poses() for s in sessions]
        xy = np.concatenate([t.xy for t in trajs])
        floors = np.concatenate([s.floor_of(t.z) for s, t in zip(sessions, trajs)])
        if len(xy) < params.k:
            raise H4loError(f"{sessions[0].path}: {len(xy)} poses cannot make {params.k} states")
        centres, pose_state, pose_floor = [], np.empty(len(xy), dtype=int), []
        for floor in np.unique(floors):
            mask = floors == floor
            k = min(params.k, int(mask.sum()))
            c, assign = kmeans2(xy[mask], k, minit="++", seed=params.seed)
            pose_state[mask] = assign + len(centres)
            centres.extend(c)
            pose_floor.extend([int(floor)] * k)
        centres = np.array(centres)
        spread = np.array([np.sqrt(np.mean(np.sum((xy[pose_state == s] - centres[s]) ** 2, axis=1)))
                           if np.any(pose_state == s) else 0.0 for s in range(len(centres))])
        bounds = np.cumsum([0] + [len(t) for t in trajs])
        results = []
        for i, (session, traj) in enumerate(zip(sessions, trajs)):
            own_state, own_floor = pose_state[bounds[i]:bounds[i + 1]], floors[bounds[i]:bounds[i + 1]]
            results.append(self._label(session, traj, own_state, own_floor, centres, spread, pose_floor))
            progress(i + 1, len(sessions))
        return results

    @staticmethod
    def _label(session: Session, traj, pose_state: np.ndarray, floors: np.ndarray, centres: np.ndarray,
               spread: np.ndarray, pose_floor: list[int]) -> StageResult:
        """states.json and labels.csv of one session: each RSS sample takes its nearest pose's state."""
        rss = session.read_table("rss")
        nearest = np.clip(np.searchsorted(traj.t, rss["t"]), 0, len(traj) - 1)
        state = pose_state[nearest]
        changes = np.flatnonzero(np.diff(pose_state))
        pairs = {tuple(sorted((int(pose_state[i]), int(pose_state[i + 1])))) for i in changes}
        counts = np.bincount(state, minlength=len(centres))
        states = [{"id": s, "x": float(centres[s, 0]), "y": float(centres[s, 1]), "size": float(2 * spread[s]),
                   "floor": pose_floor[s], "n_samples": int(counts[s]),
                   "n_poses": int(np.sum(pose_state == s))} for s in range(len(centres))]
        labels = {"t": rss["t"], "ap": rss["ap"], "tag": rss["tag"], "rssi": rss["rssi"],
                  "x": traj.xy[nearest, 0], "y": traj.xy[nearest, 1], "floor": floors[nearest], "state": state}
        document = {"states": states, "adjacency": sorted(map(list, pairs)), "unlabelled": 0}
        return StageResult({"states.json": json.dumps(document, indent=1), "labels.csv": format_csv_table(labels)},
                           {"states": len(states), "adjacent_pairs": len(pairs)})

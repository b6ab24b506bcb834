"""States plugin ``kmeans``: k-means clusters of the walked positions as location states."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from scipy.cluster.vq import kmeans2

from h4lo.errors import H4loError
from h4lo.params import param
from h4lo.session import Session
from h4lo.stage import API_VERSION, Progress, StageResult
from h4lo.states.inputs import SessionPaths, TagParams, tag_paths
from h4lo.tables import format_csv_table


@dataclass
class KMeansParams(TagParams):
    """Parameters of the k-means states plugin (with ``max_gap``, ``lever_x``, ``lever_y`` of
    :class:`h4lo.states.inputs.TagParams`)."""

    k: int = param(20, "number of states per floor", ge=2)
    seed: int = param(0, "seed of the k-means initialisation")


class KMeansStates:
    """Location states as k-means clusters of the tag's path, per floor."""

    name = "kmeans"
    api_version = API_VERSION
    Params = KMeansParams

    def run_many(self, sessions: list[Session], params: KMeansParams, progress: Progress) -> list[StageResult]:
        """Cluster the tag paths of every session into one state set; label each session's RSS samples."""
        # the tag's path and RSS samples on the session clock, in the building frame, at the lever arm
        paths = tag_paths(sessions, params)
        xy = np.concatenate([p.path_xy for p in paths])
        floors = np.concatenate([p.path_floor for p in paths])
        if len(xy) < params.k:
            raise H4loError(f"{sessions[0].path}: {len(xy)} poses cannot make {params.k} states")
        centres, pose_state, state_floor = [], np.empty(len(xy), dtype=int), []
        for floor in np.unique(floors):
            mask = floors == floor
            k = min(params.k, int(mask.sum()))
            c, assign = kmeans2(xy[mask], k, minit="++", seed=params.seed)
            pose_state[mask] = assign + len(centres)
            centres.extend(c)
            state_floor.extend([int(floor)] * k)
        centres, state_floor = np.array(centres), np.array(state_floor)
        spread = np.array([np.sqrt(np.mean(np.sum((xy[pose_state == s] - centres[s]) ** 2, axis=1)))
                           if np.any(pose_state == s) else 0.0 for s in range(len(centres))])
        bounds = np.cumsum([0] + [len(p.path_xy) for p in paths])
        results = []
        for i, p in enumerate(paths):
            own = pose_state[bounds[i]:bounds[i + 1]]
            results.append(self._label(p, own, centres, spread, state_floor, np.bincount(pose_state, minlength=len(centres))))
            progress(i + 1, len(sessions))
        return results

    @staticmethod
    def _label(p: SessionPaths, pose_state: np.ndarray, centres: np.ndarray, spread: np.ndarray,
               state_floor: np.ndarray, n_poses: np.ndarray) -> StageResult:
        """states.json and labels.csv of one session: each RSS sample takes the nearest state of its floor."""
        distance = np.linalg.norm(np.nan_to_num(p.rss_xy)[:, None, :] - centres[None, :, :], axis=2)
        distance[p.rss_floor[:, None] != state_floor[None, :]] = np.inf
        labels = p.labels(np.argmin(distance, axis=1) if len(centres) else np.full(len(p.rss_xy), -1))
        state = labels["state"]
        changes = np.flatnonzero(np.diff(pose_state))
        pairs = {tuple(sorted((int(pose_state[i]), int(pose_state[i + 1])))) for i in changes}
        counts = np.bincount(state[state >= 0], minlength=len(centres))
        states = [{"id": s, "x": float(centres[s, 0]), "y": float(centres[s, 1]), "size": float(2 * spread[s]),
                   "floor": int(state_floor[s]), "n_samples": int(counts[s]), "n_poses": int(n_poses[s])}
                  for s in range(len(centres))]
        document = {"states": states, "adjacency": sorted(map(list, pairs)), "unlabelled": int(np.sum(state < 0)),
                    **p.about()}
        return StageResult({"states.json": json.dumps(document, indent=1), "labels.csv": format_csv_table(labels)},
                           {"states": len(states), "adjacent_pairs": len(pairs)})

"""Global SLAM shared by the poses plugins: loop closure against finished submaps and a sparse
pose graph with a robust loss.

``close_loops_and_optimise`` takes the poses of any front end (the ``grid`` plugin's local SLAM or
KISS-ICP) with the scans, builds submaps from them (or reuses the front end's), walks the nodes in
time order and, every ``loop_every`` nodes, searches the finished submaps built near the current
estimate (nearest first, at most ``loop_max_per_query`` loops) by branch-and-bound; a match whose
score reaches ``loop_min_score`` and whose correction the front end's drift can explain becomes a
loop edge. The graph (one node per scan with the front end's motion between them, and the loop
edges) is solved on key nodes by Gauss-Newton with a Huber loss on loop edges, every
``optimise_every`` nodes and at the end; loops that still disagree with the solution are pruned.
The nodes not yet optimised follow the last optimised one rigidly, so later searches start from
corrected poses. The occupancy map is rebuilt from the final poses.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field, fields

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from h4lo.geometry import compose, inverse, relative, transform_points, wrap_angle
from h4lo.slam.grid import adaptive_voxel_filter
from h4lo.slam.mapping import OccupancyMap, build_map
from h4lo.slam.matcher import Pyramid, refine, search
from h4lo.slam.submaps import Submap, SubmapBuilder


PRUNE_ROUNDS = 8  # rounds of dropping the worst loops in one optimisation at most
REJECT_SPAN_S = 2.0  # a rejected loop also rejects that submap for the scans this close in time (s):
                     # the neighbouring searches see the same aliased place


@dataclass
class BackendParams:
    """Parameters of loop closure and pose-graph optimisation (all have defaults)."""

    close_loops: bool = True          # search loop closures (False: only the graph and the map)
    resolution: float = 0.05          # submap cell size (m) when the back end builds submaps
    submap_scans: int = 60            # scans per submap (each submap ends up with twice as many)
    loop_voxel: float = 0.1           # voxel filter of the scan points used for loop search (m) ...
    loop_max_points: int = 150        # ... grown until at most this many points remain
    loop_every: int = 5               # search loop closures for every n-th node
    loop_linear_window: float = 4.0   # half-size of the search window (m)
    loop_angular_window_deg: float = 30.0  # half-size of the angular search window (deg)
    loop_angular_step_deg: float = 0.5  # coarsest angular step of that search (refined afterwards)
    loop_beam: int = 128              # candidates kept per level of the branch-and-bound search
    loop_min_score: float = 0.60      # minimum match score of a loop closure (mean probability)
    loop_max_distance: float = 3.0    # only submaps built along a path this close to the node's estimate (m)
    loop_skip_recent: int = 2         # skip the submaps containing the last n*submap_scans nodes
    loop_recheck_distance: float = 2.5  # after a loop to a submap, search it again only this much path later (m)
    loop_max_correction: float = 0.5  # a loop may move its node at most this far (m) ...
    loop_drift: float = 0.08          # ... plus this fraction of the path since the submap (front-end drift)
    drift_through_loops: bool = False  # that path may run through one kept loop tying the submap to an
                                      # earlier node (kiss-icp: True; grid's ACES 0.0356 -> 0.0399 m with it)
    window_from_drift: bool = False   # search only as far as the drift gate allows (kiss-icp: True)
    optimise_every: int = 90          # optimise after this many nodes when there are new loops ...
    correction_distance: float = 0.3  # ... or at once when a loop moves its node this far (m) ...
    correction_angle_deg: float = 3.0  # ... or turns it this much (deg)
    odometry_sigma_xy: float = 0.02   # std of consecutive-scan edges (m)
    odometry_sigma_yaw_deg: float = 0.5
    loop_sigma_xy: float = 0.05       # std of loop edges (m)
    loop_sigma_yaw_deg: float = 1.0
    huber: float = 2.0                # Huber threshold on whitened loop residuals (sigmas)
    loop_prune: float = 4.0           # after an optimisation, drop loops whose residual exceeds this (sigmas; 0: none)
    prune_after: float = 0.0          # ... once the path has grown this much past the loop (m; the final
                                      # optimisation judges all loops)
    iterations: int = 20              # Gauss-Newton iterations per optimisation (maximum)
    map_resolution: float = 0.05      # cell size of the output occupancy map (m)
    pyramid_cache: int = 16           # finished-submap pyramids kept in memory
    graph_stride: int = 10            # solve the graph on every n-th node (and the loops' ends); 1: every node
    loop_max_per_query: int = 3       # stop searching a node's submaps (nearest first) after this many loops (0: all)
    rejected_loops: list = field(default_factory=list)  # [t_submap, t_scan] pairs a user rejected (times of
                                      # the loop's submap anchor and scan, as in graph.json): no loop from that
                                      # submap to a scan within REJECT_SPAN_S of t_scan is made

    def __post_init__(self) -> None:
        positive = ["resolution", "loop_voxel", "loop_linear_window", "loop_angular_window_deg",
                    "loop_max_distance", "odometry_sigma_xy", "odometry_sigma_yaw_deg",
                    "loop_sigma_xy", "loop_sigma_yaw_deg", "huber", "map_resolution", "loop_max_correction"]
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"expected {name} > 0, got {getattr(self, name)!r}")
        if self.loop_max_per_query < 0:
            raise ValueError(f"expected loop_max_per_query >= 0, got {self.loop_max_per_query!r}")
        for name in ["submap_scans", "loop_every", "optimise_every", "iterations", "pyramid_cache", "loop_max_points",
                     "loop_beam", "graph_stride"]:
            if int(getattr(self, name)) < 1:
                raise ValueError(f"expected {name} >= 1, got {getattr(self, name)!r}")
        if not (self.loop_recheck_distance >= 0 and self.loop_prune >= 0 and self.prune_after >= 0):
            raise ValueError(f"expected loop_recheck_distance, loop_prune and prune_after >= 0, got "
                             f"{self.loop_recheck_distance!r}, {self.loop_prune!r}, {self.prune_after!r}")
        if not 0 < self.loop_min_score < 1:
            raise ValueError(f"expected 0 < loop_min_score < 1, got {self.loop_min_score!r}")
        if self.loop_skip_recent < 0:
            raise ValueError(f"expected loop_skip_recent >= 0, got {self.loop_skip_recent!r}")
        try:
            pairs = np.array(self.rejected_loops, dtype=float).reshape(-1, 2)
        except (TypeError, ValueError):
            raise ValueError(f"expected rejected_loops as [t_submap, t_scan] pairs, got {self.rejected_loops!r}") from None
        if not np.isfinite(pairs).all():
            raise ValueError(f"expected finite times in rejected_loops, got {self.rejected_loops!r}")

    @classmethod
    def shared_with(cls, params: object, **overrides) -> "BackendParams":
        """The back end's parameters from a plugin's ``params``: every field of the same name, then
        ``overrides`` (for fields a plugin names otherwise); the rest keep their defaults."""
        shared = {f.name: getattr(params, f.name) for f in fields(cls) if hasattr(params, f.name)}
        return cls(**{**shared, **overrides})


@dataclass
class BackendResult:
    """Optimised poses (N, 3), the graph in the ``graph.json`` format, and the occupancy map."""

    poses: np.ndarray
    graph: dict
    occupancy: OccupancyMap
    stats: dict = field(default_factory=dict)


@dataclass
class _Edges:
    i: list[int] = field(default_factory=list)
    j: list[int] = field(default_factory=list)
    z: list[np.ndarray] = field(default_factory=list)
    score: list[float] = field(default_factory=list)
    active: list[bool] = field(default_factory=list)

    def add(self, i: int, j: int, z: np.ndarray, score: float) -> None:
        self.i.append(i)
        self.j.append(j)
        self.z.append(z)
        self.score.append(score)
        self.active.append(True)


def optimise_graph(
    x0: np.ndarray,
    ei: np.ndarray,
    ej: np.ndarray,
    z: np.ndarray,
    sqrt_info: np.ndarray,
    huber: np.ndarray | float,
    iterations: int = 20,
) -> np.ndarray:
    """Gauss-Newton on an SE(2) pose graph; node 0 is held fixed; a Huber loss with per-edge
    thresholds ``huber`` on the whitened residual (``inf``: plain least squares).

    Edge k says ``relative(x[ei[k]], x[ej[k]]) ≈ z[k]`` with per-component ``sqrt_info`` (m, 3)."""
    x = x0.copy()
    n, m = len(x), len(ei)
    if m == 0:
        return x
    rows = np.repeat(np.arange(3 * m).reshape(m, 3, 1), 6, axis=2)
    cols = np.concatenate(
        [3 * ei[:, None, None] + np.arange(3)[None, None, :], 3 * ej[:, None, None] + np.arange(3)[None, None, :]],
        axis=2,
    ).repeat(3, axis=1)
    anchor = sp.csc_matrix((np.full(3, 1e6), (np.arange(3), np.arange(3))), shape=(3 * n, 3 * n))
    for _ in range(iterations):
        xi, xj = x[ei], x[ej]
        c, s = np.cos(xi[:, 2]), np.sin(xi[:, 2])
        dx, dy = xj[:, 0] - xi[:, 0], xj[:, 1] - xi[:, 1]
        e = np.column_stack([c * dx + s * dy - z[:, 0], -s * dx + c * dy - z[:, 1],
                             wrap_angle(xj[:, 2] - xi[:, 2] - z[:, 2])])
        ew = e * sqrt_info
        norm = np.linalg.norm(ew, axis=1)
        w = np.where(norm > huber, huber / np.maximum(norm, 1e-12), 1.0)
        sw = np.sqrt(w)[:, None] * sqrt_info  # (m, 3)
        jac = np.zeros((m, 3, 6))
        jac[:, 0, 0], jac[:, 0, 1], jac[:, 0, 2] = -c, -s, -s * dx + c * dy
        jac[:, 1, 0], jac[:, 1, 1], jac[:, 1, 2] = s, -c, -c * dx - s * dy
        jac[:, 2, 2] = -1.0
        jac[:, 0, 3], jac[:, 0, 4] = c, s
        jac[:, 1, 3], jac[:, 1, 4] = -s, c
        jac[:, 2, 5] = 1.0
        jac *= sw[:, :, None]
        J = sp.csr_matrix((jac.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * m, 3 * n))
        H = (J.T @ J).tocsc() + anchor
        g = J.T @ (ew * np.sqrt(w)[:, None]).ravel()
        # H is symmetric positive definite: a symmetric ordering without pivoting is 5x faster
        # than SuperLU's default on a long survey's graph
        lu = spla.splu(H, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        step = lu.solve(-g).reshape(n, 3)
        x += step
        x[:, 2] = wrap_angle(x[:, 2])
        if np.max(np.abs(step[:, :2])) < 1e-3 and np.max(np.abs(step[:, 2])) < 1e-4:
            break
    return x


def optimise_pruned(
    x0: np.ndarray,
    ei: np.ndarray,
    ej: np.ndarray,
    z: np.ndarray,
    sqrt_info: np.ndarray,
    huber: np.ndarray,
    prunable: np.ndarray,
    prune: float,
    iterations: int = 20,
) -> tuple[np.ndarray, np.ndarray]:
    """``optimise_graph``, then drop the ``prunable`` edges whose whitened residual exceeds ``prune``
    (0: none). Returns the poses and the mask of dropped edges.

    The Huber loss bounds the pull of a wrong loop but does not remove it: loops that slid along a
    corridor keep bending the trajectory between the right ones. A wrong loop also pulls the right
    ones away from the solution, so edges are dropped in rounds, the worst first (those above half
    the largest residual), solving again after each; at the end a dropped edge that agrees with
    the solution (residual within ``prune``) is taken back."""
    x = optimise_graph(x0, ei, ej, z, sqrt_info, huber, iterations)
    dropped = np.zeros(len(ei), bool)
    if prune <= 0 or not prunable.any():
        return x, dropped

    def residuals(x: np.ndarray) -> np.ndarray:
        res = relative(x[ei], x[ej]) - z
        res[:, 2] = wrap_angle(res[:, 2])
        return np.linalg.norm(res * sqrt_info, axis=1)

    def solve(x: np.ndarray) -> np.ndarray:
        good = ~dropped
        return optimise_graph(x, ei[good], ej[good], z[good], sqrt_info[good], huber[good], iterations)

    for _ in range(PRUNE_ROUNDS):
        res = np.where(prunable & ~dropped, residuals(x), 0.0)
        worst = res.max()
        if worst <= prune:
            break
        dropped |= res > max(prune, worst / 2)
        x = solve(x)
    back = dropped & (residuals(x) <= prune) if dropped.any() else dropped
    if back.any():
        dropped &= ~back
        x = solve(x)
    return x, dropped


def _submaps_from_poses(poses: np.ndarray, scans_xy: list[np.ndarray], params: BackendParams) -> list[Submap]:
    builder = SubmapBuilder(params.resolution, params.submap_scans)
    for k, (pose, pts) in enumerate(zip(poses, scans_xy)):
        if len(pts):
            builder.insert(k, pose, transform_points(pose, pts))
    builder.finish_all()
    return builder.submaps


def close_loops_and_optimise(
    t: np.ndarray,
    poses: np.ndarray,
    scans_xy: list[np.ndarray],
    params: BackendParams | None = None,
    progress: Callable[[int, int], None] | None = None,
    submaps: list[Submap] | None = None,
) -> BackendResult:
    """Close loops over front-end ``poses`` (N, 3) with their sensor-frame scans and optimise.

    ``submaps`` (finished, in the frame of ``poses``) may be passed by a front end that already
    built them; otherwise they are built here. Returns optimised poses, graph and occupancy map.
    """
    params = params or BackendParams()
    t = np.asarray(t, float)
    poses = np.asarray(poses, float).reshape(-1, 3)
    n = len(poses)
    if len(t) != n or len(scans_xy) != n:
        raise ValueError("expected t, poses and scans_xy of the same length")
    if submaps is None:
        submaps = _submaps_from_poses(poses, scans_xy, params) if params.close_loops else []
    finished_at = {}  # node index after which a submap is complete -> submaps
    for sub in submaps:
        finished_at.setdefault(sub.nodes[-1], []).append(sub)
    odo_z = relative(poses[:-1], poses[1:]) if n > 1 else np.zeros((0, 3))
    loops = _Edges()
    cache: OrderedDict[int, object] = OrderedDict()
    est = poses.copy()
    available: list[Submap] = []
    last_opt, pending, urgent = 0, 0, False
    win_cells = int(np.ceil(params.loop_linear_window / params.resolution))
    depth = max(int(np.ceil(np.log2(2 * win_cells + 1))) - 1, 0)
    queries = rejected = 0
    refused = _refused_pairs(t, params.rejected_loops)
    closed_until: dict[int, float] = {}  # submap -> path length before which it is not searched again
    path = np.r_[0.0, np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))] if n > 1 else np.zeros(n)
    for k in range(n):
        if params.close_loops and k % params.loop_every == 0 and len(scans_xy[k]) and available:
            pts = adaptive_voxel_filter(scans_xy[k], params.loop_voxel, params.loop_max_points)
            found_here = 0
            for sub, guess in _loop_candidates(k, available, poses, est, path, closed_until, params):
                if params.loop_max_per_query and found_here >= params.loop_max_per_query:
                    break
                if (sub.anchor, k) in refused:
                    continue
                if sub.index not in cache:
                    cache[sub.index] = sub.pyramid(depth)
                    if len(cache) > params.pyramid_cache:
                        cache.popitem(last=False)
                cache.move_to_end(sub.index)
                queries += 1
                since = (_drift_path(k, sub, loops, path) if params.drift_through_loops
                         else path[k] - path[sub.nodes[-1]])
                allowed = params.loop_max_correction + params.loop_drift * since
                window = min(params.loop_linear_window, allowed) if params.window_from_drift \
                    else params.loop_linear_window
                match = _match_loop(cache[sub.index], sub, pts, scans_xy[k], guess, window, params)
                if match is None:
                    continue
                pose, score = match
                correction = np.hypot(*(pose[:2] - guess[:2]))
                if correction > allowed:
                    rejected += 1  # more than the front end can have drifted: an aliased place
                    continue
                found_here += 1
                closed_until[sub.index] = path[k] + params.loop_recheck_distance
                loops.add(sub.anchor, k, relative(poses[sub.anchor], pose), score)
                pending += 1
                if correction > params.correction_distance or \
                        abs(wrap_angle(pose[2] - guess[2])) > np.radians(params.correction_angle_deg):
                    urgent = True
        for sub in finished_at.get(k, []):
            available.append(sub)
        # the interval grows with the graph (10 % of it), so a long survey does not re-solve its
        # whole graph every few seconds: the optimisations then cost O(N log N), not O(N²)
        if pending and (urgent or k - last_opt >= max(params.optimise_every, k // 10)):
            est = _optimise_prefix(est, poses, loops, k + 1, params, path, final=False)
            last_opt, pending, urgent = k, 0, False
        if progress is not None and (k % 50 == 0 or k == n - 1):
            progress(k + 1, n)
    if loops.i:
        est = _optimise_prefix(est, poses, loops, n, params, path, final=True)
    occupancy = build_map(est, scans_xy, params.map_resolution)
    graph = _graph_json(t, est, odo_z, loops, len(submaps))
    return BackendResult(est, graph, occupancy, {"loop_queries": queries, "loop_closures": loops.active.count(True),
                                                        "loops_rejected_by_drift": rejected,
                                                        "loops_pruned": loops.active.count(False)})


def _refused_pairs(t: np.ndarray, rejected: list) -> set[tuple[int, int]]:
    """(anchor node, scan node) pairs of the user's ``rejected`` [t_submap, t_scan] loops: the node
    at t_submap (to a millisecond) with every node within ``REJECT_SPAN_S`` of t_scan."""
    pairs = np.array(rejected, dtype=float).reshape(-1, 2)
    out: set[tuple[int, int]] = set()
    for ta, tb in pairs:
        anchor = np.flatnonzero(np.abs(t - ta) <= 1e-3)
        scans = np.flatnonzero(np.abs(t - tb) <= REJECT_SPAN_S)
        out.update((int(a), int(b)) for a in anchor for b in scans)
    return out


def _drift_path(k: int, sub: Submap, loops: _Edges, path: np.ndarray) -> float:
    """Path length over which node k can have drifted from submap ``sub``: along the chain from the
    submap's end, or through one kept loop that already ties the submap's part of the path to an
    earlier node (the path from the submap to the loop's anchor, then from its node to k)."""
    along = path[k] - path[sub.nodes[-1]]
    if not loops.i:
        return along
    active = np.array(loops.active, bool)
    a, j = path[np.array(loops.i)[active]], path[np.array(loops.j)[active]]
    lo, hi = path[sub.nodes[0]], path[sub.nodes[-1]]
    to_anchor = np.maximum(lo - a, 0.0) + np.maximum(a - hi, 0.0)
    return float(np.min(to_anchor + np.abs(path[k] - j), initial=along))


def _loop_candidates(k: int, available: list[Submap], poses: np.ndarray, est: np.ndarray, path: np.ndarray,
                     closed_until: dict[int, float], params: BackendParams) -> list[tuple[Submap, np.ndarray]]:
    """Finished submaps to search for node k with the node's guessed pose in each submap's frame,
    nearest first (by the distance from the guess to the path the submap was built along)."""
    recent = k - params.loop_skip_recent * params.submap_scans
    found = []
    for sub in available:
        if params.loop_skip_recent > 0 and sub.nodes[-1] > recent:
            continue
        if closed_until.get(sub.index, -1.0) > path[k]:
            continue  # just tied to this node's neighbours: another loop adds little
        guess = compose(poses[sub.anchor], relative(est[sub.anchor], est[k]))
        near = float(np.min(np.hypot(*(sub.path_xy - guess[:2]).T)))
        if near <= params.loop_max_distance:
            found.append((near, sub.index, sub, guess))
    found.sort(key=lambda item: item[:2])
    return [(sub, guess) for _, _, sub, guess in found]


def _match_loop(pyramid: Pyramid, sub: Submap, points: np.ndarray, scan: np.ndarray, guess: np.ndarray,
                window: float, params: BackendParams) -> tuple[np.ndarray, float] | None:
    """Branch-and-bound search of the scan in the submap within ``window`` m of ``guess``, refined on
    the full scan; the pose and score, or None below ``loop_min_score``."""
    found = search(pyramid, points, guess, window, np.radians(params.loop_angular_window_deg),
                   params.loop_min_score, params.loop_beam, np.radians(params.loop_angular_step_deg))
    if found is None:
        return None
    pose, _ = refine([sub.view()], scan, found[0], translation_weight=0.0, rotation_weight=0.0, iterations=10)
    score = sub.grid.score(transform_points(pose, scan))
    return (pose, score) if score >= params.loop_min_score else None


def _optimise_prefix(est: np.ndarray, poses: np.ndarray, loops: _Edges, m: int,
                     params: BackendParams, path: np.ndarray, final: bool) -> np.ndarray:
    """Optimise nodes [0, m) and carry the later nodes along with node m-1.

    The graph is solved on key nodes only (every ``graph_stride``-th node, the loops' ends and
    node m-1), joined by the front end's motion between them with the chain's summed variance;
    the nodes between two keys get the keys' corrections interpolated along the path, which is
    where the full chain's least-squares solution puts them too."""
    li, lj = np.array(loops.i, int), np.array(loops.j, int)
    keep = (li < m) & (lj < m) & np.array(loops.active, bool)
    keys = np.unique(np.r_[np.arange(0, m, params.graph_stride), li[keep], lj[keep], m - 1])
    slot = np.searchsorted(keys, np.r_[li[keep], lj[keep]])
    n_keys, n_loops = len(keys), int(keep.sum())
    ei = np.r_[np.arange(n_keys - 1), slot[:n_loops]]
    ej = np.r_[np.arange(1, n_keys), slot[n_loops:]]
    z = np.vstack([relative(poses[keys[:-1]], poses[keys[1:]]), np.array(loops.z).reshape(-1, 3)[keep]])
    odo_w = np.array([1 / params.odometry_sigma_xy] * 2 + [1 / np.radians(params.odometry_sigma_yaw_deg)])
    loop_w = np.array([1 / params.loop_sigma_xy] * 2 + [1 / np.radians(params.loop_sigma_yaw_deg)])
    chain_w = odo_w[None, :] / np.sqrt(np.diff(keys))[:, None]
    sqrt_info = np.vstack([chain_w, np.tile(loop_w, (n_loops, 1))])
    huber = np.r_[np.full(n_keys - 1, np.inf), np.full(n_loops, params.huber)]
    settled = final | (path[m - 1] - path[lj[keep]] >= params.prune_after)
    prunable = np.r_[np.zeros(n_keys - 1, bool), settled]
    x, outlier = optimise_pruned(est[keys], ei, ej, z, sqrt_info, huber, prunable, params.loop_prune,
                                 params.iterations)
    for k in np.flatnonzero(keep)[outlier[n_keys - 1:]]:
        loops.active[k] = False  # for good: judged again, a pruned loop bent ACES more (0.0377 vs 0.0361 m)
    out = est.copy()
    out[:m] = _spread_corrections(poses[:m], path[:m], keys, x)
    if m < len(est):
        out[m:] = compose(out[m - 1], relative(poses[m - 1], poses[m:]))
    return out


def _spread_corrections(poses: np.ndarray, path: np.ndarray, keys: np.ndarray,
                        key_poses: np.ndarray) -> np.ndarray:
    """Poses of all nodes from optimised ``key_poses``: each node gets the world correction
    (optimised ∘ front end⁻¹) interpolated between its two keys by path length ``path``."""
    corr = compose(key_poses, inverse(poses[keys]))
    corr[:, 2] = np.unwrap(corr[:, 2])
    # index as a tie-breaker where the path does not grow (standing still)
    along = path + 1e-9 * np.arange(len(poses))
    c = np.column_stack([np.interp(along, along[keys], corr[:, i]) for i in range(3)])
    return compose(c, poses)


def _graph_json(t: np.ndarray, est: np.ndarray, odo_z: np.ndarray, loops: _Edges, n_submaps: int) -> dict:
    nodes = [{"id": k, "t": float(t[k]), "x": float(p[0]), "y": float(p[1]), "yaw": float(p[2])}
             for k, p in enumerate(est)]
    edges = [{"from": k, "to": k + 1, "kind": "odometry", "dx": float(z[0]), "dy": float(z[1]),
              "dyaw": float(z[2]), "score": None} for k, z in enumerate(odo_z)]
    edges += [{"from": int(i), "to": int(j), "kind": "loop" if active else "pruned_loop", "dx": float(z[0]),
               "dy": float(z[1]), "dyaw": float(z[2]), "score": round(float(s), 4)}
              for i, j, z, s, active in zip(loops.i, loops.j, loops.z, loops.score, loops.active)]
    return {"nodes": nodes, "edges": edges, "loop_closures": loops.active.count(True),
            "loops_pruned": loops.active.count(False), "submaps": n_submaps}

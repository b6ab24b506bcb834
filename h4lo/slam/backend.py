"""Global SLAM shared by the poses plugins: loop closure against finished submaps and a sparse
pose graph with a robust loss.

``close_loops_and_optimise`` takes the poses of any front end (the ``grid`` plugin's local SLAM or
KISS-ICP) with the scans, builds submaps from them (or reuses the front end's), walks the nodes in
time order and, every ``loop_every`` nodes, searches the finished submaps built near the current
estimate (nearest first, at most ``loop_max_per_query`` loops) by branch-and-bound; a match whose
score reaches ``loop_min_score`` and whose correction the front end's drift can explain becomes a
loop edge. A loop found by the wide search (when the usual window finds nothing) is instead
checked by the scan a little further on, matched where the loop puts it, and by how well its
match pins the position down. The graph (one node per scan with the front end's motion between them, and the loop
edges) is solved on key nodes by Gauss-Newton with a Huber loss on loop edges, every
``optimise_every`` nodes and at the end; loops that still disagree with the solution are pruned.
The nodes not yet optimised follow the last optimised one rigidly, so later searches start from
corrected poses. The occupancy map is rebuilt from the final poses.

On a multi-floor walk (``floors``: the floor of every node) every submap belongs to one floor, a
node searches only its own floor's submaps (a later visit to a floor rejoins that floor's part of
the graph; no loop ever joins two floors), and each floor gets its own occupancy map. The motion
edges still chain the floors through the stairs and lifts, so the floors share one frame.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from h4lo.geometry import compose, inverse, relative, transform_points, wrap_angle
from h4lo.params import Params, param
from h4lo.slam.grid import GridView, adaptive_voxel_filter
from h4lo.slam.kernels import match_terms
from h4lo.slam.mapping import ProbabilityMap, build_map
from h4lo.slam.matcher import Pyramid, refine, search
from h4lo.slam.submaps import Submap, SubmapBuilder, SubmapParams
from h4lo.slam.uncertainty import Uncertainty


PRUNE_ROUNDS = 8  # rounds of dropping the worst loops in one optimisation at most
REJECT_SPAN_S = 2.0  # a rejected loop also rejects that submap for the scans this close in time (s):
                     # the neighbouring searches see the same aliased place


@dataclass
class BackendParams(Params):
    """Parameters of loop closure and pose-graph optimisation (``poses.backend.<name>``)."""

    close_loops: bool = param(True, "search loop closures (false: only the graph and the map)")
    loop_voxel: float = param(0.1, "voxel filter of the scan points used for loop search (m) ...", gt=0)
    loop_max_points: int = param(150, "... grown until at most this many points remain", ge=1)
    loop_every: int = param(10, "search loop closures for every n-th scan", ge=1)
    loop_linear_window: float = param(4.0, "half-size of the loop search window (m)", gt=0)
    loop_angular_window_deg: float = param(30.0, "half-size of its angular window (deg)", gt=0)
    loop_angular_step_deg: float = param(0.5, "coarsest angular step of that search (deg; refined afterwards)", ge=0)
    loop_min_score: float = param(0.6, "minimum match score of a loop closure (mean probability)", gt=0, lt=1)
    loop_score_known: bool = param(True, "score a loop over the scan's points on cells the submap observed "
                                          "(unseen space counts neither for nor against it; false: unseen cells "
                                          "count 0.1)")
    loop_min_known: float = param(0.7, "... of which there must be this fraction of the scan's points", ge=0, le=1)
    loop_merge: int = param(1, "search a submap merged with its finished neighbours of the same segment, this "
                               "many on either side (0: the submap alone)", ge=0)
    loop_max_distance: float = param(3.0, "only submaps built along a path this close to the scan's estimate (m)", gt=0)
    loop_skip_recent: int = param(2, "skip the submaps holding the last n x submap_scans scans", ge=0)
    loop_recheck_distance: float = param(2.5, "after a loop to a submap, search it again only this much path later (m)", ge=0)
    loop_max_correction: float = param(0.5, "a loop may move its scan at most this far (m) ...", gt=0)
    loop_drift: float = param(0.08, "... plus this fraction of the path since the submap (front-end drift)", ge=0)
    drift_through_loops: bool = param(False, "that path may run through a kept loop tying the submap to an earlier scan")
    window_from_drift: bool = param(False, "search only as far as the drift gate allows (within the window)")
    drift_xy: float = param(0.02, "the front end's position noise: std (m) after 1 m of path (a random walk)", ge=0)
    drift_yaw_deg: float = param(0.3, "... its yaw noise: std (deg) after 1 m of path ...", ge=0)
    drift_turn: float = param(0.02, "... plus this fraction of every turn", ge=0)
    search_sigmas: float = param(3.0, "a loop may lie this many standard deviations of the propagated "
                                      "uncertainty from its guess", gt=0)
    wide_window: float = param(20.0, "when the usual search finds nothing and that reach exceeds its window, "
                                     "one search this wide at most (m) per query", gt=0)
    wide_agree: int = param(2, "a loop beyond the drift gate needs this many loops that agree pairwise "
                               "(itself included), each pair confirm_distance of path apart, before it enters "
                               "the graph", ge=1)
    wide_confirm: bool = param(True, "a wide-search loop is checked without the drift gate: the scan "
                                     "confirm_distance further on is searched in the usual window around where the "
                                     "loop puts it; it enters with that scan's loop when they agree and its "
                                     "correction lies within the propagated uncertainty (search_sigmas), is refused "
                                     "when they disagree, else waits for a pairwise-consistent partner; false: the "
                                     "drift gate")
    confirm_distance: float = param(2.0, "... that scan's path from the loop's scan (m)", gt=0)
    confirm_min_score: float = param(0.5, "... the best match of that scan in the window must score this much "
                                          "(it is then where the loop puts it, or the loop is refused)", gt=0, lt=1)
    wide_min_isotropy: float = param(0.1, "... and a wide-search loop whose match constrains its position in one "
                                          "direction less than this fraction of the other (eigenvalues of the "
                                          "match's normal matrix: a corridor) is refused", ge=0, le=1)
    wide_min_known: float = param(0.3, "a wide-search match with between this and loop_min_known of its scan on "
                                       "observed cells (a long-range revisit seeing far beyond the submap) is weak "
                                       "evidence: it enters only when the scan after it agrees (matched with as "
                                       "little), its correction lies within the propagated uncertainty and a "
                                       "pairwise-consistent partner agrees; never alone", ge=0, le=1)
    optimise_every: int = param(90, "optimise after this many scans when there are new loops ...", ge=1)
    correction_distance: float = param(0.3, "... or at once when a loop moves its scan this far (m) ...", ge=0)
    correction_angle_deg: float = param(3.0, "... or turns it this much (deg)", ge=0)
    odometry_sigma_xy: float = param(0.005, "std of the front end's motion between scans (m)", gt=0)
    odometry_sigma_yaw_deg: float = param(0.5, "the same for yaw (deg)", gt=0)
    loop_sigma_xy: float = param(0.05, "std of loop edges (m)", gt=0)
    loop_sigma_yaw_deg: float = param(1.0, "the same for yaw (deg)", gt=0)
    huber: float = param(2.0, "Huber threshold on whitened loop residuals (sigmas)", gt=0)
    loop_prune: float = param(4.0, "after an optimisation, drop loops whose residual exceeds this (sigmas; 0: none)", ge=0)
    prune_after: float = param(0.0, "... once the path has grown this much past the loop (m; the final "
                                    "optimisation judges all loops)", ge=0)
    iterations: int = param(20, "Gauss-Newton iterations per optimisation (maximum)", ge=1)
    map_resolution: float = param(0.05, "cell size of the output occupancy map (m)", gt=0)
    pyramid_cache: int = param(16, "finished-submap pyramids kept in memory", ge=1)
    graph_stride: int = param(10, "solve the graph on every n-th scan (and the loops' ends); 1: every scan", ge=1)
    loop_max_per_query: int = param(3, "stop searching a scan's submaps (nearest first) after this many loops (0: all)", ge=0)
    rejected_loops: list[list[float]] = param([], "loops a user rejected: [t_submap, t_scan] pairs of graph.json times "
                                                  "(the submap's anchor scan and the matched scan): no loop from that "
                                                  "submap to a scan within 2 s of t_scan is made")

    def check(self) -> None:
        try:
            pairs = np.array(self.rejected_loops, dtype=float).reshape(-1, 2)
        except (TypeError, ValueError):
            raise ValueError(f"expected rejected_loops as [t_submap, t_scan] pairs, got {self.rejected_loops!r}") from None
        if not np.isfinite(pairs).all():
            raise ValueError(f"expected finite times in rejected_loops, got {self.rejected_loops!r}")


@dataclass
class BackendResult:
    """Optimised poses (N, 3), the graph in the ``graph.json`` format, and the occupancy map."""

    poses: np.ndarray
    graph: dict
    occupancy: ProbabilityMap  # the first node's floor's (the only one on a one-floor walk)
    stats: dict = field(default_factory=dict)
    floor_maps: dict[int, ProbabilityMap] = field(default_factory=dict)  # floor -> its map (every floor)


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


def _submaps_from_poses(poses: np.ndarray, scans_xy: list[np.ndarray], params: SubmapParams,
                        breaks: np.ndarray, floors: np.ndarray) -> list[Submap]:
    """Submaps along the front end's poses, new ones from every segment break on (as the front
    end starts them: a submap straddling a break would hold both segments' frames) and at every
    floor change (each submap is of one floor)."""
    builder = SubmapBuilder(params.resolution, params.scans)
    starts = set(np.asarray(breaks, int).tolist())
    for k, (pose, pts) in enumerate(zip(poses, scans_xy)):
        if k in starts:
            builder.restart()
        if len(pts):
            builder.insert(k, pose, transform_points(pose, pts), int(floors[k]))
    builder.finish_all()
    return builder.submaps


def close_loops_and_optimise(
    t: np.ndarray,
    poses: np.ndarray,
    scans_xy: list[np.ndarray],
    params: BackendParams | None = None,
    progress: Callable[[int, int], None] | None = None,
    submaps: list[Submap] | None = None,
    submap_params: SubmapParams | None = None,
    breaks: list[int] | None = None,
    break_sigma: np.ndarray | None = None,
    floors: np.ndarray | None = None,
) -> BackendResult:
    """Close loops over front-end ``poses`` (N, 3) with their sensor-frame scans and optimise.

    ``submaps`` (finished, in the frame of ``poses``, each of one floor) may be passed by a front
    end that already built them; otherwise they are built here with ``submap_params``. ``breaks``
    are the first scans of new trajectory segments, joined to the scan before by a motion of
    standard deviation ``break_sigma`` (B, 3: m, m, rad) instead of the usual odometry noise.
    ``floors`` (N,): the floor of every node (None: all on one). Returns optimised poses, graph
    and occupancy maps.
    """
    params = params or BackendParams()
    sp = submap_params or SubmapParams()
    t = np.asarray(t, float)
    poses = np.asarray(poses, float).reshape(-1, 3)
    n = len(poses)
    if len(t) != n or len(scans_xy) != n:
        raise ValueError("expected t, poses and scans_xy of the same length")
    floors = np.zeros(n, np.int64) if floors is None else np.asarray(floors, np.int64).reshape(-1)
    if len(floors) != n:
        raise ValueError("expected one floor per pose")
    chain = _Chain(n, params, breaks or [], break_sigma)
    if submaps is None:
        submaps = _submaps_from_poses(poses, scans_xy, sp, chain.breaks, floors) if params.close_loops else []
    finished_at = {}  # node index after which a submap is complete -> submaps
    for sub in submaps:
        finished_at.setdefault(sub.nodes[-1], []).append(sub)
    odo_z = relative(poses[:-1], poses[1:]) if n > 1 else np.zeros((0, 3))
    loops = _Edges()
    tentative: list[_Tentative] = []
    cache: OrderedDict[tuple[int, int], _LoopMap] = OrderedDict()
    est = poses.copy()
    unc = Uncertainty(poses, est, params.drift_xy, np.radians(params.drift_yaw_deg), params.drift_turn,
                      chain.breaks, chain.sigma)
    loop_var = (2 * params.loop_sigma_xy**2, np.radians(params.loop_sigma_yaw_deg) ** 2)
    available: list[Submap] = []
    last_opt, pending, urgent = 0, 0, False
    win_cells = int(np.ceil(params.loop_linear_window / sp.resolution))  # wide searches start coarser
    depth = max(int(np.ceil(np.log2(2 * win_cells + 1))) - 1, 0)
    stats = {"loop_queries": 0, "loops_rejected_by_drift": 0, "wide_searches": 0, "wide_loops": 0,
             "verified_loops": 0, "confirmed_loops": 0, "wide_refused": 0, "unverified_left": 0,
             "weak_loops": 0, "wide_search_s": 0.0}
    refused = _refused_pairs(t, params.rejected_loops)
    closed_until: dict[int, float] = {}  # submap -> path length before which it is not searched again
    wide_until: dict[int, float] = {}  # the same for wide searches
    path = np.r_[0.0, np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))] if n > 1 else np.zeros(n)

    def loop_map(sub: Submap) -> _LoopMap:
        group = [sub]
        if params.loop_merge:
            segment = np.searchsorted(chain.breaks, sub.anchor, side="right")
            group += [s for s in available if s is not sub and abs(s.index - sub.index) <= params.loop_merge
                      and s.floor == sub.floor and np.searchsorted(chain.breaks, s.anchor, side="right") == segment]
        key = (sub.index, len(group))  # a neighbour finished since: merge again
        if key not in cache:
            cache[key] = _LoopMap.build(group, depth, params)
            if len(cache) > params.pyramid_cache:
                cache.popitem(last=False)
        cache.move_to_end(key)
        return cache[key]

    def confirm(cand: _Candidate, loop: _Tentative, pose: np.ndarray, weak: bool) -> list[_Tentative]:
        """A wide-search loop's group. Refused along a corridor, or when the scan
        ``confirm_distance`` further on matches best elsewhere than the loop puts it; with that
        scan's loop when it agrees and the correction is within the propagated uncertainty; else
        (no match further on, or a correction beyond that uncertainty) it waits for a
        pairwise-consistent partner from another search. A ``weak`` match (too little of its
        scan on observed cells to stand alone) needs all three: the scan further on agreeing,
        the correction within the uncertainty, and such a partner."""
        lm = loop_map(cand.sub)
        # a weak match must lie within the reach before the search further on: that could not help
        refused = (_isotropy(lm, scans_xy[loop.k], pose) < params.wide_min_isotropy
                   or (weak and not _plausible(pose, cand)))
        follow = None if refused else _follow_up(loop, pose, lm, poses, scans_xy, path, chain.breaks, params,
                                                 params.wide_min_known if weak else None)
        if refused or (follow is not None and not consistent(loop, follow, est, poses, unc, params)) \
                or (weak and follow is None):
            stats["wide_refused"] += 1
            return []
        if not weak and follow is not None and _plausible(pose, cand):
            stats["confirmed_loops"] += 1
            return [loop, follow]
        stats["weak_loops"] += int(weak)  # a weak one still needs a pairwise-consistent partner
        group = _verify(loop, tentative, est, poses, path, unc, params)
        stats["verified_loops"] += len(group)
        return group

    def accept(cand: _Candidate, k: int, pose: np.ndarray, score: float, known: float, gate: float,
               wide: bool = False) -> int:
        """Loops entered into the graph by this match: within the drift gate at once, within the
        propagated uncertainty once enough loops agree, beyond it none; a wide-search loop with
        ``wide_confirm`` as ``confirm`` says."""
        nonlocal pending, urgent
        correction = float(np.hypot(*(pose[:2] - cand.guess[:2])))
        loop = _Tentative(cand.sub, k, relative(poses[cand.sub.anchor], pose), score)
        if wide and params.wide_confirm:
            group = confirm(cand, loop, pose, known < params.loop_min_known)
        elif correction > max(gate, cand.reach):
            stats["loops_rejected_by_drift"] += 1  # more than the front end can have drifted
            return 0
        elif correction <= gate:
            group = [loop]
        else:
            group = _verify(loop, tentative, est, poses, path, unc, params)
            stats["verified_loops"] += len(group)
        for loop in group:
            loops.add(loop.sub.anchor, loop.k, loop.z, loop.score)
            closed_until[loop.sub.index] = path[k] + params.loop_recheck_distance
        pending += len(group)
        if group and (correction > params.correction_distance or
                      abs(wrap_angle(pose[2] - cand.guess[2])) > np.radians(params.correction_angle_deg)):
            urgent = True
        return len(group)

    for k in range(n):
        if params.close_loops and k % params.loop_every == 0 and len(scans_xy[k]) and available:
            pts = adaptive_voxel_filter(scans_xy[k], params.loop_voxel, params.loop_max_points)
            same_floor = [sub for sub in available if sub.floor == floors[k]]  # no loop joins two floors
            cands = _loop_candidates(k, same_floor, poses, est, path, params, sp.scans, unc, loops, loop_var)
            found_here = 0
            for cand in cands:
                if params.loop_max_per_query and found_here >= params.loop_max_per_query:
                    break
                if cand.near > params.loop_max_distance or closed_until.get(cand.sub.index, -1.0) > path[k] \
                        or (cand.sub.anchor, k) in refused:
                    continue
                stats["loop_queries"] += 1
                since = (_drift_path(k, cand.sub, loops, path) if params.drift_through_loops
                         else path[k] - path[cand.sub.nodes[-1]])
                gate = params.loop_max_correction + params.loop_drift * since
                window = min(params.loop_linear_window, gate) if params.window_from_drift \
                    else params.loop_linear_window
                match = _match_loop(loop_map(cand.sub), pts, scans_xy[k], cand.guess, window, params,
                                    np.radians(params.loop_angular_window_deg))
                if match is not None:
                    found_here += accept(cand, k, *match, gate)
            # the usual window found nothing and the scan may be farther: one wide search, the most
            # likely submap first (fewest standard deviations away)
            wide = [c for c in cands if c.reach > params.loop_linear_window and wide_until.get(c.sub.index, -1.0) <= path[k]
                    and c.near <= params.loop_max_distance + min(c.reach, params.wide_window)
                    and (c.sub.anchor, k) not in refused]
            if not found_here and wide:
                cand = min(wide, key=lambda c: c.near / max(c.reach, 1e-9))
                stats["wide_searches"] += 1
                wide_until[cand.sub.index] = path[k] + params.loop_recheck_distance
                window = min(cand.reach + params.loop_max_distance, params.wide_window)
                angular = max(np.radians(params.loop_angular_window_deg), min(cand.yaw_reach, np.pi))
                started = time.process_time()
                match = _match_loop(loop_map(cand.sub), pts, scans_xy[k], cand.guess, window, params,
                                    angular, min_known=min(params.wide_min_known, params.loop_min_known)
                                    if params.wide_confirm else None)
                stats["wide_search_s"] += time.process_time() - started
                if match is not None:
                    gate = params.loop_max_correction + params.loop_drift * (path[k] - path[cand.sub.nodes[-1]])
                    stats["wide_loops"] += accept(cand, k, *match, gate, wide=True)
        for sub in finished_at.get(k, []):
            available.append(sub)
        # the interval grows with the graph (10 % of it), so a long survey does not re-solve its
        # whole graph every few seconds: the optimisations then cost O(N log N), not O(N²)
        if pending and (urgent or k - last_opt >= max(params.optimise_every, k // 10)):
            est = _optimise_prefix(est, poses, loops, k + 1, params, path, chain, final=False)
            unc.update(est)
            last_opt, pending, urgent = k, 0, False
        if progress is not None and (k % 50 == 0 or k == n - 1):
            progress(k + 1, n)
    if loops.i or chain.breaks.size:
        est = _optimise_prefix(est, poses, loops, n, params, path, chain, final=True)
    stats["unverified_left"] = len(tentative)
    stats["wide_search_s"] = round(stats["wide_search_s"], 2)
    floor_maps = {int(f): build_map(est[floors == f], [s for s, on in zip(scans_xy, floors == f) if on],
                                    params.map_resolution) for f in np.unique(floors)}
    graph = _graph_json(t, est, odo_z, loops, len(submaps), chain.breaks, floors)
    return BackendResult(est, graph, floor_maps[int(floors[0])],
                         {**stats, "loop_closures": loops.active.count(True), "loops_pruned": loops.active.count(False)},
                         floor_maps)


class _Chain:
    """The front end's motion as graph edges: the usual noise per step, a break's own standard
    deviation where a new segment starts (``breaks[b]`` is joined to the scan before it)."""

    def __init__(self, n: int, params: BackendParams, breaks: list[int], sigma: np.ndarray | None) -> None:
        self.breaks = np.asarray(breaks, int).reshape(-1)
        sigma = np.zeros((0, 3)) if sigma is None else np.asarray(sigma, float).reshape(-1, 3)
        if len(sigma) != len(self.breaks) or np.any((self.breaks < 1) | (self.breaks >= max(n, 1))):
            raise ValueError("expected one break_sigma row per break, breaks within 1..n-1")
        self.sigma = sigma
        var = np.tile([params.odometry_sigma_xy**2, params.odometry_sigma_xy**2,
                       np.radians(params.odometry_sigma_yaw_deg)**2], (max(n - 1, 0), 1))
        var[self.breaks - 1] = np.maximum(var[self.breaks - 1], sigma**2)
        self.cum_var = np.vstack([np.zeros((1, 3)), np.cumsum(var, axis=0)])

    def variance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Summed variance (m², m², rad²) of the motion from node a to node b (a < b)."""
        return self.cum_var[b] - self.cum_var[a]


@dataclass
class _Tentative:
    """A loop found by a wide search, waiting for others that agree with it."""

    sub: Submap
    k: int
    z: np.ndarray
    score: float


@dataclass
class _Candidate:
    """A submap to search for a scan: the scan's guessed pose in the submap's frame, the distance
    from it to the submap's path, and how far (m, rad) the scan may be from the guess
    (``search_sigmas`` standard deviations of the propagated uncertainty)."""

    sub: Submap
    guess: np.ndarray
    near: float
    reach: float
    yaw_reach: float


def _verify(cand: _Tentative, pool: list[_Tentative], est: np.ndarray, poses: np.ndarray, path: np.ndarray,
            unc: Uncertainty, params: BackendParams) -> list[_Tentative]:
    """Pairwise consistency of the loops beyond the drift gate (as PCM): ``cand`` and the pool's
    loops that agree with it and with each other, each pair ``confirm_distance`` of path apart (two
    scans of one moment are one view of a place, not two), when there are ``wide_agree`` of them (they are
    then taken out of the pool), else nothing (``cand`` joins the pool; loops more than 50 m of
    path older are forgotten)."""
    pool[:] = [c for c in pool if path[cand.k] - path[c.k] <= 50.0]

    def independent(a: _Tentative, b: _Tentative) -> bool:
        return abs(path[a.k] - path[b.k]) >= params.confirm_distance and consistent(a, b, est, poses, unc, params)

    agree = [c for c in pool if independent(c, cand)]
    group = [cand]  # the largest group that agrees with cand and within itself (greedy: the pool is small)
    for c in sorted(agree, key=lambda c: -c.score):
        if all(independent(c, g) for g in group):
            group.append(c)
    if len(group) >= params.wide_agree:
        for c in group[1:]:
            pool.remove(c)
        return group
    pool.append(cand)
    return []


def consistent(a: _Tentative, b: _Tentative, est: np.ndarray, poses: np.ndarray, unc: Uncertainty,
               params: BackendParams) -> bool:
    """Whether loops a and b place their scans consistently: a's scan carried to b's along the
    front end's motion lands where b puts it, within ``search_sigmas`` standard deviations of the
    cycle they close (the chain between the two scans, between the two submaps, both loops)."""
    world_a = compose(est[a.sub.anchor], a.z)
    world_b = compose(est[b.sub.anchor], b.z)
    off = relative(compose(world_a, relative(poses[a.k], poses[b.k])), world_b)
    scans_xy, scans_yaw = unc.chain(np.array(a.k), np.array(b.k), est[b.k, :2])
    subs_xy, subs_yaw = unc.chain(np.array(a.sub.anchor), np.array(b.sub.anchor), est[b.k, :2])
    var_xy = float(scans_xy + subs_xy) + 2 * params.loop_sigma_xy**2
    var_yaw = float(scans_yaw + subs_yaw) + 2 * np.radians(params.loop_sigma_yaw_deg) ** 2
    k2 = params.search_sigmas**2
    return bool(off[0] ** 2 + off[1] ** 2 <= k2 * var_xy and wrap_angle(off[2]) ** 2 <= k2 * var_yaw)


def _plausible(pose: np.ndarray, cand: _Candidate) -> bool:
    """Whether a match's correction from the guess lies within the candidate's reach (the
    propagated uncertainty's ``search_sigmas``; position and yaw together, as a chi-square)."""
    d2 = float(np.sum((pose[:2] - cand.guess[:2]) ** 2)) / max(cand.reach, 1e-9) ** 2
    a2 = float(wrap_angle(pose[2] - cand.guess[2])) ** 2 / max(cand.yaw_reach, 1e-9) ** 2
    return d2 + a2 <= 1.0


def _isotropy(loop_map: "_LoopMap", scan: np.ndarray, pose: np.ndarray) -> float:
    """How evenly a match constrains position: the smaller over the larger eigenvalue of the
    position block of the scan's normal matrix on the search map at ``pose`` (0 in a featureless
    corridor, whose axis the match cannot tell)."""
    v = loop_map.view
    _, jtj, _, _ = match_terms(v.flat, v.prob.shape[0], v.prob.shape[1], v.origin[0], v.origin[1],
                               1.0 / v.resolution, np.ascontiguousarray(scan[:, 0], float),
                               np.ascontiguousarray(scan[:, 1], float), pose[0], pose[1], pose[2], 1.0)
    lo, hi = np.linalg.eigvalsh(jtj[:2, :2])
    return float(max(lo, 0.0) / hi) if hi > 0 else 0.0


def _follow_up(loop: _Tentative, pose: np.ndarray, loop_map: "_LoopMap", poses: np.ndarray,
               scans_xy: list[np.ndarray], path: np.ndarray, breaks: np.ndarray,
               params: BackendParams, min_known: float | None = None) -> _Tentative | None:
    """The first scan ``confirm_distance`` of path after the loop's (none across a segment break),
    searched in the usual window around where the loop puts it: its best match there as a loop, or
    None when nothing there scores ``confirm_min_score`` (with ``min_known`` of it on observed
    cells, default ``loop_min_known``)."""
    k = loop.k
    k2 = int(np.searchsorted(path, path[k] + params.confirm_distance))
    while k2 < len(poses) and not len(scans_xy[k2]):
        k2 += 1
    if k2 >= len(poses) or np.any((breaks > k) & (breaks <= k2)):
        return None
    guess = compose(pose, relative(poses[k], poses[k2]))
    pts = adaptive_voxel_filter(scans_xy[k2], params.loop_voxel, params.loop_max_points)
    found = _match_loop(loop_map, pts, scans_xy[k2], guess, params.loop_linear_window, params,
                        np.radians(params.loop_angular_window_deg), params.confirm_min_score, min_known)
    if found is None:
        return None
    return _Tentative(loop.sub, k2, relative(poses[loop.sub.anchor], found[0]), found[1])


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
                     params: BackendParams, submap_scans: int, unc: Uncertainty, loops: _Edges,
                     loop_var: tuple[float, float]) -> list[_Candidate]:
    """Finished submaps to search for node k, nearest first (by the distance from the node's
    guessed pose to the path the submap was built along), each with its reach: a submap is a
    candidate when its path passes within ``loop_max_distance`` of the guess plus that reach (at
    most ``wide_window``). The most recent submaps are skipped unless the scan may be far from them
    (a new segment re-attaches there)."""
    subs = [s for s in available if not (params.loop_skip_recent > 0 and
                                         s.nodes[-1] > k - params.loop_skip_recent * submap_scans)]
    older = {id(s) for s in subs}  # by identity: a Submap's == compares every field
    recent = [s for s in available if id(s) not in older]
    subs += recent
    if not subs:
        return []
    anchors = np.array([s.anchor for s in subs])
    active = np.array(loops.active, bool)
    kept = list(zip(np.array(loops.i, int)[active].tolist(), np.array(loops.j, int)[active].tolist())) \
        if loops.i else []
    var_xy, var_yaw = unc.to_nodes(k, anchors, kept, loop_var)
    reach = params.search_sigmas * np.sqrt(var_xy)
    yaw_reach = params.search_sigmas * np.sqrt(var_yaw)
    guesses = compose(poses[anchors], relative(est[anchors], est[k][None, :]))
    sizes = [len(s.path_xy) for s in subs]
    owner = np.repeat(np.arange(len(subs)), sizes)
    d = np.hypot(*(np.vstack([s.path_xy for s in subs]) - guesses[owner, :2]).T)
    near = np.minimum.reduceat(d, np.r_[0, np.cumsum(sizes)[:-1]])
    is_recent = np.arange(len(subs)) >= len(subs) - len(recent)
    ok = (near <= params.loop_max_distance + np.minimum(reach, params.wide_window)) & \
        (~is_recent | (reach > params.loop_linear_window))
    order = sorted(np.flatnonzero(ok), key=lambda i: (near[i], subs[i].index))
    return [_Candidate(subs[i], guesses[i], float(near[i]), float(reach[i]), float(yaw_reach[i])) for i in order]


@dataclass
class _LoopMap:
    """What loop search matches a scan against: a finished submap merged with its finished
    neighbours of the same segment and floor (``loop_merge`` on either side; a cell observed by
    several holds their mean probability), as one grid on the submaps' common lattice, with its
    max-pooled pyramid and matching view.

    Scored over its observed cells (``loop_score_known``), the unseen ones hold just under
    ``loop_min_score`` in the pyramid and the view: then the mean over all points reaches that
    score exactly when the mean over the points on observed cells does, so the branch-and-bound
    stays exact for the score over known cells (for points within the map's rectangle: the
    pyramid's padding beyond it counts 0), and refinement feels no pull towards or away from
    unseen space. Otherwise unseen cells count 0.1 (the finished submaps' value)."""

    cell0: np.ndarray
    known: np.ndarray
    view: GridView
    pyramid: Pyramid
    known_only: bool

    @classmethod
    def build(cls, subs: list[Submap], depth: int, params: BackendParams) -> "_LoopMap":
        res = subs[0].grid.resolution
        fill = (np.ceil(params.loop_min_score * 255) - 1) / 255 if params.loop_score_known else subs[0].grid.p_min
        if len(subs) == 1:  # the submap's own grid, unseen cells at ``fill``: no merging, no copy when it is p_min
            sub = subs[0]
            prob = sub.grid.prob if fill == sub.grid.p_min else np.where(sub.known, sub.grid.prob, fill)
            view = GridView(res, sub.grid.cell0 * res, prob, fill)
            return cls(sub.grid.cell0, sub.known, view, Pyramid.build(view, depth), params.loop_score_known)
        lo = np.min([s.grid.cell0 for s in subs], axis=0)
        hi = np.max([s.grid.cell0 + np.array(s.grid.shape[::-1]) for s in subs], axis=0)
        total = np.zeros((int(hi[1] - lo[1]), int(hi[0] - lo[0])), np.float32)
        count = np.zeros(total.shape, np.int16)
        for s in subs:
            (c0, r0), (h, w) = s.grid.cell0 - lo, s.grid.shape
            total[r0:r0 + h, c0:c0 + w] += np.where(s.known, s.grid.prob, 0.0)
            count[r0:r0 + h, c0:c0 + w] += s.known
        known = count > 0
        prob = np.where(known, total / np.maximum(count, 1), fill)
        view = GridView(res, lo * res, prob, fill)
        return cls(lo, known, view, Pyramid.build(view, depth), params.loop_score_known)

    def score(self, xy: np.ndarray) -> tuple[float, float]:
        """The match score of world points and the fraction of them on observed cells: the mean
        probability over those cells (``known_only``), else over all points."""
        if len(xy) == 0:
            return 0.0, 0.0
        h, w = self.known.shape
        c = np.floor(xy * (1.0 / self.view.resolution)).astype(np.int64) - self.cell0
        inside = (c[:, 0] >= 0) & (c[:, 1] >= 0) & (c[:, 0] < w) & (c[:, 1] < h)
        flat = np.where(inside, c[:, 1] * w + c[:, 0], 0)
        on = inside & self.known.reshape(-1)[flat]
        values = self.view.flat[flat]
        if not self.known_only:
            return float(np.where(inside, values, self.view.p_min).mean()), float(on.mean())
        return (float(values[on].mean()), float(on.mean())) if on.any() else (0.0, 0.0)


def _match_loop(loop_map: _LoopMap, points: np.ndarray, scan: np.ndarray, guess: np.ndarray,
                window: float, params: BackendParams, angular_window: float,
                min_score: float | None = None, min_known: float | None = None
                ) -> tuple[np.ndarray, float, float] | None:
    """Branch-and-bound search of the scan in the submap within ``window`` m of ``guess`` (the best
    pose there), refined on the full scan; the pose, score and fraction of the scan on observed
    cells, or None below ``min_score`` (default ``loop_min_score``) or with less than
    ``min_known`` (default ``loop_min_known``) of the scan on observed cells."""
    min_score = params.loop_min_score if min_score is None else min_score
    min_known = params.loop_min_known if min_known is None else min_known
    found = search(loop_map.pyramid, points, guess, window, angular_window, min_score,
                   np.radians(params.loop_angular_step_deg))
    if found is None:
        return None
    pose, _ = refine([loop_map.view], scan, found[0], translation_weight=0.0, rotation_weight=0.0, iterations=10)
    score, known = loop_map.score(transform_points(pose, scan))
    return (pose, score, known) if score >= min_score and known >= min_known else None


def _optimise_prefix(est: np.ndarray, poses: np.ndarray, loops: _Edges, m: int,
                     params: BackendParams, path: np.ndarray, chain: _Chain, final: bool) -> np.ndarray:
    """Optimise nodes [0, m) and carry the later nodes along with node m-1.

    The graph is solved on key nodes only (every ``graph_stride``-th node, the loops' ends and
    node m-1), joined by the front end's motion between them with the chain's summed variance;
    the nodes between two keys get the keys' corrections interpolated along the path, which is
    where the full chain's least-squares solution puts them too."""
    li, lj = np.array(loops.i, int), np.array(loops.j, int)
    keep = (li < m) & (lj < m) & np.array(loops.active, bool)
    cut = chain.breaks[chain.breaks < m]
    keys = np.unique(np.r_[np.arange(0, m, params.graph_stride), li[keep], lj[keep], cut - 1, cut, m - 1])
    slot = np.searchsorted(keys, np.r_[li[keep], lj[keep]])
    n_keys, n_loops = len(keys), int(keep.sum())
    ei = np.r_[np.arange(n_keys - 1), slot[:n_loops]]
    ej = np.r_[np.arange(1, n_keys), slot[n_loops:]]
    z = np.vstack([relative(poses[keys[:-1]], poses[keys[1:]]), np.array(loops.z).reshape(-1, 3)[keep]])
    loop_w = np.array([1 / params.loop_sigma_xy] * 2 + [1 / np.radians(params.loop_sigma_yaw_deg)])
    chain_w = 1.0 / np.sqrt(chain.variance(keys[:-1], keys[1:]))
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


def _graph_json(t: np.ndarray, est: np.ndarray, odo_z: np.ndarray, loops: _Edges, n_submaps: int,
                breaks: np.ndarray, floors: np.ndarray) -> dict:
    nodes = [{"id": k, "t": float(t[k]), "x": float(p[0]), "y": float(p[1]), "yaw": float(p[2]), "floor": int(f)}
             for k, (p, f) in enumerate(zip(est, floors))]
    edges = [{"from": k, "to": k + 1, "kind": "odometry", "dx": float(z[0]), "dy": float(z[1]),
              "dyaw": float(z[2]), "score": None} for k, z in enumerate(odo_z)]
    edges += [{"from": int(i), "to": int(j), "kind": "loop" if active else "pruned_loop", "dx": float(z[0]),
               "dy": float(z[1]), "dyaw": float(z[2]), "score": round(float(s), 4)}
              for i, j, z, s, active in zip(loops.i, loops.j, loops.z, loops.score, loops.active)]
    return {"nodes": nodes, "edges": edges, "loop_closures": loops.active.count(True),
            "loops_pruned": loops.active.count(False), "submaps": n_submaps,
            "segments": [0] + [int(b) for b in breaks], "floors": sorted({int(f) for f in floors})}

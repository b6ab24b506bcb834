"""How far a scan can be from where the front end and the kept loops put it, relative to a submap.

The front end's error is modelled as a random walk along its path: every step adds position noise
(variance ``drift_xy² · length``) and yaw noise (``drift_yaw² · length + (drift_turn · turn)²``),
a segment break its own standard deviation. A yaw error swings everything after it about the
place it happened, so its variance reaches a later scan multiplied by the squared distance to it
(first-order propagation of the pose covariance along the chain, isotropic in position).

Relative to a submap, the uncertainty of scan k is that of the cheapest route through the graph:
along the chain, or along the chain to a kept loop, across it (the loop's own noise) and on along
the chain. Every cost is measured with the lever arm to scan k's current estimate, so the costs
add up and the cheapest route is a shortest path (Dijkstra over the loops' ends). Prefix sums make
any stretch of chain cost O(1).
"""

from __future__ import annotations

import heapq

import numpy as np

from h4lo.geometry import wrap_angle


class Uncertainty:
    """Prefix sums of the chain's step noise over the current estimate ``est`` (N, 3)."""

    def __init__(self, poses: np.ndarray, est: np.ndarray, drift_xy: float, drift_yaw: float, drift_turn: float,
                 breaks: np.ndarray, break_sigma: np.ndarray) -> None:
        step = np.hypot(*np.diff(poses[:, :2], axis=0).T) if len(poses) > 1 else np.zeros(0)
        turn = np.abs(wrap_angle(np.diff(poses[:, 2]))) if len(poses) > 1 else np.zeros(0)
        self.var_xy = drift_xy**2 * step + 1e-8
        self.var_yaw = drift_yaw**2 * step + (drift_turn * turn) ** 2 + 1e-10
        if len(breaks):
            self.var_xy[breaks - 1] += np.hypot(break_sigma[:, 0], break_sigma[:, 1]) ** 2
            self.var_yaw[breaks - 1] += break_sigma[:, 2] ** 2
        self.update(est)

    def update(self, est: np.ndarray) -> None:
        """Recompute the sums over a new estimate (after an optimisation)."""
        q = est[1:, :2]  # a step's yaw error swings the path about the node it arrives at
        zero = np.zeros((1,))
        self.est = est
        self.s_xy = np.r_[zero, np.cumsum(self.var_xy)]
        self.s_yaw = np.r_[zero, np.cumsum(self.var_yaw)]
        self.s_q = np.vstack([np.zeros((1, 2)), np.cumsum(self.var_yaw[:, None] * q, axis=0)])
        self.s_qq = np.r_[zero, np.cumsum(self.var_yaw * np.sum(q * q, axis=1))]

    def chain(self, a: np.ndarray, b: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position variance (m², with the lever arm to the point ``end``) and yaw variance (rad²)
        of the chain between nodes a and b (either order; arrays broadcast)."""
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        d_yaw = self.s_yaw[hi] - self.s_yaw[lo]
        d_q = self.s_q[hi] - self.s_q[lo]
        pos = (self.s_xy[hi] - self.s_xy[lo] + float(end @ end) * d_yaw - 2.0 * (d_q @ end)
               + self.s_qq[hi] - self.s_qq[lo])
        return np.maximum(pos, 0.0), d_yaw

    def to_nodes(self, k: int, targets: np.ndarray, loops: list[tuple[int, int]], loop_var: tuple[float, float]
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Position and yaw variance of node k relative to each node of ``targets`` along the
        cheapest route: the chain, or through the kept ``loops`` ((i, j) node pairs, each with
        variance ``loop_var`` = (m², rad²))."""
        end = self.est[k, :2]
        targets = np.asarray(targets, int)
        if not loops:
            return self.chain(targets, np.full(len(targets), k), end)
        ends = np.array(loops, int)
        nodes = np.unique(np.r_[k, ends.ravel()])
        pos_d, yaw_d = self._dijkstra(nodes, int(np.searchsorted(nodes, k)), ends, loop_var, end)
        # a target is reached from the route's node just before or just after it in time
        right = np.clip(np.searchsorted(nodes, targets), 0, len(nodes) - 1)
        left = np.clip(right - 1, 0, len(nodes) - 1)
        best_pos = np.full(len(targets), np.inf)
        best_yaw = np.zeros(len(targets))
        for via in (left, right):
            p, y = self.chain(nodes[via], targets, end)
            p, y = p + pos_d[via], y + yaw_d[via]
            better = p < best_pos
            best_pos[better], best_yaw[better] = p[better], y[better]
        return best_pos, best_yaw

    def _dijkstra(self, nodes: np.ndarray, source: int, ends: np.ndarray, loop_var: tuple[float, float],
                  end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cheapest position variance (and the yaw variance along it) from ``nodes[source]`` to
        every node: chain edges between neighbours in time, loop edges between their ends."""
        n = len(nodes)
        step_pos, step_yaw = self.chain(nodes[:-1], nodes[1:], end)
        slot = np.searchsorted(nodes, ends)
        loop_pos = loop_var[0] + loop_var[1] * np.sum((self.est[ends[:, 1], :2] - end) ** 2, axis=1)
        partners: list[list[tuple[int, float, float]]] = [[] for _ in range(n)]
        for (a, b), p in zip(slot.tolist(), loop_pos.tolist()):
            partners[a].append((b, p, loop_var[1]))
            partners[b].append((a, p, loop_var[1]))
        pos = np.full(n, np.inf)
        yaw = np.zeros(n)
        pos[source] = 0.0
        heap = [(0.0, source)]
        done = np.zeros(n, bool)
        while heap:
            d, u = heapq.heappop(heap)
            if done[u]:
                continue
            done[u] = True
            edges = list(partners[u])
            if u > 0:
                edges.append((u - 1, step_pos[u - 1], step_yaw[u - 1]))
            if u < n - 1:
                edges.append((u + 1, step_pos[u], step_yaw[u]))
            for v, p, y in edges:
                if not done[v] and d + p < pos[v]:
                    pos[v], yaw[v] = d + p, yaw[u] + y
                    heapq.heappush(heap, (pos[v], v))
        return pos, yaw

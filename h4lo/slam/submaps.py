"""Submaps: probability grids built from a fixed number of consecutive scans (Cartographer style).

Two submaps are active at a time: every inserted scan goes into both; the older one is used for
matching and is finished once it holds ``2 * scans_per_submap`` scans, when a new one is started.
A finished submap keeps only its cropped probabilities, for loop closure. Every submap belongs to
one floor: a scan on another floor than the active submaps' finishes them and starts that floor's
next submap, so no submap mixes two floors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from h4lo.params import Params, param
from h4lo.slam.grid import GridView, ProbabilityGrid, smoothed_levels


@dataclass
class SubmapParams(Params):
    """How submaps are cut (``poses.submaps.<name>``): shared by the front end and loop closure."""

    resolution: float = param(0.05, "submap cell size (m)", gt=0)
    scans: int = param(60, "scans per submap (each submap ends up holding twice as many)", ge=1)


@dataclass
class Submap:
    """One submap, in the frame of the poses it was built from; ``anchor`` = its first node."""

    index: int
    anchor: int
    grid: ProbabilityGrid
    nodes: list[int] = field(default_factory=list)  # in insertion (time) order
    positions: list[np.ndarray] = field(default_factory=list)
    finished: bool = False
    floor: int = 0
    path_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    known: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))  # observed cells, once finished
    _levels: list[GridView] | None = None
    _levels_inserts: int = -1

    def matching_levels(self, factors: tuple[int, ...], sigma: float, refresh_every: int) -> list[GridView]:
        """Smoothed coarse-to-fine views for Gauss-Newton, rebuilt every ``refresh_every`` inserts."""
        if self._levels is None or len(self.nodes) - self._levels_inserts >= refresh_every:
            self._levels = smoothed_levels(self.grid, factors, sigma)
            self._levels_inserts = len(self.nodes)
        return self._levels

    def finish(self, unknown: float = 0.1) -> None:
        """Crop the grid and drop what matching against a finished submap does not need; its
        never observed cells count ``unknown`` from now on (loop closure wants a scan to fall on
        what the submap saw, not into what it did not)."""
        self.grid.crop()
        self.known = self.grid.known
        self.grid.prob[~self.known] = unknown
        self.grid.p_min = unknown
        self.grid.logodds = self.grid.logodds[:0, :0]
        self.grid.stamp = self.grid.stamp[:0, :0]
        self._levels = None
        self.path_xy = np.array(self.positions)
        self.finished = True

    def view(self) -> GridView:
        """The grid as a matching view (cached once the submap is finished)."""
        if self._levels is None or not self.finished:
            self._levels = [GridView(self.grid.resolution, self.grid.origin, self.grid.prob, self.grid.p_min)]
        return self._levels[-1]


class SubmapBuilder:
    """Inserts scans into the active submaps and finishes them in turn."""

    def __init__(self, resolution: float, scans_per_submap: int, hit: float = 0.55, miss: float = 0.49,
                 miss_step: float = 2.0, unknown: float | None = None) -> None:
        self.unknown = unknown
        self.resolution = resolution
        self.miss_step = miss_step  # cells between the miss samples along a ray
        self.scans_per_submap = scans_per_submap
        self.hit, self.miss = hit, miss
        self.submaps: list[Submap] = []
        self.active: list[Submap] = []

    def matching(self) -> Submap | None:
        """The submap new scans are matched against (the older active one)."""
        return self.active[0] if self.active else None

    def insert(self, node: int, pose: np.ndarray, points_world: np.ndarray, floor: int = 0) -> list[Submap]:
        """Insert a scan (world-frame points seen from ``pose``) taken on ``floor``; returns the
        submaps it finished."""
        done = self.finish_all() if self.active and self.active[-1].floor != floor else []
        if not self.active or len(self.active[-1].nodes) >= self.scans_per_submap:
            sub = Submap(len(self.submaps), node, ProbabilityGrid(self.resolution, self.hit, self.miss, unknown=self.unknown),
                         floor=floor)
            self.submaps.append(sub)
            self.active.append(sub)
        for sub in self.active:
            sub.grid.insert(pose[:2], points_world, self.miss_step)
            sub.nodes.append(node)
            sub.positions.append(np.asarray(pose[:2], float))
        if len(self.active[0].nodes) >= 2 * self.scans_per_submap:
            sub = self.active.pop(0)
            sub.finish()
            done.append(sub)
        return done

    def restart(self) -> list[Submap]:
        """Finish the active submaps now (a new trajectory segment starts with the next scan)."""
        return self.finish_all()

    def finish_all(self) -> list[Submap]:
        """Finish the active submaps (end of the run)."""
        done = list(self.active)
        for sub in done:
            sub.finish()
        self.active = []
        return done

"""The occupancy map with the trajectory (start and end marked) and the states as numbered squares."""

from __future__ import annotations

from typing import Callable

import numpy as np
from matplotlib.figure import Figure

from h4lo.mapfiles import OccupancyMap
from h4lo.plans import FloorPlan
from h4lo.report.figures import style


def floorplan_figure(
    occ: OccupancyMap | None,
    xy: np.ndarray,
    states: dict[str, np.ndarray] | None,
    title: str,
    gid: Callable[[int], str] | None = None,
    max_points: int = 3000,
    walls: np.ndarray | None = None,
    plan: FloorPlan | None = None,
) -> Figure:
    """One floor: plan, map (or the building's outline ``walls``), path and states; ``states``
    holds columns ``id x y size`` of that floor."""
    fig, axes = style.new_figure(7.5, 5.5)
    ax = axes[0, 0]
    style.draw_plan(ax, plan)
    style.draw_map(ax, occ, over_plan=plan is not None)
    if walls is not None and len(walls) > 1:
        outline = np.vstack([walls, walls[:1]])
        ax.plot(outline[:, 0], outline[:, 1], color="0.25", lw=1.5, zorder=1, label="building outline")
    style.draw_path(ax, xy, max_points)
    if states is not None and len(states["id"]):
        style.draw_states(ax, states["x"], states["y"], states["size"], states["id"], gid=gid)
    style.floor_axes(ax, title)
    ax.autoscale_view()
    if len(xy):
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    return fig

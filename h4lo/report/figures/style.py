"""Shared look of the report figures and the floor-plan layers most of them draw on."""

from __future__ import annotations

from typing import Callable

import matplotlib
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from h4lo.mapfiles import OccupancyMap
from h4lo.plans import FloorPlan

matplotlib.rcParams.update(
    {
        "svg.fonttype": "none",  # text stays text: smaller files, selectable labels
        "svg.hashsalt": "h4lo",  # deterministic element ids
        "font.size": 9,
        "axes.titlesize": 10,
        "axes.spines.top": False,
        "axes.spines.right": False,
        "image.interpolation": "nearest",
        # fixed margins instead of a layout engine: constrained layout costs more than drawing
        "figure.subplot.left": 0.1,
        "figure.subplot.right": 0.97,
        "figure.subplot.bottom": 0.11,
        "figure.subplot.top": 0.92,
        "figure.subplot.wspace": 0.3,
        "figure.subplot.hspace": 0.35,
    }
)

START_COLOUR = "#1a9850"
END_COLOUR = "#d73027"
PATH_COLOUR = "#2b6cb0"
STATE_EDGE = "#6b3fa0"


def new_figure(width: float = 7.0, height: float = 5.0, **subplots) -> tuple[Figure, np.ndarray]:
    """A figure on an Agg canvas with a grid of axes (always returned as a 2D array), with the
    fixed margins of the rcParams above (adjust with ``fig.subplots_adjust``)."""
    fig = Figure(figsize=(width, height))
    axes = fig.subplots(squeeze=False, **subplots)
    return fig, axes


def floor_axes(ax, title: str = "") -> None:
    """Equal metric axes for a floor plan."""
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)


def draw_plan(ax, plan: FloorPlan | None) -> None:
    """A floor plan under everything: its image at its extent, its GeoJSON lines."""
    if plan is None:
        return
    if plan.image is not None:
        x0, y0, x1, y1 = plan.extent
        ax.imshow(plan.image, extent=(x0, x1, y0, y1), zorder=-1, interpolation="antialiased")
    for line in plan.lines:
        ax.plot(line[:, 0], line[:, 1], color="0.35", lw=0.8, zorder=-1)


def draw_map(ax, occ: OccupancyMap | None, over_plan: bool = False) -> None:
    """The occupancy grid in grey (free light, occupied dark, unknown mid grey), cropped; over a
    plan only the occupied cells, so the plan shows through."""
    if occ is None:
        return
    if over_plan:
        x0, x1, y0, y1 = occ.extent
        walls = np.zeros(occ.image.shape + (4,))
        walls[occ.image < 100] = (0.1, 0.15, 0.3, 0.8)
        ax.imshow(walls, extent=(x0, x1, y0, y1), zorder=0)
        return
    known = occ.image != 205
    if not known.any():
        return
    rows = np.flatnonzero(known.any(axis=1))
    cols = np.flatnonzero(known.any(axis=0))
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    h = occ.image.shape[0]
    x0, _, y0, _ = occ.extent
    res = occ.resolution
    extent = (x0 + c0 * res, x0 + c1 * res, y0 + (h - r1) * res, y0 + (h - r0) * res)
    shade = np.where(occ.image[r0:r1, c0:c1] == 205, 225, occ.image[r0:r1, c0:c1])
    ax.imshow(shade, cmap="gray", vmin=0, vmax=255, extent=extent, zorder=0, alpha=0.9)


def draw_path(ax, xy: np.ndarray, max_points: int = 3000, colour: str = PATH_COLOUR) -> None:
    """A path (decimated to ``max_points``) with its start and end marked."""
    if len(xy) == 0:
        return
    step = max(1, int(np.ceil(len(xy) / max_points)))
    shown = np.vstack([xy[::step], xy[-1:]])
    ax.plot(shown[:, 0], shown[:, 1], color=colour, lw=1.0, alpha=0.85, zorder=3, label="path")
    ax.plot(*xy[0], marker="^", ms=10, color=START_COLOUR, mec="white", zorder=6, label="start")
    ax.plot(*xy[-1], marker="s", ms=9, color=END_COLOUR, mec="white", zorder=6, label="end")


def draw_states(
    ax,
    x: np.ndarray,
    y: np.ndarray,
    size: np.ndarray,
    ids: np.ndarray,
    gid: Callable[[int], str] | None = None,
    colours: np.ndarray | None = None,
    numbers: bool = True,
) -> None:
    """States as numbered squares of their size, each an SVG group ``gid(id)`` when given."""
    for k in range(len(ids)):  # one artist per state, so each gets its own SVG id
        half = size[k] / 2
        face = colours[k] if colours is not None else (0.42, 0.25, 0.63, 0.12)
        rect = Rectangle(
            (x[k] - half, y[k] - half), size[k], size[k], facecolor=face,
            edgecolor=STATE_EDGE, lw=0.8, zorder=4,
        )
        if gid is not None:
            rect.set_gid(gid(int(ids[k])))
        ax.add_patch(rect)
    if numbers and len(ids):
        fontsize = float(np.clip(70 / np.sqrt(len(ids)), 4, 8))
        for k in range(len(ids)):
            ax.text(x[k], y[k], str(int(ids[k])), ha="center", va="center",
                    fontsize=fontsize, color="#3b1f5e", zorder=5)


def draw_edges(ax, a: np.ndarray, b: np.ndarray, colour: str, lw: float = 0.8, **kw) -> None:
    """Segments from points ``a`` (E, 2) to ``b`` (E, 2) as one collection."""
    if len(a):
        ax.add_collection(LineCollection(np.stack([a, b], axis=1), colors=colour, lw=lw, **kw))


def index_of(ids: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions in ``ids`` of each ``wanted`` id, and a mask of the ids that were found."""
    ids = np.asarray(ids)
    wanted = np.asarray(wanted)
    if len(ids) == 0:
        return np.zeros(wanted.shape, dtype=int), np.zeros(wanted.shape, dtype=bool)
    order = np.argsort(ids)
    pos = np.clip(np.searchsorted(ids[order], wanted), 0, len(ids) - 1)
    found = ids[order][pos] == wanted
    return order[pos], found

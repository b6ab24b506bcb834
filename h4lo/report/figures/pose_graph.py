"""The SLAM pose graph: nodes, odometry edges and loop closures."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from h4lo.report.figures import style


def pose_graph_figure(
    node_id: np.ndarray, x: np.ndarray, y: np.ndarray,
    edge_from: np.ndarray, edge_to: np.ndarray, edge_kind: np.ndarray, title: str,
) -> Figure:
    """Odometry edges grey, loop closures red, loops the back end pruned as outliers dotted."""
    fig, axes = style.new_figure(7.5, 5.5)
    ax = axes[0, 0]
    a, found_a = style.index_of(node_id, edge_from)
    b, found_b = style.index_of(node_id, edge_to)
    known = found_a & found_b
    a, b = a[known], b[known]
    kinds = edge_kind[known]
    xy = np.column_stack([x, y])
    odometry, loop, pruned = kinds == "odometry", kinds == "loop", kinds == "pruned_loop"
    style.draw_edges(ax, xy[a[odometry]], xy[b[odometry]], "0.55", lw=0.8, zorder=1)
    style.draw_edges(ax, xy[a[loop]], xy[b[loop]], style.END_COLOUR, lw=1.2, zorder=2)
    ax.plot(x, y, ".", ms=2.5, color=style.PATH_COLOUR, zorder=3, label=f"{len(x)} nodes")
    ax.plot([], [], color="0.55", label=f"{int(np.sum(odometry))} odometry edges")
    ax.plot([], [], color=style.END_COLOUR, label=f"{int(np.sum(loop))} loop closures")
    if pruned.any():
        style.draw_edges(ax, xy[a[pruned]], xy[b[pruned]], style.END_COLOUR, lw=0.8, zorder=2, ls=":",
                         alpha=0.5)
        ax.plot([], [], color=style.END_COLOUR, ls=":", alpha=0.5, label=f"{int(np.sum(pruned))} pruned loops")
    ax.legend(loc="upper right", fontsize=7)
    style.floor_axes(ax, title)
    return fig

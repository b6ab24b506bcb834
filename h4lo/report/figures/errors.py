"""Localisation errors: CDF, error along time, and mean error per state on the floor plan."""

from __future__ import annotations

from typing import Callable

import matplotlib
import numpy as np
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from h4lo.mapfiles import OccupancyMap
from h4lo.plans import FloorPlan
from h4lo.report.figures import style


def cdf_figure(curves: dict[str, np.ndarray], title: str) -> Figure:
    """Empirical CDFs of errors (m), one curve per name, medians marked."""
    fig, axes = style.new_figure(6.0, 3.8)
    ax = axes[0, 0]
    for name, errors in curves.items():
        e = np.sort(errors[np.isfinite(errors)])
        if len(e) == 0:
            continue
        frac = np.arange(1, len(e) + 1) / len(e)
        line, = ax.step(e, frac, where="post", label=f"{name} (median {np.median(e):.2f} m)")
        ax.plot(np.median(e), 0.5, "o", color=line.get_color(), ms=4)
    ax.axhline(0.5, color="0.8", lw=0.8, zorder=0)
    ax.set_xlabel("error (m)")
    ax.set_ylabel("fraction of estimates")
    ax.set_ylim(0, 1.01)
    ax.set_xlim(left=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title)
    return fig


def error_time_figure(t: np.ndarray, error: np.ndarray, window: int, title: str) -> Figure:
    """Error per estimate along the session, with a running median over ``window`` estimates."""
    fig, axes = style.new_figure(9.0, 3.0)
    fig.subplots_adjust(bottom=0.17, left=0.07)
    ax = axes[0, 0]
    rel = t - t[0]
    ax.plot(rel, error, ".", ms=2, color="0.55", label="estimate")
    if len(error) >= window > 1:
        from scipy.ndimage import median_filter

        ax.plot(rel, median_filter(error, size=window, mode="nearest"), color=style.END_COLOUR,
                lw=1.4, label=f"running median ({window})")
    ax.set_xlabel("time since start (s)")
    ax.set_ylabel("error (m)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title)
    return fig


def error_per_state(
    true_xy: np.ndarray, error: np.ndarray, states_xy: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mean error and count per state, assigning each estimate to the state nearest its truth
    (used when there are no labels to say which state the surveyor was in)."""
    from scipy.spatial import cKDTree

    ok = np.isfinite(error) & np.all(np.isfinite(true_xy), axis=1)
    nearest = cKDTree(states_xy).query(true_xy[ok], k=1)[1]
    count = np.bincount(nearest, minlength=len(states_xy))
    total = np.bincount(nearest, weights=error[ok], minlength=len(states_xy))
    with np.errstate(invalid="ignore", divide="ignore"):
        return total / count, count


def state_at_times(labels: dict[str, np.ndarray] | None, t: np.ndarray) -> np.ndarray | None:
    """The labelled state of the RSS sample at each time ``t`` (-1 where none matches within
    1 ms), or None without labels. Estimates and labels are both one row per RSS sample."""
    if labels is None or len(labels["t"]) == 0:
        return None
    order = np.argsort(labels["t"], kind="stable")
    lt = labels["t"][order]
    pos = np.clip(np.searchsorted(lt, t), 1, len(lt) - 1) if len(lt) > 1 else np.zeros(len(t), int)
    nearer = np.where(np.abs(lt[pos - 1] - t) < np.abs(lt[pos] - t), pos - 1, pos) if len(lt) > 1 else pos
    state = labels["state"][order][nearer].astype(int)
    state[np.abs(lt[nearer] - t) > 1e-3] = -1
    return state


def mean_by_state(state: np.ndarray, error: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Mean error of the estimates made in each state of ``ids`` (NaN where there are none)."""
    ok = (state >= 0) & np.isfinite(error)
    total = np.zeros(len(ids))
    count = np.zeros(len(ids))
    idx, found = style.index_of(ids, state[ok])
    np.add.at(total, idx[found], error[ok][found])
    np.add.at(count, idx[found], 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return total / count


def error_map_figure(
    occ: OccupancyMap | None,
    states: dict[str, np.ndarray],
    mean_error: np.ndarray,
    title: str,
    gid: Callable[[int], str] | None = None,
) -> Figure:
    """States coloured by the mean error of the estimates whose true position lies in them."""
    fig, axes = style.new_figure(7.5, 5.2)
    ax = axes[0, 0]
    finite = mean_error[np.isfinite(mean_error)]
    norm = Normalize(0, float(np.percentile(finite, 95)) if len(finite) else 1.0)
    cmap = matplotlib.colormaps["magma_r"]
    colours = cmap(norm(np.nan_to_num(mean_error, nan=0.0)))
    colours[~np.isfinite(mean_error)] = (0.9, 0.9, 0.9, 0.5)
    style.draw_map(ax, occ)
    style.draw_states(ax, states["x"], states["y"], states["size"], states["id"], gid=gid,
                      colours=colours, numbers=False)
    fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax,
                 label="mean error (m)", shrink=0.8)
    style.floor_axes(ax, title)
    ax.autoscale_view()
    return fig


def track_figure(
    occ: OccupancyMap | None,
    plan: FloorPlan | None,
    xy: np.ndarray,
    confidence: np.ndarray | None,
    checkpoints: list[dict],
    title: str,
) -> Figure:
    """The estimated track on the plan and map, each estimate coloured by its confidence, and the
    checkpoints (the surveyor's marks) joined to the estimate that scored them, with the error."""
    fig, axes = style.new_figure(7.5, 5.5)
    ax = axes[0, 0]
    style.draw_plan(ax, plan)
    style.draw_map(ax, occ, over_plan=plan is not None)
    if len(xy):
        c = np.clip(confidence, 0, 1) if confidence is not None else np.full(len(xy), 0.5)
        dots = ax.scatter(xy[:, 0], xy[:, 1], c=c, cmap="RdYlGn", vmin=0, vmax=1, s=6, lw=0, alpha=0.7, zorder=3)
        if confidence is not None:
            fig.colorbar(dots, ax=ax, label="confidence (posterior of the state)", shrink=0.8)
    for k, cp in enumerate(checkpoints):
        ax.plot(cp["x"], cp["y"], marker="X", ms=9, color="k", mec="white", zorder=6,
                label="checkpoint" if k == 0 else None)
        if cp.get("error") is not None:
            ax.plot([cp["x"], cp["est_x"]], [cp["y"], cp["est_y"]], color=style.END_COLOUR, lw=1.2, zorder=5)
            ax.annotate(f"{cp['error']:.1f} m", (cp["x"], cp["y"]), xytext=(5, 5), textcoords="offset points",
                        fontsize=7, zorder=7)
    style.floor_axes(ax, title)
    ax.autoscale_view()
    if checkpoints:
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    return fig

"""Several sessions or model dirs side by side: error statistics, CDFs and state maps."""

from __future__ import annotations

import hashlib
import html
from collections import Counter
from typing import Any

import numpy as np

from h4lo import jsonfiles
from h4lo.errors import H4loError
from h4lo.report.context import ReportContext
from h4lo.report.figures import errors, floorplan
from h4lo.report.section import MissingArtefact, Section
from h4lo.report.sections import localisation_errors, stats_table


def unique_names(names: list[str]) -> list[str]:
    """Names made unique by numbering repeats (``walk``, ``walk (2)``)."""
    seen: Counter[str] = Counter()
    out = []
    for name in names:
        seen[name] += 1
        out.append(name if seen[name] == 1 else f"{name} ({seen[name]})")
    return out


def _safe(fn, *args) -> tuple[Any, str | None]:
    try:
        return fn(*args), None
    except MissingArtefact as exc:
        return None, "missing: " + ", ".join(exc.what)
    except H4loError as exc:
        return None, str(exc)


def compare(
    contexts: list[ReportContext], labels: list[str]
) -> tuple[list[dict[str, str]], list[Section]]:
    """Rows of the experiments table and the comparison's sections."""
    rows, stats, curves, problems = [], {}, {}, []
    for ctx, label in zip(contexts, labels):
        states, _ = _safe(ctx.states)
        lab, _ = _safe(ctx.labels)
        located, problem = _safe(localisation_errors, ctx)
        stage, st, est = located if located else ("–", {}, None)
        if problem:
            problems.append(f"{label}: {problem}")
        if st:
            stats[label] = st
        if est is not None:
            curves[label] = est["error"]
        rows.append({
            "name": label, "kind": ctx.kind, "method": method(ctx),
            "states": str(len(states)) if states is not None else "–",
            "samples": str(int(np.sum(lab["state"] >= 0))) if lab is not None else "–",
            "stage": stage,
            "median": f"{st['median']:.2f}" if "median" in st else "–",
            "p90": f"{st['p90']:.2f}" if "p90" in st else "–",
        })
    sections = []
    notes = "".join(f'<p class="missing">{html.escape(p)}</p>' for p in problems)
    table = stats_table(stats) if stats else '<p class="missing">no experiment has errors</p>'
    sections.append(Section("Error statistics per experiment", table + notes, 10))
    if curves:
        fig = errors.cdf_figure(curves, "localisation error CDF")
        sections.append(Section("Error CDFs", ReportContext.png(fig, "error CDFs"), 20))
    sections.append(Section("States side by side", _state_maps(contexts, labels), 30))
    return rows, sections


def method(ctx: ReportContext) -> str:
    """Which plugins made an experiment's results, from their provenance: ``states → fingerprints``."""
    if ctx.kind == "model":
        made = _provenance(ctx, "provenance.json")
        states, fingerprints = made.get("states_plugin"), made.get("plugin")
    else:
        located, _ = _safe(ctx.localisation)
        made = _provenance(ctx, f"derived/{located[0] if located else 'localisation'}/provenance.json")
        fingerprints = made.get("plugin")
        states = made.get("states_plugin") or _provenance(ctx, "derived/states/provenance.json").get("plugin")
    return f"{states or '?'} → {fingerprints or '?'}"


def _provenance(ctx: ReportContext, rel: str) -> dict:
    found, _ = _safe(lambda: jsonfiles.read_json(ctx.need(rel)[0]))
    return found or {}


def _state_maps(contexts: list[ReportContext], labels: list[str]) -> str:
    """One map per distinct state set and walk, naming the experiments (and their methods) that share it."""
    cells: list[str | list] = []  # a note, or [ctx, states, the experiments sharing the map]
    by_key: dict[str, list] = {}
    for ctx, label in zip(contexts, labels):
        states, problem = _safe(ctx.states)
        if states is None:
            cells.append(f'<div><h3>{html.escape(label)}</h3><p class="missing">{html.escape(str(problem))}</p></div>')
            continue
        traj, _ = _safe(ctx.trajectory)
        key = hashlib.sha256(np.concatenate([states.centres.ravel(), states.size, states.floor,
                                             traj.poses.ravel() if traj is not None else []]).tobytes()).hexdigest()
        if key not in by_key:
            by_key[key] = [ctx, states, []]
            cells.append(by_key[key])
        by_key[key][2].append(f"{label} ({method(ctx)})")
    return ('<div style="display:grid;grid-template-columns:repeat(auto-fit,minmax(420px,1fr));gap:12px">'
            + "".join(cell if isinstance(cell, str) else _state_map(*cell) for cell in cells) + "</div>")


def _state_map(ctx: ReportContext, states, users: list[str]) -> str:
    """The states of the floor with the most states, over the walk and map of ``ctx``."""
    floor = int(np.bincount(states.floor - states.floor.min()).argmax() + states.floor.min())
    pick = states.on_floor(floor)
    fs = {k: getattr(states, k)[pick] for k in ("id", "x", "y", "size")}
    traj, _ = _safe(ctx.trajectory)
    xy = traj.xy[ctx.trajectory_floors(traj) == floor] if traj is not None else np.zeros((0, 2))
    occ, _ = _safe(ctx.occupancy_map, floor)
    fig = floorplan.floorplan_figure(occ, xy, fs, f"{len(fs['id'])} states, {ctx.floor_name(floor)}")
    names = ", ".join(html.escape(u) for u in users)
    return f"<div>{ReportContext.png(fig, f'states of {users[0]}', dpi=80)}<p>states of {names}</p></div>"

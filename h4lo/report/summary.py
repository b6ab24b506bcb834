"""The report's headline figures and the per-state details behind the interactive maps."""

from __future__ import annotations

from typing import Any

import numpy as np

from h4lo.errors import H4loError
from h4lo import jsonfiles
from h4lo.report.context import ReportContext
from h4lo.report.section import MissingArtefact


def _try(fn, *args) -> Any:
    """``fn(*args)``, or None when its input is missing or corrupt (sections name the problem)."""
    try:
        return fn(*args)
    except (MissingArtefact, H4loError):
        return None


def _duration(seconds: float) -> str:
    minutes, sec = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min" if hours else f"{minutes} min {sec:02d} s"


def _plugin(ctx: ReportContext, stage: str) -> str:
    if ctx.session is None or not ctx.session.has_derived(stage):
        return ""
    prov = _try(ctx.session.read_provenance, stage) or {}
    plugin = prov.get("plugin", "")
    return f"{plugin} {prov.get('version', '')}".strip() if isinstance(plugin, str) else ""


def _join(*parts: str) -> str:
    return " · ".join(p for p in parts if p)


def summary_cards(ctx: ReportContext) -> list[dict[str, str]]:
    """Label/value/detail cards: session, devices, duration, distance, states, headline errors."""
    from h4lo.report.sections import localisation_errors

    cards = [{"label": ctx.kind, "value": ctx.name,
              "detail": str(ctx.manifest.get("created", ""))}]
    devices = ctx.manifest.get("devices", [])
    if ctx.kind == "session":
        names = ", ".join(str(d.get("model") or d.get("type") or d.get("id", "?")) for d in devices)
        cards.append({"label": "devices", "value": str(len(devices)), "detail": names or "none listed"})
    if ctx.kind == "model" and ctx.has("provenance.json"):
        prov = _try(jsonfiles.read_json, ctx.path("provenance.json")) or {}
        sessions = prov.get("sessions", [])
        cards.append({"label": "trained on", "value": f"{len(sessions)} session{'s' if len(sessions) != 1 else ''}",
                      "detail": _join(str(prov.get("plugin", "")), str(prov.get("states_plugin", "")))})
    times = _try(ctx.stream_times) or {}
    spans = [(t[0], t[-1]) for t in times.values() if len(t)]
    traj = _try(ctx.trajectory)
    if spans:
        t0, t1 = min(s[0] for s in spans), max(s[1] for s in spans)
        cards.append({"label": "duration", "value": _duration(t1 - t0),
                      "detail": f"{len(times)} streams"})
    elif traj is not None and len(traj) > 1:
        cards.append({"label": "duration", "value": _duration(traj.t[-1] - traj.t[0]), "detail": "poses"})
    if traj is not None:
        cards.append({"label": "distance walked", "value": f"{traj.distance():.0f} m",
                      "detail": _join(f"{len(traj)} poses", _plugin(ctx, "poses"))})
    states = _try(ctx.states)
    if states is not None:
        floors = len(np.unique(states.floor))
        cards.append({"label": "states", "value": str(len(states)),
                      "detail": _join(f"{floors} floor{'s' if floors != 1 else ''}", _plugin(ctx, "states"))})
    labels = _try(ctx.labels)
    if labels is not None:
        labelled = int(np.sum(labels["state"] >= 0))
        cards.append({"label": "RSS samples", "value": f"{len(labels['t'])}",
                      "detail": f"{labelled} labelled, {len(np.unique(labels['ap']))} access points"})
    located = _try(localisation_errors, ctx)
    if located is not None:
        stage, stats, _ = located
        if "median" in stats:
            detail = f"p90 {stats['p90']:.2f} m, mean {stats['mean']:.2f} m" if "p90" in stats else ""
            name = "localisation" if stage == "localisation" else "self-evaluation"
            cards.append({"label": f"median error ({name})", "value": f"{stats['median']:.2f} m",
                          "detail": f"{detail}, n = {stats.get('n', '?')}".strip(", ")})
    return cards


def notes(ctx: ReportContext) -> str:
    """The operator's notes from the manifest."""
    return str(ctx.manifest.get("notes", "") or "")


def state_details(ctx: ReportContext) -> dict[str, dict]:
    """Per state: floor, centre, size, sample and pose counts, and mean RSS per access point.

    RSS means come from the radio map when there is one, else from the labelled samples.
    """
    states = _try(ctx.states)
    if states is None:
        return {}
    means = _try(_means_from_radio_map, ctx) or _try(_means_from_labels, ctx) or {}
    return {
        str(int(i)): {
            "floor": int(f), "x": float(x), "y": float(y), "size": float(s),
            "n_samples": int(n), "n_poses": int(p), "rss": means.get(int(i), {}),
        }
        for i, f, x, y, s, n, p in zip(states.id, states.floor, states.x, states.y, states.size,
                                       states.n_samples, states.n_poses)
    }


def _grouped(state: np.ndarray, ap: np.ndarray, value: np.ndarray) -> dict[int, dict[str, float]]:
    """Mean of ``value`` per (state, ap) pair."""
    ok = np.isfinite(value) & (state >= 0)
    state, ap, value = state[ok].astype(int), ap[ok].astype(str), value[ok]
    aps, ap_index = np.unique(ap, return_inverse=True)
    key = state.astype(np.int64) * len(aps) + ap_index
    keys, inverse = np.unique(key, return_inverse=True)
    mean = np.bincount(inverse, weights=value) / np.bincount(inverse)
    out: dict[int, dict[str, float]] = {}
    for k, m in zip(keys.tolist(), np.round(mean, 1).tolist()):
        out.setdefault(k // len(aps), {})[str(aps[k % len(aps)])] = m
    return out


def _means_from_radio_map(ctx: ReportContext) -> dict[int, dict[str, float]]:
    rm = ctx.radio_map()
    return _grouped(rm["state"], rm["ap"], rm["mean"])


def _means_from_labels(ctx: ReportContext) -> dict[int, dict[str, float]]:
    labels = ctx.labels()
    return _grouped(labels["state"], labels["ap"], labels["rssi"])

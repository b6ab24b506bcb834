"""Loop closures of a session's pose graph: list them with score and residual, reject or restore one.

A loop is named by the times of its two scans (the submap's anchor scan and the matched scan, as
``graph.json`` gives them), so a rejection survives a re-run that numbers the nodes otherwise. It
is kept in the poses stage's ``rejected_loops`` parameter of the session's own ``h4lo.toml``, which
``h4lo run`` and ``h4lo poses`` read: the next run of the poses plugin reproduces it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from h4lo.errors import H4loError
from h4lo.geometry import relative, wrap_angle
from h4lo.jsonfiles import read_json
from h4lo.session import Session

TIME_TOLERANCE_S = 1e-3  # a named loop matches graph.json times this close


@dataclass(frozen=True)
class Loop:
    """One loop edge of graph.json with its residual under the optimised poses."""

    index: int           # position among the graph's loop edges
    t_from: float        # time of the submap's anchor scan (s, session clock)
    t_to: float          # time of the matched scan
    kind: str            # "loop" (kept) or "pruned_loop" (dropped by the back end)
    score: float | None
    residual_m: float    # translation the optimised graph disagrees with the match by
    residual_deg: float
    x_from: float
    y_from: float
    x_to: float
    y_to: float


def read_graph(session: Session) -> dict:
    """``derived/poses/graph.json``; H4loError when missing or malformed."""
    path = session.derived_dir("poses") / "graph.json"
    if not path.is_file():
        raise H4loError(f"{path}: no pose graph (run 'h4lo poses {session.path}' with a plugin that writes one)")
    graph = read_json(path, required=("nodes", "edges"))
    try:
        nodes = {int(n["id"]): n for n in graph["nodes"]}
        edges = list(graph["edges"])
    except (KeyError, TypeError, ValueError) as exc:
        raise H4loError(f"{path}: malformed pose graph ({exc})") from None
    return {"nodes": nodes, "edges": edges}


def list_loops(session: Session) -> list[Loop]:
    """Every loop edge (kept and pruned) with score and residual, in graph order."""
    graph = read_graph(session)
    nodes = graph["nodes"]
    out = []
    for e in graph["edges"]:
        if e.get("kind") not in ("loop", "pruned_loop"):
            continue
        a, b = nodes.get(int(e["from"])), nodes.get(int(e["to"]))
        if a is None or b is None:
            raise H4loError(f"{session.derived_dir('poses') / 'graph.json'}: edge {e['from']}-{e['to']} names a missing node")
        pa = np.array([a["x"], a["y"], a["yaw"]], float)
        pb = np.array([b["x"], b["y"], b["yaw"]], float)
        res = relative(pa, pb) - np.array([e["dx"], e["dy"], e["dyaw"]], float)
        out.append(Loop(len(out), float(a["t"]), float(b["t"]), str(e["kind"]),
                        None if e.get("score") is None else float(e["score"]),
                        float(np.hypot(res[0], res[1])), float(np.degrees(abs(wrap_angle(res[2])))),
                        float(a["x"]), float(a["y"]), float(b["x"]), float(b["y"])))
    return out


def rejected_loops(session: Session) -> list[list[float]]:
    """The ``[t_submap, t_scan]`` pairs the session's own h4lo.toml rejects for its poses plugin."""
    from h4lo.pipeline import session_config

    table = session_config(session).get("poses", {})
    name = _param_name(_poses_plugin(session))
    for part in name.split("."):
        table = table.get(part, {}) if isinstance(table, dict) else {}
    return [[float(a), float(b)] for a, b in table] if isinstance(table, list) else []


def set_rejected(session: Session, t_from: float, t_to: float, rejected: bool) -> list[list[float]]:
    """Reject (or restore) the loop between the scans at ``t_from`` and ``t_to``; returns the new
    list. The poses stage must run again to re-optimise (``h4lo run`` does)."""
    from h4lo.pipeline import set_session_param

    plugin = _poses_plugin(session)
    pairs = [p for p in rejected_loops(session)
             if not (abs(p[0] - t_from) <= TIME_TOLERANCE_S and abs(p[1] - t_to) <= TIME_TOLERANCE_S)]
    if rejected:
        if not any(abs(lp.t_from - t_from) <= TIME_TOLERANCE_S and abs(lp.t_to - t_to) <= TIME_TOLERANCE_S
                   for lp in list_loops(session)):
            raise H4loError(f"{session.path}: no loop closure between the scans at {t_from} s and {t_to} s "
                            f"(see 'h4lo loops {session.path}')")
        pairs.append([float(t_from), float(t_to)])
    set_session_param(session, "poses", _param_name(plugin), pairs or None, plugin=plugin)
    return pairs


def _poses_plugin(session: Session) -> str:
    if not session.has_derived("poses"):
        raise H4loError(f"{session.path}: no poses yet (run 'h4lo poses {session.path}')")
    return str(session.read_provenance("poses").get("plugin", "grid"))


def _param_name(plugin: str) -> str:
    """The dotted name of the plugin's ``rejected_loops`` parameter (it may sit in a group)."""
    from h4lo.params import describe
    from h4lo.plugins import load_plugin

    names = [p.name for p in describe(load_plugin("poses", plugin).Params) if p.name.rsplit(".", 1)[-1] == "rejected_loops"]
    if not names:
        raise H4loError(f"poses plugin {plugin!r} has no rejected_loops parameter; its loops cannot be rejected")
    return names[0]

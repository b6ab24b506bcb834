"""Loop closures of a session's pose graph (``derived/poses/graph.json``), listed with score and residual.

A loop is named by the times of its two scans (the submap's anchor scan and the matched scan, as
``graph.json`` gives them), so a rejection survives a re-run that numbers the nodes otherwise (see
:mod:`h4lo.session_edits`).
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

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
    edges = [e for e in graph["edges"] if e.get("kind") in ("loop", "pruned_loop")]
    path = session.derived_dir("poses") / "graph.json"
    try:
        ends = [(nodes[int(e["from"])], nodes[int(e["to"])]) for e in edges]
    except KeyError:
        e = next(e for e in edges if int(e["from"]) not in nodes or int(e["to"]) not in nodes)
        raise H4loError(f"{path}: edge {e['from']}-{e['to']} names a missing node") from None
    try:
        a = np.array([[n[k] for k in ("t", "x", "y", "yaw")] for n, _ in ends], float).reshape(-1, 4)
        b = np.array([[n[k] for k in ("t", "x", "y", "yaw")] for _, n in ends], float).reshape(-1, 4)
        z = np.array([[e["dx"], e["dy"], e["dyaw"]] for e in edges], float).reshape(-1, 3)
    except (KeyError, TypeError, ValueError) as exc:
        raise H4loError(f"{path}: malformed loop edge or node ({exc})") from None
    res = relative(a[:, 1:], b[:, 1:]) - z
    dist, deg = np.hypot(res[:, 0], res[:, 1]), np.degrees(np.abs(wrap_angle(res[:, 2])))
    return [Loop(k, float(a[k, 0]), float(b[k, 0]), str(e["kind"]), None if e.get("score") is None else float(e["score"]),
                 float(dist[k]), float(deg[k]), float(a[k, 1]), float(a[k, 2]), float(b[k, 1]), float(b[k, 2]))
            for k, e in enumerate(edges)]

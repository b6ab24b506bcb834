"""A surveyor's edits kept in a session's own ``h4lo.toml``, as parameters of the stage they change,
so that ``h4lo run`` reproduces them: rejected loop closures (the poses plugin's
``rejected_loops``) and state edits (the states plugin's ``split``, ``merge``, ``exclude``; see
:mod:`h4lo.states.edits`). The workbench and the commands ``h4lo loops`` and ``h4lo state`` call
these."""
from __future__ import annotations

from h4lo.errors import H4loError
from h4lo.loops import TIME_TOLERANCE_S, list_loops
from h4lo.params import describe
from h4lo.pipeline import session_config, set_session_param
from h4lo.plugins import load_plugin
from h4lo.session import Session
from h4lo.states.edits import check_edits


def rejected_loops(session: Session) -> list[list[float]]:
    """The ``[t_submap, t_scan]`` pairs the session's own h4lo.toml rejects for its poses plugin."""
    table = session_config(session).get("poses", {})
    name = _param_name(_poses_plugin(session))
    for part in name.split("."):
        table = table.get(part, {}) if isinstance(table, dict) else {}
    return [[float(a), float(b)] for a, b in table] if isinstance(table, list) else []


def set_rejected(session: Session, t_from: float, t_to: float, rejected: bool) -> list[list[float]]:
    """Reject (or restore) the loop between the scans at ``t_from`` and ``t_to``; returns the new
    list. The poses stage must run again to re-optimise (``h4lo run`` does)."""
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
    names = [p.name for p in describe(load_plugin("poses", plugin).Params) if p.name.rsplit(".", 1)[-1] == "rejected_loops"]
    if not names:
        raise H4loError(f"poses plugin {plugin!r} has no rejected_loops parameter; its loops cannot be rejected")
    return names[0]


def state_edits(session: Session) -> dict[str, list]:
    """The ``split``, ``merge`` and ``exclude`` edits in the session's own h4lo.toml."""
    table = session_config(session).get("states", {})
    return {k: [list(map(float, e)) for e in table.get(k, [])] for k in ("split", "merge", "exclude")}


def add_state_edit(session: Session, action: str, values: list[float], floor: int) -> dict[str, list]:
    """Keep one edit (``split`` x, y, deg; ``merge`` x1, y1, x2, y2; ``exclude`` x, y; building
    metres on ``floor``) in the session's own h4lo.toml for its states plugin; the next run of
    the states stage applies it. Returns every edit."""
    if action == "split":
        item = [values[0], values[1], floor, values[2]]
    elif action == "merge":
        item = [*values[:4], floor]
    elif action == "exclude":
        item = [values[0], values[1], floor]
    else:
        raise ValueError(f"expected split, merge or exclude, got {action!r}")
    try:
        check_edits(*([item] if a == action else [] for a in ("split", "merge", "exclude")))
    except ValueError as exc:
        raise H4loError(f"state {action}: {exc}") from None
    edits = state_edits(session)
    edits[action].append([float(v) for v in item])
    set_session_param(session, "states", action, edits[action], plugin=_states_plugin(session))
    return edits


def clear_state_edits(session: Session) -> None:
    """Drop every state edit of the session's own h4lo.toml."""
    for action in ("split", "merge", "exclude"):
        set_session_param(session, "states", action, None)


def _states_plugin(session: Session) -> str:
    if session.has_derived("states"):
        return str(session.read_provenance("states").get("plugin", "buffer"))
    return "buffer"

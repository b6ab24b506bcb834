"""Commands that edit what a surveyor knows of a session: ``floor``, ``room``, ``loops``, ``state``
and ``checkpoint`` (the workbench calls the same library functions)."""
from __future__ import annotations

from pathlib import Path

import click

from h4lo.cli_output import emit
from h4lo.errors import H4loError

session_argument = click.argument("session", type=click.Path(path_type=Path))


def _numbers(text: str, n: int, what: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != n:
        raise H4loError(f"{what} {text!r}: expected {n} comma-separated numbers")
    return values


@click.command()
@session_argument
@click.argument("index", type=int)
@click.option("--name", help="The floor's name.")
@click.option("--height", type=float, help="The floor's height (m); needed for a new floor.")
@click.option("--plan", "plan_file", type=click.Path(path_type=Path, dir_okay=False),
              help="A floor plan: PNG, JPEG, PDF (first page) or GeoJSON in building metres.")
@click.option("--extent", help="x0,y0,x1,y1: building metres of the plan image's lower-left and upper-right corners.")
@click.option("--scale", help="x1,y1,x2,y2,metres: two points on the plan as placed now and their true distance.")
@click.option("--json", "json_mode", is_flag=True)
def floor(session, index, name, height, plan_file, extent, scale, json_mode):
    """Name floor INDEX of SESSION, set its height, attach and place its plan."""
    from h4lo import plans
    from h4lo.session import Session

    opened = Session.open(session)
    entry = plans.set_floor(opened, index, name=name, height=height)
    if plan_file is not None:
        if not plan_file.is_file():
            raise H4loError(f"{plan_file}: no such file")
        entry = plans.attach_plan(opened, index, plan_file.read_bytes(), str(plan_file))
    if extent is not None:
        entry = plans.set_extent(opened, index, _numbers(extent, 4, "--extent"))
    if scale is not None:
        x1, y1, x2, y2, metres = _numbers(scale, 5, "--scale")
        entry = plans.set_scale(opened, index, (x1, y1), (x2, y2), metres)
    emit(entry, json_mode, [f"{session}: floor {index}: " + ", ".join(f"{k} {v}" for k, v in entry.items() if k != "index")])


@click.command()
@session_argument
@click.argument("name")
@click.option("--floor", "floor_index", type=int, default=0, show_default=True)
@click.option("--polygon", help="x,y;x,y;x,y: the room's outline in building metres.")
@click.option("--delete", is_flag=True, help="Remove the room.")
@click.option("--json", "json_mode", is_flag=True)
def room(session, name, floor_index, polygon, delete, json_mode):
    """Name a room (or zone) of SESSION by its polygon; the states stage names states by it."""
    from h4lo import rooms
    from h4lo.session import Session

    opened = Session.open(session)
    if delete:
        rooms.delete_room(opened, name)
        emit({"deleted": name}, json_mode, [f"{session}: room {name!r} removed"])
        return
    if polygon is None:
        raise H4loError("h4lo room: give --polygon x,y;x,y;x,y or --delete")
    made = rooms.set_room(opened, name, floor_index, rooms.parse_polygon(polygon))
    emit(made, json_mode, [f"{session}: room {name!r} on floor {floor_index} ({len(made['polygon'])} corners); "
                           f"'h4lo run {session}' names the states"])


@click.command()
@session_argument
@click.option("--reject", help="T_SUBMAP,T_SCAN: reject the loop between the scans at these times.")
@click.option("--restore", help="T_SUBMAP,T_SCAN: take a rejection back.")
@click.option("--json", "json_mode", is_flag=True)
def loops(session, reject, restore, json_mode):
    """List SESSION's loop closures (score, residual); reject one or take a rejection back.

    A rejection is kept in the poses parameters of the session's own h4lo.toml; 'h4lo run'
    re-optimises without it."""
    import dataclasses

    from h4lo.loops import list_loops
    from h4lo.session_edits import set_rejected
    from h4lo.session import Session

    opened = Session.open(session)
    if reject or restore:
        ta, tb = _numbers(reject or restore, 2, "--reject" if reject else "--restore")
        pairs = set_rejected(opened, ta, tb, rejected=bool(reject))
        emit({"rejected_loops": pairs}, json_mode,
             [f"{session}: {len(pairs)} rejected loop(s); run 'h4lo run {session}' to re-optimise"])
        return
    found = list_loops(opened)
    rows = [dataclasses.asdict(x) for x in found]
    lines = [f"{x.index:>4} {x.t_from:>12.3f} {x.t_to:>12.3f}  {x.kind:<11} score {x.score if x.score is not None else '-'}"
             f"  residual {x.residual_m:.3f} m {x.residual_deg:.2f} deg" for x in found]
    emit(rows, json_mode, lines or [f"{session}: no loop closures"])


@click.command()
@session_argument
@click.argument("action", type=click.Choice(["split", "merge", "exclude", "clear"]))
@click.argument("values", required=False)
@click.option("--floor", "floor_index", type=int, default=0, show_default=True)
@click.option("--json", "json_mode", is_flag=True)
def state(session, action, values, floor_index, json_mode):
    """Edit SESSION's states by points in building metres: 'split X,Y,DEG', 'merge X1,Y1,X2,Y2',
    'exclude X,Y', or 'clear' (drop every edit). Kept in the session's own h4lo.toml."""
    from h4lo.session import Session
    from h4lo.session_edits import add_state_edit, clear_state_edits

    opened = Session.open(session)
    if action == "clear":
        clear_state_edits(opened)
        emit({"cleared": True}, json_mode, [f"{session}: state edits cleared"])
        return
    n = {"split": 3, "merge": 4, "exclude": 2}[action]
    if values is None:
        raise H4loError(f"h4lo state {action}: expected {n} comma-separated numbers")
    edits = add_state_edit(opened, action, _numbers(values, n, action), floor_index)
    emit(edits, json_mode, [f"{session}: {action} kept; 'h4lo run {session}' applies it"])


@click.command()
@session_argument
@click.option("--add", help="T,X,Y: where the surveyor was at time T (building metres).")
@click.option("--delete", "delete_t", type=float, help="Remove the checkpoint at time T.")
@click.option("--floor", "floor_index", type=int, default=0, show_default=True)
@click.option("--json", "json_mode", is_flag=True)
def checkpoint(session, add, delete_t, floor_index, json_mode):
    """Mark checkpoints of SESSION (checkpoints.csv) and list the localisation error at each."""
    from h4lo.evaluate import checkpoints as cp
    from h4lo.session import Session

    opened = Session.open(session)
    path = opened.path / cp.CHECKPOINTS
    if add is not None:
        t, x, y = _numbers(add, 3, "--add")
        cp.add_checkpoint(path, t, x, y, floor_index)
    if delete_t is not None:
        cp.delete_checkpoint(path, delete_t)
    scored = cp.session_checkpoint_errors(opened)
    lines = [f"t {r['t']:.2f} s  ({r['x']:.2f}, {r['y']:.2f}) floor {r['floor']}  "
             + (f"error {r['error']:.2f} m" if r["error"] is not None else "no estimate near in time")
             for r in scored["checkpoints"]]
    if scored.get("n"):
        lines.append(f"{scored['n']} scored: mean {scored['mean']:.2f} m, median {scored['median']:.2f} m, "
                     f"max {scored['max']:.2f} m; floor right at {scored['floor_hits']}")
    emit(scored, json_mode, lines or [f"{session}: no checkpoints"])


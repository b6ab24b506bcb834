"""Command ``h4lo frame``: put a session into a building frame."""
from __future__ import annotations

from pathlib import Path

import click

from h4lo.cli_output import emit


@click.command()
@click.argument("session", type=click.Path(path_type=Path))
@click.option("--to", "ref", type=click.Path(path_type=Path), help="Reference session: match occupancy maps.")
@click.option("--points", type=click.Path(path_type=Path), help="CSV x,y,bx,by of >= 2 control points.")
@click.option("--checkpoints", is_flag=True,
              help="Control points from the session's checkpoints.csv (where the surveyor was, at >= 2 times).")
@click.option("--transform", help="Known transform x,y,deg (session -> building).")
@click.option("--reference", default="", help="Name of the building frame (with --points/--checkpoints/--transform).")
@click.option("--json", "json_mode", is_flag=True, help="Print the result as JSON.")
def frame(session, ref, points, checkpoints, transform, reference, json_mode):
    """Put SESSION into a building frame (writes [frame] into its session.toml)."""
    from h4lo import frame as fr
    from h4lo.session import Session

    fr.require_one_source(ref, points, checkpoints, transform)
    opened = Session.open(session)
    with opened.locked():
        out = fr.register(opened, to=Session.open(ref) if ref is not None else None,
                          points=fr.read_control_points(points) if points is not None else None,
                          checkpoints=checkpoints,
                          transform=fr.parse_transform(transform) if transform is not None else None,
                          reference=reference)
    lines = [f"{session}: frame {out['reference']!r} by {out['method']}: x {out['x']:.3f} m, "
             f"y {out['y']:.3f} m, yaw {out['yaw_deg']:.2f} deg" + (f" ({out['warning']})" if "warning" in out else "")]
    if out["reference"].startswith("own:"):
        lines.append(f"note: {ref} is not registered to a building, so {session} is now in its own frame "
                     f"{out['reference']!r}; after registering {ref} (--points or --transform), frame {session} to it again")
    emit(out, json_mode, lines)

"""Command ``h4lo frame``: put a session into a building frame."""
from __future__ import annotations

from pathlib import Path

import click

from h4lo.cli_output import emit
from h4lo.errors import H4loError


@click.command()
@click.argument("session", type=click.Path(path_type=Path))
@click.option("--to", "ref", type=click.Path(path_type=Path), help="Reference session: match occupancy maps.")
@click.option("--points", type=click.Path(path_type=Path), help="CSV x,y,bx,by of >= 2 control points.")
@click.option("--transform", help="Known transform x,y,deg (session -> building).")
@click.option("--reference", default="", help="Name of the building frame (with --points/--transform).")
@click.option("--json", "json_mode", is_flag=True, help="Print the result as JSON.")
def frame(session, ref, points, transform, reference, json_mode):
    """Put SESSION into a building frame (writes [frame] into its session.toml)."""
    from h4lo import frame as fr
    from h4lo.session import Session

    if sum(v is not None for v in (ref, points, transform)) != 1:
        raise H4loError("h4lo frame: give exactly one of --to REF_SESSION, --points FILE, --transform x,y,deg")
    opened = Session.open(session)
    with opened.locked():
        pose, name, method, detail = _register(opened, ref, points, transform, reference)
        fr.set_frame(opened, pose, name, method, detail)
    out = {"x": float(pose[0]), "y": float(pose[1]), "yaw_deg": float(pose[2] * 180 / 3.141592653589793),
           "reference": name, "method": method, **detail}
    lines = [f"{session}: frame {name!r} by {method}: x {out['x']:.3f} m, y {out['y']:.3f} m, "
             f"yaw {out['yaw_deg']:.2f} deg" + (f" ({detail['warning']})" if "warning" in detail else "")]
    if name.startswith("own:"):
        lines.append(f"note: {ref} is not registered to a building, so {session} is now in its own frame {name!r}; "
                     f"after registering {ref} (--points or --transform), frame {session} to it again")
    emit(out, json_mode, lines)


def _register(opened, ref, points, transform, reference) -> tuple:
    """The building-frame pose of a session, its frame's name, the method and its details."""
    from h4lo import frame as fr
    from h4lo.geometry import compose
    from h4lo.session import Session

    name = reference or f"building:{opened.manifest.get('name')}"
    detail: dict = {}
    if transform is not None:
        pose, method = fr.parse_transform(transform), "transform"
    elif points is not None:
        pose, rms = fr.fit_points(*fr.read_control_points(points))
        method, detail = "control points", {"rms_m": round(rms, 4)}
    else:
        other = Session.open(ref)
        pts, res = fr.read_map_points(opened.derived_dir("poses"))
        ref_pts, _ = fr.read_map_points(other.derived_dir("poses"))
        m = fr.match_maps(pts, ref_pts, res)
        pose = compose(fr.building_pose(other), m.pose)
        name = fr.frame_id(other)
        method, detail = "map matching", {"score": round(m.score, 4), "runner_up": round(m.runner_up, 4),
                                          "to": str(ref)}
        if m.score < 1.2 * m.runner_up:
            detail["warning"] = "ambiguous match (runner-up rotation nearly as good)"
    return pose, name, method, detail

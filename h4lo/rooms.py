"""Named rooms and zones: polygons in the building frame, one floor each (``[[rooms]]`` in the
manifest). States take the name of the room their centre lies in."""
from __future__ import annotations

from typing import Any

import numpy as np

from h4lo.errors import H4loError
from h4lo.session import Session


def rooms(session: Session) -> list[dict[str, Any]]:
    """The session's rooms: ``name``, ``floor``, ``polygon`` ``[[x, y], ...]`` (building metres)."""
    return [dict(r) for r in session.manifest.get("rooms", [])]


def parse_polygon(text: str) -> list[list[float]]:
    """``"x,y;x,y;x,y"`` into a polygon; H4loError when malformed."""
    try:
        pts = [[float(v) for v in p.split(",")] for p in text.split(";") if p.strip()]
    except ValueError:
        raise H4loError(f"--polygon {text!r}: expected x,y;x,y;x,y (building metres)") from None
    return pts


def check_polygon(polygon: Any, where: str) -> np.ndarray:
    """The polygon as ``(N, 2)``; H4loError unless it has at least 3 finite points of 2 numbers."""
    try:
        pts = np.array(polygon, dtype=float)
    except (TypeError, ValueError):
        pts = np.zeros((0,))
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 3 or not np.isfinite(pts).all():
        raise H4loError(f"{where}: expected a polygon of at least 3 [x, y] points (m)")
    return pts


def set_room(session: Session, name: str, floor: int, polygon: Any) -> dict[str, Any]:
    """Add room ``name`` on ``floor`` or replace its polygon (the states stage names states by it)."""
    name = name.strip()
    if not name:
        raise H4loError("room: expected a non-empty name")
    known = {int(f.get("index", 0)) for f in session.floors()}
    if int(floor) not in known:
        raise H4loError(f"room {name!r}: no floor {floor} (floors: {', '.join(map(str, sorted(known)))})")
    pts = check_polygon(polygon, f"room {name!r}")
    room = {"name": name, "floor": int(floor), "polygon": [[round(float(x), 4), round(float(y), 4)] for x, y in pts]}
    kept = [r for r in rooms(session) if r["name"] != name]
    session.update_manifest(rooms=kept + [room])
    return room


def delete_room(session: Session, name: str) -> None:
    """Remove room ``name``; H4loError when there is none."""
    kept = [r for r in rooms(session) if r["name"] != name]
    if len(kept) == len(rooms(session)):
        raise H4loError(f"{session.path}: no room {name!r}")
    session.update_manifest(rooms=kept)


def room_names(room_list: list[dict[str, Any]], xy: np.ndarray, floor: np.ndarray) -> list[str]:
    """The name of the room each point ``(N, 2)`` on ``floor (N,)`` lies in ("" when none; the
    room listed first wins where rooms overlap)."""
    from matplotlib.path import Path as Polygon

    xy = np.asarray(xy, float).reshape(-1, 2)
    floor = np.asarray(floor).reshape(-1)
    names = np.full(len(xy), "", dtype=object)
    for room in reversed(room_list):
        inside = Polygon(np.asarray(room["polygon"], float)).contains_points(xy) & (floor == int(room["floor"]))
        names[inside] = room["name"]
    return [str(n) for n in names]

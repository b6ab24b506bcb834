"""The session manifest (``session.toml``, format v1): every entry h4lo reads is checked for its
type here, once, when a session is opened, so no reader meets a value of the wrong shape.

Paths in the manifest (a stream's ``file`` and ``raw`` entries) must be relative paths inside the
session folder: no absolute path, no ``..``. (Symlinks are checked where the session resolves them,
:meth:`h4lo.session.Session.resolve`.)
"""

from __future__ import annotations

import math
from datetime import datetime
from pathlib import PurePosixPath
from typing import Any, Mapping

from h4lo.errors import H4loError

FORMAT_VERSION = 1
STREAM_KINDS = {"scans": ".npz", "table": ".csv", "trajectory": ".tum"}


def inside_path(rel: Any, where: str) -> PurePosixPath:
    """``rel`` as a relative path naming something inside the session folder; H4loError otherwise."""
    if not isinstance(rel, str) or "\x00" in rel or not PurePosixPath(rel).parts:
        raise H4loError(f"{where}: expected a path inside the session folder, got {rel!r}")
    path = PurePosixPath(rel)
    if path.is_absolute() or ".." in path.parts:
        raise H4loError(f"{where}: {rel!r} is outside the session folder (expected a relative path without '..')")
    return path


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check(ok: bool, where: str, what: str) -> None:
    if not ok:
        raise H4loError(f"{where}: {what}")


def _tables(value: Any, where: str, key: str) -> dict[str, dict]:
    """A table of tables (``[streams.<name>]``, ``[clocks.<name>]``, ...)."""
    _check(isinstance(value, dict) and all(isinstance(v, dict) for v in value.values()), where,
           f"[{key}] must be a table of tables ([{key}.<name>] ...)")
    return value


def _list_of_tables(value: Any, where: str, key: str) -> list[dict]:
    _check(isinstance(value, list), where, f"'{key}' must be a list of tables ([[{key}]] ...)")
    for index, item in enumerate(value):
        _check(isinstance(item, dict), where, f"{key}[{index}] must be a table")
    return value


_KINDS = {
    "number": (_is_number, "a finite number"),
    "int": (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    "str": (lambda v: isinstance(v, str), "a string"),
    "bool": (lambda v: isinstance(v, bool), "true or false"),
}


def _optional(entry: Mapping[str, Any], where: str, label: str, kinds: Mapping[str, str]) -> None:
    """Type-check the optional fields of one table: ``kinds`` maps a field to number, int, str or bool
    (None is absent: it is not written to the file)."""
    for name, kind in kinds.items():
        holds, expected = _KINDS[kind]
        if entry.get(name) is not None:
            _check(holds(entry[name]), where, f"{label} '{name}' must be {expected}, got {entry[name]!r}")


def _created(value: Any, where: str) -> None:
    """``created`` is an ISO 8601 time (a TOML date-time or a string)."""
    try:
        ok = isinstance(value, datetime) or (isinstance(value, str) and bool(datetime.fromisoformat(value.replace("Z", "+00:00"))))
    except ValueError:
        ok = False
    _check(ok, where, f"'created' must be an ISO 8601 time such as 2026-01-01T00:00:00Z, got {value!r}")


def _stream(name: str, entry: dict, manifest: Mapping[str, Any], where: str) -> None:
    label = f"[streams.{name}]"
    _check(isinstance(entry.get("kind"), str) and entry["kind"] in STREAM_KINDS, where,
           f"{label} kind {entry.get('kind')!r}; expected one of {', '.join(STREAM_KINDS)}")
    _check("file" in entry, where, f"{label} needs 'file' (a path inside the session)")
    inside_path(entry["file"], f"{where}: {label} 'file'")
    raw = entry.get("raw") if entry.get("raw") is not None else []
    _check(isinstance(raw, list), where, f"{label} 'raw' must be a list of paths inside the session, got {raw!r}")
    for rel in raw:
        inside_path(rel, f"{where}: {label} 'raw'")
    _optional(entry, where, label, {"decoder": "str", "device": "str", "clock": "str", "rate_hz": "number",
                                    "reference": "bool", "motion": "str"})
    _check(entry.get("motion") in (None, "measured", "commanded"), where,
           f"{label} motion {entry.get('motion')!r}; expected 'measured' or 'commanded'")
    clock = entry.get("clock", "session")
    _check(clock == "session" or clock in manifest.get("clocks", {}), where,
           f"{label} uses clock {clock!r} not in [clocks]")


def _plan(floor: Mapping[str, Any], where: str, label: str) -> None:
    """A floor's optional plan: ``plan`` and ``geojson`` (paths inside the session) and
    ``plan_extent`` (``[x0, y0, x1, y1]``, building-frame metres, x1 > x0, y1 > y0)."""
    for key in ("plan", "geojson"):
        if floor.get(key) is not None:
            inside_path(floor[key], f"{where}: {label} '{key}'")
    extent = floor.get("plan_extent")
    if extent is not None:
        _check(isinstance(extent, list) and len(extent) == 4 and all(_is_number(v) for v in extent)
               and extent[2] > extent[0] and extent[3] > extent[1], where,
               f"{label} 'plan_extent' must be [x0, y0, x1, y1] in metres with x1 > x0 and y1 > y0, got {extent!r}")
    _check(floor.get("plan") is None or extent is not None, where, f"{label}: a 'plan' needs its 'plan_extent' [x0, y0, x1, y1]")


def _room(room: Mapping[str, Any], where: str, label: str) -> None:
    """A ``[[rooms]]`` entry: ``name`` (string), ``floor`` (int), ``polygon`` (>= 3 ``[x, y]``, m)."""
    _check(isinstance(room.get("name"), str), where, f"{label} needs a 'name' (string)")
    _check(isinstance(room.get("floor"), int) and not isinstance(room.get("floor"), bool), where,
           f"{label} ({room['name']!r}) needs an integer 'floor'")
    poly = room.get("polygon")
    _check(isinstance(poly, list) and len(poly) >= 3 and all(
        isinstance(p, list) and len(p) == 2 and all(_is_number(v) for v in p) for p in poly), where,
        f"{label} ({room['name']!r}) needs a 'polygon' of at least 3 [x, y] points (m)")


def validate_manifest(manifest: Mapping[str, Any], where: str) -> None:
    """Raise H4loError (one line, naming ``where``) unless ``manifest`` is a valid v1 manifest."""
    version = manifest.get("format_version")
    if version is None:
        raise H4loError(f"{where}: missing 'format_version' (expected {FORMAT_VERSION})")
    _check(isinstance(version, int) and not isinstance(version, bool), where,
           f"'format_version' must be the integer {FORMAT_VERSION}, got {version!r}")
    _check(version == FORMAT_VERSION, where,
           f"unknown format_version {version!r}; this h4lo reads version {FORMAT_VERSION}")
    _check(isinstance(manifest.get("name"), str), where, "'name' must be a string")
    if "created" in manifest:
        _created(manifest["created"], where)
    _optional(manifest, where, "manifest", {"notes": "str"})
    if "clock" in manifest:
        _check(isinstance(manifest["clock"], dict), where, "[clock] must be a table")
    for index, device in enumerate(_list_of_tables(manifest.get("devices", []), where, "devices")):
        arm = device.get("lever_arm", [0.0, 0.0])
        _check(isinstance(arm, list) and len(arm) >= 2 and all(_is_number(v) for v in arm[:2]), where,
               f"devices[{index}] 'lever_arm' must be [x, y] in m")
    for index, floor in enumerate(_list_of_tables(manifest.get("floors", []), where, "floors")):
        _optional(floor, where, f"floors[{index}]", {"index": "int", "name": "str", "height": "number"})
        _plan(floor, where, f"floors[{index}]")
    for index, room in enumerate(_list_of_tables(manifest.get("rooms", []), where, "rooms")):
        _room(room, where, f"rooms[{index}]")
    for name, clock in _tables(manifest.get("clocks", {}), where, "clocks").items():
        _optional(clock, where, f"[clocks.{name}]", {"offset_s": "number", "drift_ppm": "number", "known": "bool"})
    for ap, entry in _tables(manifest.get("access_points", {}), where, "access_points").items():
        _check(all(_is_number(entry.get(k)) for k in ("x", "y")), where, f"[access_points.{ap}] needs numeric x and y (m)")
        _optional(entry, where, f"[access_points.{ap}]", {"z": "number", "floor": "int"})
    if "frame" in manifest:
        _check(isinstance(manifest["frame"], dict), where, "[frame] must be a table (x, y, yaw_deg, reference)")
        _optional(manifest["frame"], where, "[frame]", {"x": "number", "y": "number", "yaw_deg": "number",
                                                        "reference": "str", "poses": "str"})
    for name, entry in _tables(manifest.get("streams", {}), where, "streams").items():
        _stream(name, entry, manifest, where)

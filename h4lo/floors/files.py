"""The floors' files in ``derived/poses/``, written and read: ``floor_changes.csv`` (the events:
one row per change of floor) and ``floors.json`` (the floors the walk visits, their heights, the
storey height learnt from the walk). The stages after the poses (states, the pipeline's manifest
update, the report) read them only through :func:`read_floor_changes` and :func:`read_floors`.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError
from h4lo.floors.detect import FloorTrack, Transition
from h4lo.jsonfiles import read_json, records
from h4lo.tables import Table, format_csv_table, read_csv_table

CHANGES = "floor_changes.csv"
FLOORS = "floors.json"
CHANGE_COLUMNS = ("t", "t_end", "kind", "from_floor", "to_floor", "rise", "ambiguous", "decided_by")
KINDS = ("stairs", "lift")


def floor_files(track: FloorTrack, names: dict[int, str] | None = None) -> dict[str, str]:
    """``floor_changes.csv`` and ``floors.json`` of a floor track (``names``: floor names known)."""
    tr = track.transitions
    changes = {
        "t": np.round([x.t for x in tr], 3), "t_end": np.round([x.t_end for x in tr], 3),
        "kind": np.array([x.kind for x in tr], dtype=str),
        "from_floor": np.array([x.from_floor for x in tr], np.int64),
        "to_floor": np.array([x.to_floor for x in tr], np.int64),
        "rise": np.round([x.rise for x in tr], 3),
        "ambiguous": np.array([int(x.ambiguous) for x in tr], np.int64),
        "decided_by": np.array([x.decided_by for x in tr], dtype=str),
    }
    names = names or {}
    doc = {"start_floor": track.start_floor,
           "storey": None if not np.isfinite(track.storey) else round(float(track.storey), 3),
           "floors": [{"index": f, "name": names.get(f, default_name(f)), "height": round(float(track.heights[f]), 3)}
                      for f in track.floors],
           "changes": len(tr), "refused_climbs": [{"t": round(c.t, 3), "rise": round(c.rise, 3)} for c in track.refused]}
    return {CHANGES: format_csv_table(changes), FLOORS: json.dumps(doc, indent=1)}


def session_floor_files(session, track: FloorTrack) -> dict[str, str]:
    """:func:`floor_files` of a session's floor track, with the names its manifest gives floors."""
    names = {int(f.get("index", i)): str(f["name"]) for i, f in enumerate(session.floors()) if f.get("name")}
    return floor_files(track, names)


def default_name(index: int) -> str:
    """A floor's name when nobody gave it one: ``ground``, ``floor 1``, ``basement 1``."""
    return "ground" if index == 0 else (f"floor {index}" if index > 0 else f"basement {-index}")


def read_floor_changes(path: Path) -> list[Transition]:
    """``floor_changes.csv`` validated: H4loError naming the file and line that is wrong."""
    table: Table = read_csv_table(Path(path), required=CHANGE_COLUMNS, strings=("kind", "decided_by"), sorted_by="t")
    out = []
    for i in range(len(table["t"])):
        where = f"{path}:{i + 2}"
        kind = str(table["kind"][i])
        if kind not in KINDS:
            raise H4loError(f"{where}: kind {kind!r}; expected one of {', '.join(KINDS)}")
        numbers = [table[c][i] for c in ("t", "t_end", "from_floor", "to_floor", "rise")]
        if not np.all(np.isfinite(numbers)) or table["t_end"][i] < table["t"][i]:
            raise H4loError(f"{where}: expected finite t <= t_end, floors and rise")
        if table["from_floor"][i] != round(table["from_floor"][i]) or table["to_floor"][i] != round(table["to_floor"][i]):
            raise H4loError(f"{where}: floors must be whole numbers")
        out.append(Transition(float(table["t"][i]), float(table["t_end"][i]), kind, int(table["from_floor"][i]),
                              int(table["to_floor"][i]), float(table["rise"][i]), bool(table["ambiguous"][i]),
                              str(table["decided_by"][i])))
    return out


def read_floors(path: Path) -> list[dict]:
    """The ``floors`` of ``floors.json`` (``index``, ``name``, ``height``), validated."""
    doc = read_json(Path(path), required=("floors",))
    cols = records(Path(path), doc, "floors", ("index", "height"))
    floors = []
    for i, entry in enumerate(doc["floors"]):
        if not np.isfinite(cols["height"][i]) or cols["index"][i] != round(cols["index"][i]):
            raise H4loError(f"{path}: floors[{i}] expected a whole index and a finite height")
        floors.append({"index": int(cols["index"][i]), "name": str(entry.get("name") or default_name(int(cols["index"][i]))),
                       "height": float(cols["height"][i])})
    return floors

"""GeoJSON per floor in building-frame metres, IMDF-like: a ``level`` feature (the floor's
outline from its plan GeoJSON, else the states' bounding box), a ``unit`` feature per named room
and a ``state`` Point feature per location state (id, size, sample counts)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def floor_collections(states: list[dict], rooms: list[dict], floors: list[dict],
                      outlines: dict[int, list] | None = None) -> dict[int, dict]:
    """One FeatureCollection per floor index: level, units, states."""
    outlines = outlines or {}
    names = {int(f.get("index", i)): f.get("name", "") for i, f in enumerate(floors)}
    indices = sorted(set(names) | {int(s["floor"]) for s in states} | {int(r["floor"]) for r in rooms})
    out = {}
    for f in indices:
        feats = []
        st = [s for s in states if int(s["floor"]) == f]
        outline = outlines.get(f)
        if outline is None and st:
            xy = np.array([[s["x"], s["y"]] for s in st])
            h = max(float(st[0].get("size", 0.0)), 0.0) / 2.0
            (x0, y0), (x1, y1) = xy.min(axis=0) - h, xy.max(axis=0) + h
            outline = [[[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]]]
        if outline is not None:
            feats.append({"type": "Feature", "id": f"level-{f}",
                          "properties": {"feature_type": "level", "ordinal": f, "name": names.get(f, "")},
                          "geometry": {"type": "MultiPolygon", "coordinates": outline}})
        for i, r in enumerate(rooms):
            if int(r["floor"]) == f:
                ring = [list(map(float, p)) for p in r["polygon"]]
                ring = ring + [ring[0]] if ring[0] != ring[-1] else ring
                feats.append({"type": "Feature", "id": f"unit-{i}",
                              "properties": {"feature_type": "unit", "name": r["name"], "level_id": f"level-{f}"},
                              "geometry": {"type": "Polygon", "coordinates": [ring]}})
        for s in st:
            feats.append({"type": "Feature", "id": f"state-{s['id']}",
                          "properties": {"feature_type": "state", "state": int(s["id"]), "level_id": f"level-{f}",
                                         **{k: s[k] for k in ("size", "n_samples", "n_poses", "kind") if k in s}},
                          "geometry": {"type": "Point", "coordinates": [float(s["x"]), float(s["y"])]}})
        out[f] = {"type": "FeatureCollection", "features": feats}
    return out


def plan_outlines(session_dir: Path, floors: list[dict]) -> dict[int, list]:
    """Each floor's outline (its plan GeoJSON's ``level`` feature) where it has one."""
    out = {}
    for i, f in enumerate(floors):
        path = f.get("geojson")
        if not path or not (Path(session_dir) / path).is_file():
            continue
        try:
            doc = json.loads((Path(session_dir) / path).read_text())
        except (OSError, ValueError):
            continue
        for feat in doc.get("features", []):
            if (feat.get("properties") or {}).get("feature_type") == "level":
                out[int(f.get("index", i))] = feat["geometry"]["coordinates"]
    return out

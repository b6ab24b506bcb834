"""Floors and their plans: names and heights, a plan image or GeoJSON per floor, the plan's scale.

A floor's plan lives inside the session (``plans/floor-<index>.png``, ``.jpg`` or ``.geojson``) and
is placed in the building frame by ``plan_extent = [x0, y0, x1, y1]``: the metres of the image's
lower-left and upper-right corners. A PDF's first page is stored as PNG. The building frame is
the one ``[frame]`` maps the session's poses into (see :mod:`h4lo.frame`).
"""
from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from h4lo.errors import H4loError
from h4lo.files import atomic_write
from h4lo.session import Session

MAX_PLAN_BYTES = 40 * 1024 * 1024      # an upload larger than this is refused
MAX_PLAN_PIXELS = 40_000_000           # an image (or rendered PDF page) larger than this is refused
PDF_DPI = 150                          # a PDF's first page is rendered at this resolution ...
PDF_MAX_SIDE = 6000                    # ... and at most this many pixels on its longer side
DEFAULT_M_PER_PX = 0.05                # scale of a new plan until its scale is set


def plan_kind(data: bytes, where: str) -> str:
    """``png``, ``jpeg``, ``pdf`` or ``geojson`` from the content's first bytes; H4loError otherwise."""
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png"
    if data.startswith(b"\xff\xd8\xff"):
        return "jpeg"
    if data.startswith(b"%PDF-"):
        return "pdf"
    if data.lstrip()[:1] == b"{":
        return "geojson"
    raise H4loError(f"{where}: expected a PNG, JPEG or PDF floor plan or a GeoJSON file")


def floor_entry(session: Session, index: int) -> dict[str, Any]:
    """The ``[[floors]]`` entry of floor ``index``; H4loError when the session has no such floor."""
    for f in session.floors():
        if int(f.get("index", 0)) == index:
            return f
    known = ", ".join(str(f.get("index")) for f in session.floors())
    raise H4loError(f"{session.path}: no floor {index} (floors: {known}); add it with 'h4lo floor {session.path} {index} --height H'")


def set_floor(session: Session, index: int, *, name: str | None = None, height: float | None = None,
              **fields: Any) -> dict[str, Any]:
    """Create or change floor ``index`` (its name, height in m, plan fields); returns its entry."""
    floors = [dict(f) for f in session.floors()]
    found = [f for f in floors if int(f.get("index", 0)) == index]
    if not found:
        if height is None:
            raise H4loError(f"{session.path}: floor {index} is new; give its height (m)")
        floors.append({"index": int(index), "name": name or f"floor {index}", "height": float(height)})
        found = floors[-1:]
        floors.sort(key=lambda f: int(f.get("index", 0)))
    entry = found[0]
    if name is not None:
        if not name.strip():
            raise H4loError(f"floor {index}: expected a non-empty name")
        entry["name"] = name.strip()
    if height is not None:
        if not np.isfinite(height):
            raise H4loError(f"floor {index}: expected a finite height (m), got {height!r}")
        entry["height"] = float(height)
    entry.update({k: v for k, v in fields.items() if v is not None})
    session.update_manifest(floors=floors)
    return entry


def attach_plan(session: Session, index: int, data: bytes, where: str) -> dict[str, Any]:
    """Store a floor plan (PNG, JPEG, PDF's first page as PNG, or GeoJSON in building metres) for
    floor ``index`` under ``plans/`` and list it in the floor's entry. A new image keeps the
    floor's metres per pixel and lower-left corner, else gets ``DEFAULT_M_PER_PX``."""
    if len(data) > MAX_PLAN_BYTES:
        raise H4loError(f"{where}: {len(data)} bytes; a floor plan may have at most {MAX_PLAN_BYTES} bytes")
    floor_entry(session, index)
    kind = plan_kind(data, where)
    if kind == "geojson":
        check_geojson(data, where)
        rel = f"plans/floor-{index}.geojson"
        atomic_write(session.path / rel, data)
        return set_floor(session, index, geojson=rel)
    png, size = _image_bytes(data, kind, where)
    ext = "jpg" if kind == "jpeg" else "png"
    rel = f"plans/floor-{index}.{ext}"
    entry = floor_entry(session, index)
    old = entry.get("plan_extent")
    old_size = plan_size(session.path / entry["plan"]) if entry.get("plan") and (session.path / entry["plan"]).is_file() else None
    if old and old_size:
        m_per_px = (old[2] - old[0]) / old_size[0]
        x0, y0 = old[0], old[1]
    else:
        m_per_px, x0, y0 = DEFAULT_M_PER_PX, 0.0, 0.0
    atomic_write(session.path / rel, png)
    for stale in {f"plans/floor-{index}.png", f"plans/floor-{index}.jpg"} - {rel}:
        (session.path / stale).unlink(missing_ok=True)
    extent = [x0, y0, x0 + size[0] * m_per_px, y0 + size[1] * m_per_px]
    return set_floor(session, index, plan=rel, plan_extent=[round(v, 6) for v in extent])


def _image_bytes(data: bytes, kind: str, where: str) -> tuple[bytes, tuple[int, int]]:
    """The bytes to store (the image itself, a PDF's first page as PNG) and its pixel size."""
    from PIL import Image

    if kind == "pdf":
        return _pdf_first_page(data, where)
    try:
        with Image.open(io.BytesIO(data)) as img:
            size = img.size
            if size[0] * size[1] > MAX_PLAN_PIXELS:
                raise H4loError(f"{where}: {size[0]} x {size[1]} pixels; a plan may have at most {MAX_PLAN_PIXELS}")
            img.verify()
    except H4loError:
        raise
    except Exception as exc:  # PIL raises many kinds on damaged files
        raise H4loError(f"{where}: damaged {kind.upper()} image ({exc})") from None
    return data, size


def _pdf_first_page(data: bytes, where: str) -> tuple[bytes, tuple[int, int]]:
    import pypdfium2 as pdfium

    try:
        pdf = pdfium.PdfDocument(data)
    except pdfium.PdfiumError as exc:
        raise H4loError(f"{where}: damaged PDF ({exc})") from None
    try:
        if len(pdf) == 0:
            raise H4loError(f"{where}: the PDF has no page")
        page = pdf[0]
        w, h = page.get_size()
        scale = min(PDF_DPI / 72.0, PDF_MAX_SIDE / max(w, h, 1.0))
        image = page.render(scale=scale).to_pil()
    finally:
        pdf.close()
    out = io.BytesIO()
    image.save(out, format="PNG")
    return out.getvalue(), image.size


def plan_size(path: Path) -> tuple[int, int]:
    """Pixel size (width, height) of a stored plan image."""
    from PIL import Image

    with Image.open(path) as img:
        return img.size


def check_geojson(data: bytes, where: str) -> None:
    """H4loError unless ``data`` is GeoJSON (a FeatureCollection, Feature or geometry) whose
    coordinates are all finite numbers."""
    try:
        doc = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise H4loError(f"{where}: not JSON ({exc})") from None
    kinds = {"FeatureCollection", "Feature", "Point", "MultiPoint", "LineString", "MultiLineString",
             "Polygon", "MultiPolygon", "GeometryCollection"}
    if not isinstance(doc, dict) or doc.get("type") not in kinds:
        raise H4loError(f"{where}: expected a GeoJSON object (type FeatureCollection, Feature or a geometry)")

    def numbers(value: Any) -> bool:
        if isinstance(value, list):
            return all(numbers(v) for v in value)
        return isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)

    for _, coords in _geometries(doc):
        if not numbers(coords):
            raise H4loError(f"{where}: GeoJSON coordinates must be numbers (building-frame metres)")


def _geometries(node: Any):
    """``(type, coordinates)`` of every geometry in a GeoJSON object."""
    if isinstance(node, dict):
        if "coordinates" in node:
            yield node.get("type"), node["coordinates"]
        for key in ("features", "geometries"):
            for child in node.get(key, []) or []:
                yield from _geometries(child)
        if isinstance(node.get("geometry"), dict):
            yield from _geometries(node["geometry"])


def geojson_lines(doc: dict) -> list[np.ndarray]:
    """The lines and polygon rings of a (checked) GeoJSON object, each ``(N, 2)`` metres."""
    depth = {"LineString": 1, "MultiLineString": 2, "Polygon": 2, "MultiPolygon": 3}
    lines = []
    for kind, coords in _geometries(doc):
        if kind not in depth:
            continue
        parts = [coords]
        for _ in range(depth[kind] - 1):
            parts = [q for part in parts for q in part]
        lines += [np.asarray(part, float)[:, :2] for part in parts if len(part) > 1]
    return lines


@dataclass
class FloorPlan:
    """A floor's plan for drawing: its image placed at ``extent`` and its GeoJSON lines."""

    image: np.ndarray | None  # (H, W, 3 or 4) uint8, row 0 at the top; None without an image
    extent: list[float]       # [x0, y0, x1, y1] building metres of the image
    lines: list[np.ndarray]   # each (N, 2) building metres


def read_floor_plan(session: Session, index: int, max_side: int = 1600) -> FloorPlan | None:
    """Floor ``index``'s plan (the image shrunk to at most ``max_side`` pixels), None without one;
    H4loError when its file is missing or damaged."""
    from PIL import Image

    entry = next((f for f in session.floors() if int(f.get("index", 0)) == index), {})
    image, lines = None, []
    if entry.get("plan") and entry.get("plan_extent"):
        path = session.path / entry["plan"]
        try:
            with Image.open(path) as img:
                img.thumbnail((max_side, max_side))
                image = np.asarray(img.convert("RGBA" if img.mode in ("RGBA", "LA", "P") else "RGB"))
        except (OSError, ValueError) as exc:
            raise H4loError(f"{path}: cannot read the plan of floor {index} ({exc})") from None
    if entry.get("geojson"):
        path = session.path / entry["geojson"]
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise H4loError(f"{path}: cannot read the plan of floor {index} ({exc.strerror})") from None
        check_geojson(data, str(path))
        lines = geojson_lines(json.loads(data))
    if image is None and not lines:
        return None
    return FloorPlan(image, [float(v) for v in entry.get("plan_extent") or [0, 0, 1, 1]], lines)


def set_extent(session: Session, index: int, extent: list[float]) -> dict[str, Any]:
    """Place floor ``index``'s plan image at ``extent = [x0, y0, x1, y1]`` (m, building frame)."""
    e = [float(v) for v in extent]
    if len(e) != 4 or not np.isfinite(e).all() or e[2] <= e[0] or e[3] <= e[1]:
        raise H4loError(f"floor {index}: expected plan_extent x0,y0,x1,y1 with x1 > x0 and y1 > y0, got {extent!r}")
    if not floor_entry(session, index).get("plan"):
        raise H4loError(f"{session.path}: floor {index} has no plan image; attach one first")
    return set_floor(session, index, plan_extent=[round(v, 6) for v in e])


def scaled_extent(extent: list[float], p1: tuple[float, float], p2: tuple[float, float], distance: float) -> list[float]:
    """The extent after scaling the plan about its lower-left corner so that the points ``p1`` and
    ``p2`` (building metres on the plan as placed now) lie ``distance`` m apart."""
    measured = float(np.hypot(p2[0] - p1[0], p2[1] - p1[1]))
    if not (measured > 0 and np.isfinite(distance) and distance > 0):
        raise H4loError(f"plan scale: expected two distinct points and a distance > 0 m, got {distance!r}")
    k = distance / measured
    x0, y0, x1, y1 = (float(v) for v in extent)
    return [x0, y0, x0 + k * (x1 - x0), y0 + k * (y1 - y0)]


def set_scale(session: Session, index: int, p1: tuple[float, float], p2: tuple[float, float],
              distance: float) -> dict[str, Any]:
    """Set floor ``index``'s plan scale from two points on it and their true distance (m)."""
    entry = floor_entry(session, index)
    if not entry.get("plan_extent"):
        raise H4loError(f"{session.path}: floor {index} has no plan image; attach one first")
    return set_extent(session, index, scaled_extent(entry["plan_extent"], p1, p2, distance))

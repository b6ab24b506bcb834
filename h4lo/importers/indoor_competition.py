"""Importer ``indoor-competition``: one phone trace of the Indoor Location Competition 2.0 data
(Microsoft / XYZ10, MIT licence) as a session.

``h4lo import indoor-competition SITE/FLOOR/path_data_files/TRACE.txt --out DIR`` writes:

- ``rss``: Wi-Fi rows (``ap`` = BSSID, ``kind`` = ``wifi``) and iBeacon rows (``ap`` =
  ``UUID:major:minor``, ``kind`` = ``ibeacon``). A Wi-Fi line repeats the entries of earlier scans
  with their own ``last_seen`` time: a scan's own measurements are those seen since the previous
  scan; ``t`` is their ``last_seen`` and ``scan`` the scan's report time (rows of one ``scan``
  form one observation for the fingerprint models); the stale repeats are dropped and counted.
  An iBeacon row joins the next Wi-Fi scan;
- ``imu``: accelerometer, gyroscope, rotation vector (as ``qw qx qy qz``) and magnetometer
  (``mx my mz``, µT) on the accelerometer's times;
- ``ground_truth``: the ``TYPE_WAYPOINT`` positions (the surveyor's marks on the plan), and the same
  marks as ``checkpoints.csv`` (``t,x,y,floor``);
- the poses stage: the waypoints linearly interpolated in time every 0.1 s (as the competition
  labels its Wi-Fi data), marked ``imported_by``;
- ``[[floors]]`` from ``FloorName`` (``Fn`` -> index n-1, ``Bk`` -> -k; nominal height 5 m per
  floor) with the floor's plan image, its extent (``[0, 0, width, height]`` from
  ``floor_info.json``: waypoint y grows upwards from the image's bottom edge) and its GeoJSON in
  building-frame metres; the named shops as ``[[rooms]]``;
- ``[frame] reference = "indoor-competition:<SiteID>"``: every trace of a site shares one frame.

The clock is the phone's epoch milliseconds as seconds. Malformed lines are counted and skipped,
never fatal (the counts are in the session's notes).
"""
from __future__ import annotations

import json
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from h4lo import provenance
from h4lo.errors import H4loError
from h4lo.geometry import Trajectory, format_tum
from h4lo.importers.base import SessionImporter
from h4lo.params import Params
from h4lo.session import Session
from h4lo.stage import StageResult

NAME = "indoor-competition"
FLOOR_HEIGHT = 5.0      # m per floor: nominal, the dataset gives no heights
POSE_STEP = 0.1         # s between interpolated poses
IMPORTED_TYPES = ("TYPE_WIFI", "TYPE_BEACON", "TYPE_WAYPOINT", "TYPE_ACCELEROMETER", "TYPE_GYROSCOPE",
                  "TYPE_ROTATION_VECTOR", "TYPE_MAGNETIC_FIELD")
FIELDS = {"TYPE_WIFI": 7, "TYPE_BEACON": 10, "TYPE_WAYPOINT": 4, "TYPE_ACCELEROMETER": 5,
          "TYPE_GYROSCOPE": 5, "TYPE_ROTATION_VECTOR": 5, "TYPE_MAGNETIC_FIELD": 5}


@dataclass
class IndoorCompetitionParams(Params):
    """Parameters of the ``indoor-competition`` importer (none)."""


def floor_index(name: str) -> int:
    """Floor index of a competition floor name: ``Fn`` / ``nF`` -> n-1, ``Bk`` / ``kB`` -> -k."""
    m = re.fullmatch(r"\s*(?:([FB])(\d+)|(\d+)([FB]))\s*", name.upper())
    if not m:
        raise ValueError(f"floor name {name!r}: expected Fn or Bk (e.g. F2, B1)")
    kind, num = (m.group(1), m.group(2)) if m.group(1) else (m.group(4), m.group(3))
    n = int(num)
    if n == 0:
        raise ValueError(f"floor name {name!r}: floors count from 1")
    return n - 1 if kind == "F" else -n


@dataclass
class Trace:
    """What a trace file holds, parsed."""

    header: dict[str, str] = field(default_factory=dict)
    rows: dict[str, list] = field(default_factory=lambda: {k: [] for k in IMPORTED_TYPES})
    malformed: list[int] = field(default_factory=list)   # 1-based line numbers
    other: Counter = field(default_factory=Counter)      # line types not imported


def parse_trace(path: Path) -> Trace:
    """Read a trace file: ``#`` header ``key:value`` fields and the data lines by type. A line
    that does not parse is recorded in ``malformed`` and skipped."""
    trace = Trace()
    with open(path, "rb") as fh:
        for number, raw in enumerate(fh, start=1):
            try:
                if not raw.endswith(b"\n") and raw.strip():
                    raise ValueError("a last line cut short (the recording stopped mid-line)")
                line = raw.decode("utf-8").rstrip("\r\n")
            except (UnicodeDecodeError, ValueError):
                trace.malformed.append(number)
                continue
            if not line.strip():
                continue
            parts = line.split("\t")
            if parts[0].startswith("#"):
                for item in parts[1:]:
                    key, sep, value = item.partition(":")
                    if sep:
                        trace.header.setdefault(key.strip(), value.strip())
                continue
            kind = parts[1] if len(parts) > 1 else ""
            if kind not in FIELDS:
                if re.fullmatch(r"\d+", parts[0]) and kind.startswith("TYPE_"):
                    trace.other[kind] += 1
                else:
                    trace.malformed.append(number)
                continue
            try:
                if len(parts) < FIELDS[kind] - (1 if kind == "TYPE_WIFI" else 0):
                    raise ValueError("short line")
                trace.rows[kind].append(_values(kind, parts))
            except ValueError:
                trace.malformed.append(number)
    return trace


def _values(kind: str, p: list[str]) -> tuple:
    t = int(p[0]) / 1000.0
    if kind == "TYPE_WIFI":      # t ssid bssid rssi frequency last_seen
        bssid = p[3].strip().lower()
        if not re.fullmatch(r"[0-9a-f]{2}(:[0-9a-f]{2}){5}", bssid):
            raise ValueError("bssid")
        last = int(p[6]) / 1000.0 if len(p) > 6 and p[6].strip() else t
        return t, bssid, float(p[4]), float(p[5]), last
    if kind == "TYPE_BEACON":    # t uuid major minor tx_power rssi distance mac ms
        return t, f"{p[2].strip().upper()}:{int(p[3])}:{int(p[4])}", float(p[6])
    if kind == "TYPE_WAYPOINT":
        return t, float(p[2]), float(p[3])
    return (t,) + tuple(float(v) for v in p[2:5])


def wifi_measurements(rows: list) -> tuple[dict, int]:
    """One row per Wi-Fi measurement: the entries of each report (scan) measured since the
    previous report (``last_seen`` after it; the first report's window is one median scan
    interval). ``t`` = ``last_seen``, ``scan`` = the report time. Entries measured before are
    stale repeats of earlier scans (or of scans before the trace began) and are dropped; returns
    the columns and their count."""
    if not rows:
        return {k: np.empty(0) for k in ("t", "ap", "rssi", "freq", "scan")}, 0
    t_rep = np.array([r[0] for r in rows])
    ap = np.array([r[1] for r in rows])
    rssi = np.array([r[2] for r in rows])
    freq = np.array([r[3] for r in rows])
    last = np.array([r[4] for r in rows])
    reports = np.unique(t_rep)
    gap = float(np.median(np.diff(reports))) if len(reports) > 1 else 2.0
    prev = np.r_[reports[0] - gap, reports[:-1]][np.searchsorted(reports, t_rep)]
    fresh = last > prev
    # An AP listed twice in one report is one measurement.
    idx = np.flatnonzero(fresh)
    _, first = np.unique(np.column_stack([np.searchsorted(reports, t_rep[idx]),
                                          np.unique(ap, return_inverse=True)[1].reshape(-1)[idx]]),
                         axis=0, return_index=True)
    keep = idx[np.sort(first)]
    # A measurement cannot postdate its report; a clock glitch is clamped to the report time.
    t = np.minimum(last[keep], t_rep[keep])
    by_time = np.lexsort((ap[keep], t))
    cols = {"t": t[by_time], "ap": ap[keep][by_time], "rssi": rssi[keep][by_time],
            "freq": freq[keep][by_time], "scan": t_rep[keep][by_time]}
    return cols, int(len(rows) - len(keep))


def rss_table(trace: Trace) -> tuple[dict, int]:
    """The ``rss`` columns (Wi-Fi then iBeacon rows, sorted by time) and the stale repeats."""
    wifi, stale = wifi_measurements(trace.rows["TYPE_WIFI"])
    scans = np.unique(wifi["scan"]) if len(wifi["scan"]) else np.empty(0)
    b = trace.rows["TYPE_BEACON"]
    bt = np.array([r[0] for r in b], float)
    if len(scans):
        nxt = np.minimum(np.searchsorted(scans, bt, side="left"), len(scans) - 1)
        b_scan = scans[nxt]
    else:
        b_scan = bt
    t = np.r_[wifi["t"], bt]
    order = np.argsort(t, kind="stable")
    n_w = len(wifi["t"])
    cols = {"t": t[order],
            "ap": np.r_[wifi["ap"].astype(str), np.array([r[1] for r in b], str)][order],
            "tag": np.full(len(t), "phone"),
            "rssi": np.r_[wifi["rssi"], np.array([r[2] for r in b], float)][order],
            "kind": np.r_[np.full(n_w, "wifi"), np.full(len(b), "ibeacon")][order],
            "scan": np.r_[wifi["scan"], b_scan][order],
            "freq": np.r_[wifi["freq"], np.full(len(b), np.nan)][order]}
    return cols, stale


def imu_table(trace: Trace) -> dict | None:
    """IMU columns on the accelerometer's times (the other sensors interpolated onto them)."""
    acc = np.array(trace.rows["TYPE_ACCELEROMETER"], float).reshape(-1, 4)
    if len(acc) < 2:
        return None
    acc = acc[np.r_[True, np.diff(acc[:, 0]) > 0]]
    t = acc[:, 0]
    cols = {"t": t, "ax": acc[:, 1], "ay": acc[:, 2], "az": acc[:, 3]}

    def resample(kind: str) -> np.ndarray | None:
        a = np.array(trace.rows[kind], float).reshape(-1, 4)
        a = a[np.r_[True, np.diff(a[:, 0]) > 0]] if len(a) else a
        if len(a) < 2:
            return None
        return np.column_stack([np.interp(t, a[:, 0], a[:, k]) for k in (1, 2, 3)])

    gyr, rot, mag = (resample(k) for k in ("TYPE_GYROSCOPE", "TYPE_ROTATION_VECTOR", "TYPE_MAGNETIC_FIELD"))
    if gyr is not None:
        cols.update(gx=gyr[:, 0], gy=gyr[:, 1], gz=gyr[:, 2])
    if rot is not None:   # Android's rotation vector: x, y, z of a unit quaternion
        w = np.sqrt(np.clip(1.0 - np.sum(rot ** 2, axis=1), 0.0, 1.0))
        cols.update(qw=w, qx=rot[:, 0], qy=rot[:, 1], qz=rot[:, 2])
    if mag is not None:
        cols.update(mx=mag[:, 0], my=mag[:, 1], mz=mag[:, 2])
    return cols


def waypoint_trajectory(wp: np.ndarray, z: float) -> Trajectory:
    """The waypoints ``(N, 3)`` ``t x y`` as a trajectory (yaw = direction to the next one)."""
    d = np.diff(wp[:, 1:], axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0]) if len(d) else np.zeros(0)
    yaw = np.r_[yaw, yaw[-1:]] if len(yaw) else np.zeros(len(wp))
    return Trajectory(wp[:, 0], np.column_stack([wp[:, 1:], yaw]), np.full(len(wp), z))


def interpolated_poses(wp: Trajectory, step: float = POSE_STEP) -> Trajectory:
    """Poses every ``step`` s from the first to the last waypoint, linear in time between them
    (the waypoint times themselves included)."""
    t = np.union1d(np.arange(wp.t[0], wp.t[-1], step), wp.t)
    x, y = (np.interp(t, wp.t, wp.poses[:, k]) for k in (0, 1))
    seg = np.clip(np.searchsorted(wp.t, t, side="right") - 1, 0, len(wp) - 1)
    return Trajectory(t, np.column_stack([x, y, wp.poses[seg, 2]]), wp.z[seg])


def lonlat_to_plan(coords: np.ndarray, bbox: tuple[float, float, float, float],
                   extent: tuple[float, float, float, float]) -> np.ndarray:
    """GeoJSON longitude/latitude to plan metres: the floor outline's bounding box ``bbox``
    (lon0, lat0, lon1, lat1) spans the plan ``extent`` (x0, y0, x1, y1)."""
    c = np.asarray(coords, float)
    lon0, lat0, lon1, lat1 = bbox
    x0, y0, x1, y1 = extent
    return np.column_stack([x0 + (c[:, 0] - lon0) / (lon1 - lon0) * (x1 - x0),
                            y0 + (c[:, 1] - lat0) / (lat1 - lat0) * (y1 - y0)])


def _rings(geometry: dict) -> list[list]:
    if geometry.get("type") == "Polygon":
        return [geometry["coordinates"]]
    if geometry.get("type") == "MultiPolygon":
        return list(geometry["coordinates"])
    return []


def plan_geojson(path: Path, extent: tuple[float, float, float, float], floor: int) -> tuple[dict, list[dict]]:
    """The floor's GeoJSON in building-frame metres (IMDF-like ``unit`` features) and its named
    shops as rooms. The MultiPolygon (or first) feature is the floor outline."""
    try:
        doc = json.loads(Path(path).read_text())
        feats = doc["features"]
        polys = [_rings(f["geometry"]) for f in feats]
        pts = np.concatenate([np.asarray(ring, float).reshape(-1, 2) for p in polys for poly in p for ring in poly])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise H4loError(f"{path}: expected a GeoJSON FeatureCollection of polygons ({e})") from None
    bbox = (*pts.min(axis=0), *pts.max(axis=0))
    out, rooms = [], []
    for f, poly in zip(feats, polys):
        props = f.get("properties") or {}
        outline = f["geometry"].get("type") == "MultiPolygon"
        coords = [[lonlat_to_plan(np.asarray(ring, float), bbox, extent).round(3).tolist() for ring in p] for p in poly]
        name = str(props.get("display") or props.get("name") or "").strip()
        out.append({"type": "Feature", "properties": {"feature_type": "level" if outline else "unit",
                                                      "name": name, "floor": floor, "id": props.get("id")},
                    "geometry": {"type": "MultiPolygon", "coordinates": coords}})
        if name and not outline and coords and len(coords[0][0]) >= 3:
            rooms.append({"name": name, "floor": floor, "polygon": coords[0][0]})
    return {"type": "FeatureCollection", "features": out}, rooms


def floor_files(floor_dir: Path) -> dict[str, Path]:
    """The floor folder's plan files that exist (``image``, ``info``, ``geojson``)."""
    names = {"image": "floor_image.png", "info": "floor_info.json", "geojson": "geojson_map.json"}
    return {k: floor_dir / v for k, v in names.items() if (floor_dir / v).is_file()}


def plan_extent(info: Path) -> tuple[float, float, float, float]:
    """``[0, 0, width, height]`` from ``floor_info.json``."""
    try:
        m = json.loads(info.read_text())["map_info"]
        w, h = float(m["width"]), float(m["height"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise H4loError(f"{info}: expected map_info.width and map_info.height in metres ({e})") from None
    if not (w > 0 and h > 0):
        raise H4loError(f"{info}: map_info width and height must be positive, got {w} x {h}")
    return (0.0, 0.0, w, h)


def write_positions(session: Session, pos: np.ndarray, frame: str, raw: str, importer: str, params,
                    floor_height: float, how: str = "") -> None:
    """Surveyed positions ``(N, 4)`` ``t x y floor`` (building frame) into a session: the
    ``ground_truth`` stream, ``checkpoints.csv`` and, with two or more, the poses stage (the
    positions linearly interpolated in time, marked ``imported_by``)."""
    pos = pos[np.argsort(pos[:, 0], kind="stable")]
    pos = pos[np.r_[True, np.diff(pos[:, 0]) > 0]]
    truth = waypoint_trajectory(pos[:, :3], 0.0)
    truth.z = pos[:, 3] * floor_height
    session.write_trajectory("ground_truth", truth, reference=True, clock="session", raw=[raw], decoder=importer,
                             frame=frame)
    (session.path / "checkpoints.csv").write_text(
        "t,x,y,floor\n" + "".join(f"{t!r},{x!r},{y!r},{int(f)}\n" for t, x, y, f in pos.tolist()))
    if len(pos) < 2:
        return
    poses = interpolated_poses(truth)
    session.write_derived("poses", StageResult(files={"trajectory.tum": format_tum(poses)},
                                               summary={"poses": len(poses), "positions": len(pos)}),
                          provenance=provenance.imported(importer, params, file=Path(raw).name,
                                                         method=how or "surveyed positions linearly interpolated "
                                                                       f"in time every {POSE_STEP} s"))


class IndoorCompetitionImporter(SessionImporter, name=NAME, source_name="competition trace"):
    """Import one Indoor Location Competition 2.0 phone trace (path_data_files/*.txt) as a session."""

    Params = IndoorCompetitionParams

    def write(self, source: Path, out: Path, params: IndoorCompetitionParams) -> Session:
        """Create the session ``out`` from the trace file ``source`` (and its floor's plan files)."""
        trace = parse_trace(source)
        site, fname = trace.header.get("SiteID"), trace.header.get("FloorName")
        if not site or not fname:
            raise H4loError(f"{source}: no '#' header with SiteID and FloorName; not a competition trace?")
        try:
            index = floor_index(fname)
        except ValueError as e:
            raise H4loError(f"{source}: {e}") from None
        rss, stale = rss_table(trace)
        if len(rss["t"]) == 0:
            raise H4loError(f"{source}: no Wi-Fi or iBeacon line to import")
        z = index * FLOOR_HEIGHT
        floor = {"index": index, "name": fname, "height": z}
        plan = floor_files(source.parent.parent)
        rooms: list[dict] = []
        geo = None
        if "info" in plan:
            extent = plan_extent(plan["info"])
            floor["plan_extent"] = list(extent)
            if "image" in plan:
                floor["plan"] = f"plans/floor-{index}.png"
            if "geojson" in plan:
                geo, rooms = plan_geojson(plan["geojson"], extent, index)
                floor["geojson"] = f"plans/floor-{index}.geojson"
        notes = (f"Indoor Location Competition 2.0 trace {source.stem} (Microsoft / XYZ10, MIT licence), site "
                 f"{site} ({trace.header.get('SiteName', '')}), floor {fname}; {len(rss['t'])} RSS rows "
                 f"({stale} stale Wi-Fi repeats dropped), {len(trace.malformed)} malformed line(s) skipped"
                 + (f" (first at line {trace.malformed[0]})" if trace.malformed else "")
                 + (f"; not imported: {', '.join(f'{k} x{v}' for k, v in sorted(trace.other.items()))}" if trace.other else ""))
        phone = " ".join(trace.header.get(k, "") for k in ("Brand", "Model")).strip() or "unknown"
        session = Session.create(out, source.stem, notes=notes, clock="epoch", floors=[floor], devices=[
            {"id": "phone", "type": "phone", "model": phone, "firmware": trace.header.get("AndroidName", "")}])
        raw = session.keep_raw(source)
        for key in ("image", "geojson", "info"):
            if key in plan:
                session.keep_raw(plan[key])
        if "image" in plan:
            (session.path / "plans").mkdir(exist_ok=True)
            (session.path / floor["plan"]).write_bytes(plan["image"].read_bytes())
        if geo is not None:
            (session.path / "plans").mkdir(exist_ok=True)
            (session.path / floor["geojson"]).write_text(json.dumps(geo))
        session.update_manifest(frame={"x": 0.0, "y": 0.0, "yaw_deg": 0.0, "reference": f"{NAME}:{site}",
                                       "method": "the site's plan frame (waypoints in metres from the plan's lower-left corner)"},
                                **({"rooms": rooms} if rooms else {}),
                                import_counts={"malformed_lines": len(trace.malformed), "stale_wifi_repeats": stale,
                                               **{k.lower(): len(v) for k, v in trace.rows.items()}})
        session.write_table("rss", rss, device="phone", clock="session", raw=[raw], decoder=NAME,
                            rate_hz=round(len(np.unique(rss["scan"])) / max(np.ptp(rss["t"]), 1e-9), 3))
        imu = imu_table(trace)
        if imu is not None:
            session.write_table("imu", imu, device="phone", clock="session", raw=[raw], decoder=NAME,
                                units={"mx": "uT", "my": "uT", "mz": "uT"})
        wp = np.array(trace.rows["TYPE_WAYPOINT"], float).reshape(-1, 3)
        if len(wp):
            write_positions(session, np.column_stack([wp, np.full(len(wp), index)]), f"{NAME}:{site}", raw, NAME,
                            params, FLOOR_HEIGHT, f"TYPE_WAYPOINT positions linearly interpolated in time every {POSE_STEP} s "
                                          f"(as the competition labels its data)")
        return session

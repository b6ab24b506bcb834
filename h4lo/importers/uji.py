"""Importer ``uji``: a UJIIndoorLoc-style CSV (a column per access point, 100 = not heard, then
``LONGITUDE LATITUDE FLOOR BUILDINGID SPACEID RELATIVEPOSITION USERID PHONEID TIMESTAMP``) as a
session.

Every row is one scan at its position: ``rss`` rows (``t`` = ``scan`` = TIMESTAMP, ``tag`` =
``user<U>-phone<P>``), the positions as ``checkpoints.csv`` and ``ground_truth`` and as the poses
stage (interpolated in time, so a row's own time gives its own position; marked ``imported_by``),
floors from FLOOR. The
coordinates are taken as metres in the building frame ``--frame`` (h4lo's exporter writes them
so; the original UJIIndoorLoc database has projected metres, which work the same). Rows of one
``--building`` (required when the file holds several); malformed rows are counted and skipped.
"""
from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError
from h4lo.importers.base import SessionImporter
from h4lo.params import Params, param
from h4lo.session import Session

REQUIRED = ("LONGITUDE", "LATITUDE", "FLOOR", "BUILDINGID", "TIMESTAMP")
META = ("LONGITUDE", "LATITUDE", "FLOOR", "BUILDINGID", "SPACEID", "RELATIVEPOSITION", "USERID", "PHONEID", "TIMESTAMP")
NOT_HEARD = 100.0
FLOOR_HEIGHT = 5.0
BSSID = re.compile(r"[0-9a-f]{2}(:[0-9a-f]{2}){5}")


@dataclass
class UjiParams(Params):
    """Parameters of the ``uji`` importer."""

    building: int = param(-1, "BUILDINGID to import (-1: the file's only building)", ge=-1)
    frame: str = param("", "building frame of the coordinates (default uji:<file name>:<building>)")


def read_uji(path: Path, building: int) -> tuple[list[str], np.ndarray, np.ndarray, int]:
    """AP names, the RSS matrix ``(N, A)`` (NaN = not heard), the meta columns ``(N, 9)`` (NaN
    where absent) of the chosen building's rows, and the count of malformed rows."""
    with open(path, newline="", encoding="utf-8", errors="replace") as fh:
        reader = csv.reader(fh)
        header = [h.strip() for h in next(reader, [])]
        missing = [c for c in REQUIRED if c not in header]
        if missing:
            raise H4loError(f"{path}:1: missing column(s) {', '.join(missing)}; expected a UJIIndoorLoc-style CSV")
        ap_cols = [i for i, h in enumerate(header) if h not in META]
        meta_cols = [header.index(c) if c in header else -1 for c in META]
        rss, meta, bad = [], [], 0
        for row in reader:
            if not row:
                continue
            try:
                if len(row) != len(header):
                    raise ValueError("field count")
                v = np.array([float(row[i]) for i in ap_cols])
                m = np.array([float(row[i]) if i >= 0 and row[i] != "" else np.nan for i in meta_cols])
            except ValueError:
                bad += 1
                continue
            rss.append(np.where(v == NOT_HEARD, np.nan, v))
            meta.append(m)
    rss = np.array(rss, float).reshape(-1, len(ap_cols))
    meta = np.array(meta, float).reshape(-1, len(META))
    buildings = sorted({int(b) for b in meta[:, 3] if np.isfinite(b)})
    if building < 0 and len(buildings) > 1:
        raise H4loError(f"{path}: rows of buildings {buildings}; choose one with --building")
    if building >= 0:
        keep = meta[:, 3] == building
        if not keep.any():
            raise H4loError(f"{path}: no row of building {building} (has {buildings})")
        rss, meta = rss[keep], meta[keep]
    return [header[i] for i in ap_cols], rss, meta, bad


class UjiImporter(SessionImporter, name="uji", source_name="UJIIndoorLoc CSV"):
    """Import a UJIIndoorLoc-style fingerprint CSV as a session."""

    Params = UjiParams

    def write(self, source: Path, out: Path, params: UjiParams) -> Session:
        """Create the session ``out`` from ``source``."""
        from h4lo.importers.indoor_competition import write_positions

        aps, rss, meta, bad = read_uji(source, params.building)
        r, a = np.nonzero(np.isfinite(rss))
        if len(r) == 0:
            raise H4loError(f"{source}: no access point heard in any row")
        t = meta[:, 8]
        if not np.isfinite(t).all():
            raise H4loError(f"{source}: every row needs a TIMESTAMP")
        user = np.nan_to_num(meta[:, 6]).astype(int)
        phone = np.nan_to_num(meta[:, 7]).astype(int)
        tag = np.array([f"user{u}-phone{p}" for u, p in zip(user, phone)])
        order = np.lexsort((a, t[r]))
        r, a = r[order], a[order]
        ap_names = np.array(aps)
        cols = {"t": t[r], "ap": ap_names[a], "tag": tag[r], "rssi": rss[r, a],
                "kind": np.array(["wifi" if BSSID.fullmatch(n.lower()) else ("ibeacon" if n.count(":") == 2 else "ble")
                                  for n in ap_names[a]]), "scan": t[r]}
        placed = np.isfinite(meta[:, [0, 1, 2]]).all(axis=1)
        floors = sorted({int(f) for f in meta[placed, 2]}) or [0]
        b = int(params.building if params.building >= 0 else np.nan_to_num(meta[0, 3]))
        reference = params.frame or f"uji:{source.stem}:{b}"
        session = Session.create(out, source.stem, clock="epoch",
                                 notes=f"UJIIndoorLoc-style CSV {source.name}, building {b}: {len(t)} rows, "
                                       f"{len(aps)} access points, {bad} malformed row(s) skipped",
                                 floors=[{"index": f, "name": f"floor {f}", "height": f * FLOOR_HEIGHT} for f in floors],
                                 devices=[{"id": "phone", "type": "phone"}])
        raw = session.keep_raw(source)
        session.update_manifest(frame={"x": 0.0, "y": 0.0, "yaw_deg": 0.0, "reference": reference,
                                       "method": "the file's LONGITUDE / LATITUDE metres"},
                                import_counts={"malformed_rows": bad, "rows": len(t)})
        session.write_table("rss", cols, device="phone", clock="session", raw=[raw], decoder=self.name)
        pos = meta[:, [8, 0, 1, 2]]
        pos = pos[np.isfinite(pos).all(axis=1)]
        if len(pos):
            write_positions(session, pos, reference, raw, self.name, params, FLOOR_HEIGHT,
                            "the rows' positions linearly interpolated in time (a row's own time gives its own position)")
        return session

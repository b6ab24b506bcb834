"""Importer ``ipin``: an IPIN competition logfile (``WIFI``, ``BLE4`` and ``POSI`` lines, see
:mod:`h4lo.export.ipin`) as a session.

``rss`` from the WIFI and BLE4 lines (``t`` = SensorTimestamp, ``scan`` = AppTimestamp), the POSI
lines as ``checkpoints.csv`` and ``ground_truth`` (Latitude = y, Longitude = x, metres in the
building frame ``--frame``), the floors they name (FloorID k -> index k), and the poses stage as
the POSI positions linearly interpolated in time (marked ``imported_by``). Lines of other types are
counted; malformed lines are counted and skipped, never fatal.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError
from h4lo.importers.base import SessionImporter
from h4lo.params import Params, param
from h4lo.session import Session

FLOOR_HEIGHT = 5.0


@dataclass
class IpinParams(Params):
    """Parameters of the ``ipin`` importer."""

    frame: str = param("", "building frame the positions are in (default ipin:<file name>)")


def parse_ipin(path: Path) -> tuple[dict, list, Counter, list[int]]:
    """RSS columns, POSI rows ``(t, x, y, floor)``, counts of other line types and the numbers
    of malformed lines."""
    rows: list[tuple] = []
    posi: list[tuple] = []
    other: Counter = Counter()
    bad: list[int] = []
    with open(path, "rb") as fh:
        for number, raw in enumerate(fh, start=1):
            try:
                line = raw.decode("utf-8").strip()
                if not line or line.startswith("%"):
                    continue
                p = line.split(";")
                if p[0] == "WIFI" and len(p) >= 7:
                    rows.append((float(p[2]), p[4].strip().lower(), float(p[6]), "wifi", float(p[1]), float(p[5] or "nan")))
                elif p[0] == "BLE4" and len(p) >= 5:
                    ident = p[3].strip()
                    kind = "ibeacon" if ident.count(":") == 2 else "ble"
                    rows.append((float(p[2]), ident, float(p[4]), kind, float(p[1]), np.nan))
                elif p[0] == "POSI" and len(p) >= 6:
                    posi.append((float(p[1]), float(p[4]), float(p[3]), int(p[5])))
                elif p[0] in ("WIFI", "BLE4", "POSI") or not p[0].isalpha():
                    raise ValueError("fields")
                else:
                    other[p[0]] += 1
            except (ValueError, UnicodeDecodeError):
                bad.append(number)
    order = sorted(range(len(rows)), key=lambda i: (rows[i][0], rows[i][1]))
    cols = {"t": np.array([rows[i][0] for i in order], float), "ap": np.array([rows[i][1] for i in order], str),
            "tag": np.full(len(rows), "phone"), "rssi": np.array([rows[i][2] for i in order], float),
            "kind": np.array([rows[i][3] for i in order], str), "scan": np.array([rows[i][4] for i in order], float),
            "freq": np.array([rows[i][5] for i in order], float)}
    return cols, sorted(posi), other, bad


class IpinImporter(SessionImporter, name="ipin", source_name="IPIN logfile"):
    """Import an IPIN competition logfile (WIFI / BLE4 / POSI lines) as a session."""

    Params = IpinParams

    def write(self, source: Path, out: Path, params: IpinParams) -> Session:
        """Create the session ``out`` from ``source``."""
        from h4lo.importers.indoor_competition import write_positions

        rss, posi, other, bad = parse_ipin(source)
        if len(rss["t"]) == 0:
            raise H4loError(f"{source}: no WIFI or BLE4 line with a number where one belongs; not an IPIN logfile?")
        floors = sorted({p[3] for p in posi}) or [0]
        notes = (f"IPIN logfile {source.name}: {len(rss['t'])} RSS rows, {len(posi)} POSI lines, "
                 f"{len(bad)} malformed line(s) skipped" + (f" (first at line {bad[0]})" if bad else "")
                 + (f"; not imported: {', '.join(f'{k} x{v}' for k, v in sorted(other.items()))}" if other else ""))
        session = Session.create(out, source.stem, notes=notes, clock="epoch",
                                 floors=[{"index": f, "name": f"floor {f}", "height": f * FLOOR_HEIGHT} for f in floors],
                                 devices=[{"id": "phone", "type": "phone"}])
        raw = session.keep_raw(source)
        reference = params.frame or f"ipin:{source.stem}"
        session.update_manifest(frame={"x": 0.0, "y": 0.0, "yaw_deg": 0.0, "reference": reference,
                                       "method": "the logfile's POSI frame"},
                                import_counts={"malformed_lines": len(bad), "rss_rows": len(rss["t"]), "posi": len(posi)})
        session.write_table("rss", rss, device="phone", clock="session", raw=[raw], decoder=self.name)
        if posi:
            write_positions(session, np.array(posi, float), reference, raw, self.name, params, FLOOR_HEIGHT)
        return session

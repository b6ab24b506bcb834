"""IPIN competition logfile lines (semicolon-separated, times in seconds):

``WIFI;AppTimestamp;SensorTimestamp;Name_SSID;MAC_BSSID;Frequency;RSS``,
``BLE4;AppTimestamp;SensorTimestamp;ID;RSS`` (ID: the beacon's MAC or ``UUID:major:minor``) and
``POSI;Timestamp;Counter;Latitude;Longitude;FloorID;BuildingID`` with Latitude = y and Longitude =
x in metres in the building frame. AppTimestamp is when the app logged the line (h4lo's ``scan``
time), SensorTimestamp when the radio measured it (h4lo's ``t``)."""
from __future__ import annotations

import numpy as np


def _num(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else repr(float(v))


def write_ipin(rss: dict, positions: dict | None) -> str:
    """The logfile text from RSS rows (``t ap rssi`` and optional ``kind``, ``scan``, ``freq``)
    and positions (``t x y floor``: checkpoints or poses), lines in time order."""
    n = len(rss["t"])
    kind = np.asarray(rss.get("kind", np.full(n, "ble"))).astype(str)
    app = np.asarray(rss.get("scan", rss["t"]), float)
    freq = np.asarray(rss.get("freq", np.zeros(n)), float)
    lines: list[tuple[float, int, str]] = []
    for t, a, ap, v, k, f in zip(np.asarray(rss["t"], float).tolist(), app.tolist(), np.asarray(rss["ap"]).astype(str),
                                 np.asarray(rss["rssi"], float).tolist(), kind, freq.tolist()):
        if k == "wifi":
            lines.append((a, 1, f"WIFI;{a!r};{t!r};;{ap};{_num(f) if np.isfinite(f) else 0};{_num(v)}"))
        else:
            lines.append((a, 1, f"BLE4;{a!r};{t!r};{ap};{_num(v)}"))
    if positions is not None:
        for k, (t, x, y, fl) in enumerate(zip(*(np.asarray(positions[c]).tolist() for c in ("t", "x", "y", "floor"))), 1):
            lines.append((float(t), 0, f"POSI;{float(t)!r};{k};{float(y)!r};{float(x)!r};{int(fl)};0"))
    lines.sort(key=lambda v: (v[0], v[1]))
    return "".join(line + "\n" for _, _, line in lines)

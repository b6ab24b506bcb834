"""FIND3 learning data: one JSON object per line, ``{"d": device, "f": family, "t": epoch ms,
"l": location, "s": {"wifi": {mac: rssi}, "bluetooth": {id: rssi}}}``. The location is the named
room holding the position, else ``floor<k>:x,y`` (metres, building frame, rounded to 0.1 m)."""
from __future__ import annotations

import json

import numpy as np

from h4lo.export.survey import Fingerprints


def write_find3(fp: Fingerprints, family: str, rooms: list[dict] | None = None) -> str:
    """The JSON lines; fingerprints without a position are left out (FIND3 learns locations)."""
    from h4lo.evaluate.scores import room_index

    room = room_index(fp.xy, fp.floor, rooms) if rooms else np.full(len(fp.t), -1)
    out = []
    for i in np.flatnonzero(np.isfinite(fp.xy).all(axis=1)):
        sensors: dict[str, dict] = {}
        for a in np.flatnonzero(np.isfinite(fp.rss[i])):
            group = "wifi" if fp.kind[a] == "wifi" else "bluetooth"
            sensors.setdefault(group, {})[fp.aps[a]] = float(fp.rss[i, a])
        loc = (rooms[room[i]]["name"] if room[i] >= 0 else
               f"floor{int(fp.floor[i])}:{fp.xy[i, 0]:.1f},{fp.xy[i, 1]:.1f}")
        out.append(json.dumps({"d": str(fp.tag[i]), "f": family, "t": int(round(fp.t[i] * 1000)),
                               "l": loc, "s": sensors}, separators=(",", ":")))
    return "".join(line + "\n" for line in out)

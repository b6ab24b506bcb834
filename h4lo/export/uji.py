"""UJIIndoorLoc-style CSV: one row per fingerprint, one column per access point (RSS in dBm, 100 =
not heard), then ``LONGITUDE LATITUDE`` (here: x and y in metres in the building frame), ``FLOOR
BUILDINGID SPACEID RELATIVEPOSITION USERID PHONEID TIMESTAMP``."""
from __future__ import annotations

import csv
import io

import numpy as np

from h4lo.export.survey import Fingerprints

NOT_HEARD = 100
META = ("LONGITUDE", "LATITUDE", "FLOOR", "BUILDINGID", "SPACEID", "RELATIVEPOSITION", "USERID",
        "PHONEID", "TIMESTAMP")


def _num(v: float) -> str:
    return "" if not np.isfinite(v) else (str(int(v)) if float(v).is_integer() else repr(float(v)))


def write_uji(fp: Fingerprints, rooms: list[dict] | None = None) -> str:
    """The CSV text. ``SPACEID`` = 1 + the index of the named room holding the position (0 =
    none); ``PHONEID`` numbers the tags in sorted order; ``RELATIVEPOSITION`` 0 (unknown)."""
    from h4lo.evaluate.scores import room_index

    tags = sorted(set(fp.tag.tolist()))
    space = room_index(fp.xy, fp.floor, rooms) + 1 if rooms else np.zeros(len(fp.t), np.int64)
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(list(fp.aps) + list(META))
    for i in range(len(fp.t)):
        r = fp.rss[i]
        w.writerow([NOT_HEARD if not np.isfinite(v) else _num(v) for v in r]
                   + [_num(fp.xy[i, 0]), _num(fp.xy[i, 1]), int(fp.floor[i]), 0, int(space[i]), 0, 0,
                      tags.index(fp.tag[i]), _num(fp.t[i])])
    return out.getvalue()

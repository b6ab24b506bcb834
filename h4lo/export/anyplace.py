"""Anyplace radio map (``indoor-radiomap-mean.txt`` style): ``# NaN -110``, a header ``# X, Y,
HEADING, <ap>, ...`` and one line per position with the mean RSS per access point (-110 = not
heard), positions in metres in the building frame; one block per floor, headed ``# FLOOR k``."""
from __future__ import annotations

import numpy as np

from h4lo.export.survey import Fingerprints

NAN_VALUE = -110


def write_anyplace(fp: Fingerprints) -> str:
    """The radio map text: fingerprints at the same position and floor are averaged in dB."""
    lines = [f"# NaN {NAN_VALUE}", "# X, Y, HEADING, " + ", ".join(fp.aps)]
    ok = np.isfinite(fp.xy).all(axis=1)
    for f in np.unique(fp.floor[ok]):
        lines.append(f"# FLOOR {int(f)}")
        on = ok & (fp.floor == f)
        keys, inv = np.unique(np.round(fp.xy[on], 2), axis=0, return_inverse=True)
        rss = fp.rss[on]
        for k, (x, y) in enumerate(keys):
            block = rss[inv.reshape(-1) == k]
            heard = np.isfinite(block)
            with np.errstate(invalid="ignore"):
                mean = np.where(heard.any(axis=0), np.nansum(block, axis=0) / np.maximum(heard.sum(axis=0), 1), np.nan)
            vals = [str(NAN_VALUE) if not np.isfinite(v) else f"{v:.2f}" for v in mean]
            lines.append(", ".join([f"{x:.2f}", f"{y:.2f}", "0"] + vals))
    return "\n".join(lines) + "\n"

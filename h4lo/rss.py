"""RSS rows: a session's ``rss`` stream read on the session clock and validated (dBm in range,
finite sorted times, no duplicated rows)."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from h4lo.clocks import stream_clock
from h4lo.errors import H4loError

if TYPE_CHECKING:
    from h4lo.session import Session


RSS_MIN, RSS_MAX = -120.0, 0.0


def check_rss(t: np.ndarray, ap: np.ndarray, tag: np.ndarray, rssi: np.ndarray, source: str,
              extra_keys: tuple = ()) -> None:
    """H4loError (naming ``source`` and the CSV line) for out-of-range RSS, non-finite or
    unsorted times, or a duplicated row: same t, ap, tag and ``extra_keys`` columns (e.g. the
    receiver ``rx`` and packet ``seq``) as another row."""
    rssi = np.asarray(rssi, float)
    t = np.asarray(t, float)
    bad = np.flatnonzero(~np.isfinite(rssi) | (rssi > RSS_MAX) | (rssi < RSS_MIN))
    if bad.size:
        i = int(bad[0])
        raise H4loError(f"{source}:{i + 2}: rssi {float(rssi[i])!r} dBm out of range; expected "
                        f"{RSS_MIN:g}..{RSS_MAX:g} dBm")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise H4loError(f"{source}:{int(bad[0]) + 2}: time is not a finite number")
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        raise H4loError(f"{source}:{int(back[0]) + 3}: time goes back (rows must be sorted by t)")
    key = np.char.add(np.char.add(np.asarray(ap).astype(str), "\x00"), np.asarray(tag).astype(str))
    for extra in extra_keys:
        key = np.char.add(np.char.add(key, "\x00"), np.asarray(extra).astype(str))
    same_t = np.flatnonzero(np.diff(t) == 0)
    if same_t.size:
        # Within runs of equal times, a repeated key is a duplicate row.
        order = np.lexsort((key, t))
        dup = np.flatnonzero((t[order][1:] == t[order][:-1]) & (key[order][1:] == key[order][:-1]))
        if dup.size:
            i = int(max(order[dup[0]], order[dup[0] + 1]))
            raise H4loError(f"{source}:{i + 2}: duplicate row (same t, ap, tag"
                            f"{' and packet' if extra_keys else ''} as another row)")


def read_rss(session: "Session") -> tuple[dict, dict]:
    """The session's ``rss`` rows with ``t`` on the session clock (validated), and the report of
    how that clock was found (see :func:`h4lo.clocks.stream_clock`)."""
    rss = session.read_table("rss")
    src = str(session.stream_path("rss"))
    for col in ("ap", "tag", "rssi"):
        if col not in rss:
            raise H4loError(f"{src}:1: missing column {col!r}; expected t, ap, tag, rssi")
    clock, clock_report = stream_clock(session, "rss")
    t = clock.to_session(rss["t"])
    check_rss(t, rss["ap"], rss["tag"], rss["rssi"], src, tuple(rss[c] for c in ("rx", "packet") if c in rss))
    return {**rss, "t": t}, clock_report

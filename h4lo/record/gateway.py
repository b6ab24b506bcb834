"""RSS from access-point gateways: their lines, their addresses, and importers of gateway logs.

Gateways push one JSON object a line: ``{"t": ..., "ap": ..., "tag": ..., "rssi": ...}`` (plus
``"token"`` when the listener is bound beyond loopback; see ``listener.py``). Every accepted line
is kept in ``raw/rss.bin`` (stamped on arrival); decoding happens from there, so a malformed line
is recorded, reported and skipped without stopping anything. Logs imported later are checked row
by row before anything reaches ``raw/``.
"""

from __future__ import annotations

import csv
import io
import ipaddress
import json
import math
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError

TAG_TCP, TAG_UDP = 1, 2
RSS_COLUMNS = ("t", "ap", "tag", "rssi")


def parse_listen(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); H4loError naming the option when malformed."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise H4loError(f"--rss-listen {text!r}: expected HOST:PORT, e.g. 127.0.0.1:9100")
    return host.strip("[]"), int(port)


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (or ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def name_problem(value: object, field: str) -> str | None:
    """Why ``value`` cannot be an access point or tag name, or None: it must be a string or an
    integer that writes as UTF-8 (no lone surrogates, e.g. a name cut mid-emoji) with no control
    characters."""
    if isinstance(value, bool) or not isinstance(value, (str, int)):
        return f"expected string '{field}', got {type(value).__name__}"
    text = str(value)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return f"'{field}' is not valid Unicode (a lone surrogate, e.g. a name cut mid-character)"
    if not text or any(unicodedata.category(c) == "Cc" for c in text):
        return f"'{field}' must be a non-empty name without control characters"
    return None


def rssi_problem(value: object) -> str | None:
    """Why ``value`` is not an RSS in dBm (a finite number between -130 and 20), or None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not -130 <= value <= 20:
        return f"expected 'rssi' in dBm between -130 and 20, got {value!r}"
    return None


def parse_line(line: bytes) -> tuple[str, str, float] | str:
    """(ap, tag, rssi) from one gateway line, or a one-line reason why it is not valid."""
    try:
        obj = json.loads(line)
    except ValueError as exc:  # not UTF-8, not JSON, or a number too long to convert
        return f"malformed JSON ({exc.__class__.__name__}: {str(exc)[:60]})"
    except RecursionError:
        return "malformed JSON (nested too deeply)"
    if not isinstance(obj, dict):
        return "expected a JSON object"
    ap, tag, rssi = obj.get("ap"), obj.get("tag"), obj.get("rssi")
    problem = name_problem(ap, "ap") or name_problem(tag, "tag") or rssi_problem(rssi)
    return problem if problem else (str(ap), str(tag), float(rssi))


@dataclass
class RssDecoded:
    columns: dict[str, np.ndarray]
    bad: list[tuple[float, str]] = field(default_factory=list)


def decode_lines(data: bytes, t: np.ndarray, end: np.ndarray) -> RssDecoded:
    """Decode the raw gateway log (one line per index record) into ``t ap tag rssi``."""
    starts = np.concatenate([[0], end[:-1]]).astype(np.int64)
    rows, bad = [], []
    for i in range(len(end)):  # one JSON line per record: parsing is per line by nature
        parsed = parse_line(data[starts[i] : end[i]])
        if isinstance(parsed, str):
            bad.append((float(t[i]), parsed))
        else:
            rows.append((float(t[i]), *parsed))
    return RssDecoded(_columns(rows), bad)


def _columns(rows: list[tuple[float, str, str, float]]) -> dict[str, np.ndarray]:
    rows = sorted(rows, key=lambda r: r[0])
    return {
        "t": np.array([r[0] for r in rows], float),
        "ap": np.array([r[1] for r in rows], dtype=str),
        "tag": np.array([r[2] for r in rows], dtype=str),
        "rssi": np.array([r[3] for r in rows], float),
    }


# -- gateway logs imported after a session ------------------------------------------------------
def _read_text(path: Path, what: str) -> str:
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise H4loError(f"{path}: cannot read {what} ({exc})") from None


def row_problem(t: float, ap: object, tag: object, rssi: float) -> str | None:
    """Why one imported RSS row cannot be kept, or None."""
    if not math.isfinite(t):
        return f"expected a finite Unix time in 't', got {t!r}"
    return name_problem(ap, "ap") or name_problem(tag, "tag") or rssi_problem(rssi)


class _Rows:
    """Rows of an imported log as they are read: kept, or (when not ``strict``) skipped with the
    reason; ``strict`` raises H4loError at the first bad row instead."""

    def __init__(self, path: Path, strict: bool, with_rx: bool = False):
        self.path, self.strict, self.with_rx = path, strict, with_rx
        self.rows: list[tuple[float, str, str, float]] = []
        self.rx: list[str] = []
        self.bad: list[tuple[float, str]] = []

    def reject(self, number: int, reason: str) -> None:
        if self.strict:
            raise H4loError(f"{self.path}:{number}: {reason}")
        self.bad.append((self.rows[-1][0] if self.rows else 0.0, f"{self.path.name}:{number}: {reason}"))

    def add(self, number: int, t: float, ap: str, tag: str, rssi: float, epoch0: float, rx: str | None = None) -> None:
        problem = row_problem(t, ap, tag, rssi)
        if problem:
            self.reject(number, problem)
            return
        self.rows.append((t - epoch0, ap, tag, float(rssi)))
        if rx is not None:
            self.rx.append(rx)

    def decoded(self) -> RssDecoded:
        order = sorted(range(len(self.rows)), key=lambda i: self.rows[i][0])
        columns = _columns(self.rows)
        if self.with_rx:
            columns["rx"] = np.array([self.rx[i] for i in order], dtype=str)
        return RssDecoded(columns, self.bad)


def read_csv_log(path: Path, epoch0: float, strict: bool = True) -> RssDecoded:
    """A CSV gateway log with header ``t,ap,tag,rssi`` (t in Unix seconds) on the session clock.

    Every row is checked (finite time, names, RSS in dBm); ``strict`` raises at the first bad row
    (before an import), otherwise bad rows are skipped and listed in ``bad`` (a rebuild)."""
    path = Path(path)
    reader = csv.reader(io.StringIO(_read_text(path, "gateway log")))
    out = _Rows(path, strict)
    try:
        header = [h.strip() for h in next(reader, [])]
        missing = [c for c in RSS_COLUMNS if c not in header]
        if missing:
            raise H4loError(f"{path}:1: missing column(s) {', '.join(missing)}; expected header t,ap,tag,rssi")
        col = {c: header.index(c) for c in RSS_COLUMNS}
        for number, row in enumerate(reader, start=2):
            if not row:
                continue
            if len(row) != len(header):
                out.reject(number, f"expected {len(header)} fields, got {len(row)}")
                continue
            try:
                t, rssi = float(row[col["t"]]), float(row[col["rssi"]])
            except ValueError:
                out.reject(number, "expected numbers in 't' and 'rssi'")
                continue
            out.add(number, t, row[col["ap"]], row[col["tag"]], rssi, epoch0)
    except csv.Error as exc:
        raise H4loError(f"{path}:{reader.line_num}: not a CSV gateway log ({exc})") from None
    return out.decoded()


def read_ble_robot_log(path: Path, epoch0: float, strict: bool = True) -> RssDecoded:
    """The BLE-robot dataset's raw anchor reports (``calibN_ble.txt``) on the session clock.

    Fields: epoch ms, anchor id, seq, length, pressure, n_ble, n_uwb, then n_ble blocks of
    ``rx_id tag_id ble_ts rssi pressure volt steps alert`` and n_uwb blocks of 4; RSS 0 = not heard.
    The access point is ``<anchor>`` and the receiver goes to ``rx``. ``strict`` as for
    :func:`read_csv_log`.
    """
    path = Path(path)
    out = _Rows(path, strict, with_rx=True)
    for number, line in enumerate(_read_text(path, "BLE-robot log").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            values = [int(f) for f in line.split("\t")]
        except ValueError:
            out.reject(number, "expected tab-separated integers")
            continue
        if len(values) < 7 or len(values) != 7 + 8 * values[5] + 4 * values[6]:
            out.reject(number, f"expected 7 + 8*n_ble + 4*n_uwb fields, got {len(values)}")
            continue
        t = values[0] / 1000.0 if abs(values[0]) < 1e300 else math.inf
        for b in range(values[5]):
            rx_id, tag_id, _, rssi = values[7 + 8 * b : 11 + 8 * b]
            if rssi != 0:
                out.add(number, t, str(values[1]), str(tag_id), rssi, epoch0, str(rx_id))
    return out.decoded()

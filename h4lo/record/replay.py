"""Decode ``raw/`` into ``streams/``: the one path used by the recorder, ``h4lo replay`` and repair.

Decoders by manifest name: ``rplidar-a1`` (lidar), ``bno055`` (imu), ``gateway-jsonl`` (rss, also
covering gateway logs added by ``h4lo import-rss``) and ``recorder-drops`` (``streams/drops.csv``:
the recorder's own events plus every loss the decoders found). ``raw/`` is only ever read.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError
from h4lo.record import bno055, gateway, rplidar
from h4lo.record.writer import read_raw
from h4lo.session import Scans, Session
from h4lo.tables import format_csv_table

TAG_NODES, TAG_EXPRESS, TAG_CONTROL = 1, 2, 3  # raw/lidar.idx tags: kind | segment << 4
LIDAR_MODES = {TAG_NODES: "nodes", TAG_EXPRESS: "express"}
IMPORT_FORMATS = {".csv": "csv", ".txt": "ble-robot"}  # raw/rss-import-N<suffix>


@dataclass
class Rebuilt:
    """A stream rebuilt from raw/: its content, the losses found, and notes on damage."""

    content: object
    drops: list[tuple[float, str, str, int, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def decode_lidar(raw_dir: Path) -> Rebuilt:
    """Scans from ``raw/lidar``: each run of scan chunks (between restarts) is decoded on its own."""
    raw = read_raw(raw_dir, "lidar")
    starts = np.concatenate([[0], raw.end[:-1]]).astype(np.int64)
    kinds = raw.tag & 0xF
    data_chunks = np.isin(kinds, list(LIDAR_MODES))
    boundary = np.flatnonzero(np.diff(np.concatenate([[-1], raw.tag, [-1]])) != 0)
    parts, drops = [], []
    chunk_end, chunk_t = raw.end[data_chunks], raw.t[data_chunks]
    for lo, hi in zip(boundary[:-1], boundary[1:]):
        tag = int(kinds[lo])
        if tag not in LIDAR_MODES:
            continue
        begin, stop = int(starts[lo]), int(raw.end[hi - 1])
        samples, decoder = rplidar.decode_stream(raw.data[begin:stop], LIDAR_MODES[tag])
        samples.end = samples.end + begin
        if len(samples):
            samples.start[0] = True  # a restart begins a new revolution
        parts.append(samples)
        size = rplidar.NODE_SIZE if tag == TAG_NODES else rplidar.CAPSULE_SIZE
        for offset, count in samples.drops:
            t = float(rplidar.byte_times(np.array([begin + offset]), raw.end, raw.t)[0])
            per = 1 if tag == TAG_NODES else 32
            # at most this many samples: skipped garbage that never was a sample counts too
            drops.append((t, "lidar", "resync", -(-count // size) * per, f"{count} bytes skipped at byte {begin + offset}"))
        if decoder.lost_samples:
            t = float(raw.t[hi - 1])
            drops.append((t, "lidar", "express_unplaced", decoder.lost_samples, "capsules without an adjacent successor"))
    samples = rplidar.Decoded.concat(parts)
    return Rebuilt(rplidar.to_scans(samples, chunk_end, chunk_t), drops, raw.notes)


def decode_imu(raw_dir: Path) -> Rebuilt:
    """IMU samples from the burst replies in ``raw/imu``."""
    raw = read_raw(raw_dir, "imu")
    out = bno055.decode_bursts(raw.data, raw.end, raw.t, raw.tag)
    drops = [(t, "imu", "bus_overrun" if "0x07" in what else "imu_error", 0 if "0x07" in what else 1,
              what + (" (retried)" if "0x07" in what else "")) for t, what in out.bad]
    return Rebuilt(out.columns, drops, raw.notes)


def decode_rss(session: Session, raw_files: list[str], epoch0: float) -> Rebuilt:
    """RSS from the live gateway log and any imported gateway logs, merged by time; bad rows of
    imported logs are skipped and accounted as ``bad_line`` like bad gateway lines."""
    parts, drops, notes = [], [], []
    for rel in raw_files:
        path = session.resolve(rel)
        if rel == "raw/rss.bin":
            raw = read_raw(session.path / "raw", "rss")
            decoded = gateway.decode_lines(raw.data, raw.t, raw.end)
            notes += raw.notes
        elif rel == "raw/rss.idx":
            continue
        elif path.suffix in IMPORT_FORMATS:
            reader = gateway.read_csv_log if IMPORT_FORMATS[path.suffix] == "csv" else gateway.read_ble_robot_log
            decoded = reader(path, epoch0, strict=False)
        else:
            raise H4loError(f"{path}: unknown RSS raw file (expected raw/rss.bin or raw/rss-import-N.csv|.txt)")
        drops += [(t, "rss", "bad_line", 1, what) for t, what in decoded.bad]
        parts.append(decoded.columns)
    columns = {c: np.concatenate([p[c] for p in parts]) if parts else np.zeros(0) for c in gateway.RSS_COLUMNS}
    for c in ("ap", "tag"):
        columns[c] = columns[c].astype(str)
    if any("rx" in p for p in parts):
        columns["rx"] = np.concatenate([p.get("rx", np.full(len(p["t"]), "", dtype=object)).astype(str) for p in parts])
    order = np.argsort(columns["t"], kind="stable")
    return Rebuilt({k: v[order] for k, v in columns.items()}, drops, notes)


def read_events(path: Path) -> Rebuilt:
    """The recorder's ``raw/events.csv`` up to a torn last line; malformed rows are skipped, with a
    note each."""
    if not path.exists():
        return Rebuilt([])
    text = path.read_text(errors="replace")
    text = text[: text.rfind("\n") + 1]
    out, notes = [], []
    try:
        rows = list(csv.reader(io.StringIO(text)))[1:]
    except csv.Error as exc:
        return Rebuilt([], notes=[f"{path}: unreadable ({exc}); its events are left out"])
    for number, row in enumerate(rows, start=2):
        try:
            event = (float(row[0]), row[1], row[2], int(row[3]), row[4])
        except (ValueError, IndexError):
            event = None
        if event is None or len(row) != 5 or not np.isfinite(event[0]):
            notes.append(f"{path.name}:{number}: expected t,stream,kind,count,detail; row left out")
            continue
        out.append(event)
    return Rebuilt(out, notes=notes)
def drops_table(rows: list[tuple[float, str, str, int, str]]) -> dict[str, np.ndarray]:
    """``t stream kind count detail`` columns sorted by time."""
    rows = sorted(rows, key=lambda r: r[0])
    return {
        "t": np.array([r[0] for r in rows], float),
        "stream": np.array([r[1] for r in rows], dtype=str),
        "kind": np.array([r[2] for r in rows], dtype=str),
        "count": np.array([r[3] for r in rows], np.int64),
        "detail": np.array([r[4] for r in rows], dtype=str),
    }


def epoch_origin(session: Session) -> tuple[float, list[str]]:
    """Unix time of session clock 0 (from the recorder's raw/recorder.json, else the manifest's
    ``created``), and a note when recorder.json could not be read."""
    info = session.resolve("raw/recorder.json")
    notes = []
    if info.exists():
        try:
            t0 = float(json.loads(info.read_text())["t0_epoch"])
            if np.isfinite(t0):
                return t0, notes
        except (ValueError, KeyError, TypeError, UnicodeDecodeError):
            pass
        notes.append(f"{info}: expected a JSON object with a finite 't0_epoch'; using the manifest's 'created'")
    created = session.manifest.get("created")
    if isinstance(created, datetime):
        return created.replace(tzinfo=created.tzinfo or timezone.utc).timestamp(), notes
    if isinstance(created, str):
        return datetime.fromisoformat(created.replace("Z", "+00:00")).timestamp(), notes
    return 0.0, notes + [f"{session.path}: no 'created' time; imported Unix times are kept as they are"]


RECORDER_DECODERS = ("rplidar-a1", "bno055", "gateway-jsonl", "recorder-drops")


def other_decoders(session: Session) -> dict[str, str]:
    """Streams with ``raw`` + ``decoder`` that another part rebuilds (importers), by name."""
    return {name: entry["decoder"] for name, entry in session.streams().items()
            if entry.get("raw") and entry.get("decoder") not in (None, *RECORDER_DECODERS)}


def decode_session(session: Session) -> tuple[dict[str, Rebuilt], list[str]]:
    """Every recorder stream of the session decoded from raw/ (drops last, from all the others),
    and a line for each stream that could not be decoded (the others are decoded all the same)."""
    out: dict[str, Rebuilt] = {}
    failed: list[str] = []
    raw_dir = session.path / "raw"
    epoch0, epoch_notes = epoch_origin(session)
    all_drops: list = []
    for name, entry in session.streams().items():
        decoder = entry.get("decoder")
        if not entry.get("raw") or decoder not in ("rplidar-a1", "bno055", "gateway-jsonl"):
            continue
        try:
            if decoder == "rplidar-a1":
                out[name] = decode_lidar(raw_dir)
            elif decoder == "bno055":
                out[name] = decode_imu(raw_dir)
            else:
                out[name] = decode_rss(session, list(entry["raw"]), epoch0)
                out[name].notes[:0] = epoch_notes
        except H4loError as exc:
            failed.append(f"{name}: not rebuilt from raw/ ({exc}); left unchanged")
            continue
        all_drops += out[name].drops
    for name, entry in session.streams().items():
        if entry.get("decoder") == "recorder-drops":
            events = read_events(session.resolve("raw/events.csv"))
            out[name] = Rebuilt(drops_table(events.content + all_drops), notes=events.notes)
    return out, failed


def _write(session: Session, name: str, decoded: Rebuilt) -> str:
    entry = {k: v for k, v in session.streams()[name].items() if k not in ("kind",)}
    if isinstance(decoded.content, Scans):
        session.write_scans(name, decoded.content, overwrite=True, **entry)
        return f"{name}: {len(decoded.content)} scans, {len(decoded.content.angle)} points"
    session.write_table(name, decoded.content, overwrite=True, **entry)
    return f"{name}: {len(decoded.content['t'])} rows"


def rebuild_streams(session: Session) -> list[str]:
    """Write every recorder stream from raw/ (holding the session's lock); one message per stream
    written, per note on damage, and per stream that could not be rebuilt."""
    with session.locked():
        decoded_all, failed = decode_session(session)
        messages = []
        for name, decoded in decoded_all.items():
            messages += [f"{name}: {note}" for note in decoded.notes]
            messages.append(f"rebuilt {session.streams()[name]['file']} from raw/ ({_write(session, name, decoded)})")
    return messages + failed


def repair_session(session: Session) -> list[str]:
    """Rebuild every recorder stream from raw/ (after a crash or a damaged stream file).

    Streams with another part's decoder (an importer's) are left as they are, with a message.
    """
    skipped = [f"{name}: decoder {decoder!r} is not the recorder's; left unchanged (import again to rebuild it)"
               for name, decoder in other_decoders(session).items()]
    return rebuild_streams(session) + skipped


def replay_session(session: Session) -> list[str]:
    """Decode raw/ again and compare with streams/; one line per difference (empty = identical).

    Only the recorder's streams are compared (see ``other_decoders`` for the rest).
    """
    decoded_all, failed = decode_session(session)
    problems = list(failed)
    for name, decoded in decoded_all.items():
        path = session.stream_path(name)
        if not path.exists():
            problems.append(f"{name}: {path.relative_to(session.path)} is missing (run 'h4lo check --repair')")
            continue
        if isinstance(decoded.content, Scans):
            stored = session.read_scans(name)
            for key in ("t", "offsets", "angle", "range", "quality", "point_dt"):
                a, b = getattr(stored, key), getattr(decoded.content, key)
                if (a is None) != (b is None) or (a is not None and (a.shape != b.shape or not np.array_equal(a, b))):
                    problems.append(f"{name}: array {key!r} differs from raw/ ({_shape(a)} stored, {_shape(b)} decoded)")
        elif path.read_text() != format_csv_table(decoded.content):
            problems.append(f"{name}: {path.relative_to(session.path)} differs from what raw/ decodes to")
    return problems


def _shape(a) -> str:
    return "none" if a is None else f"{len(a)} values"

"""Crash-safe, append-only recording files.

A raw log is two files under ``raw/``: ``<name>.bin``, the bytes exactly as received, and
``<name>.idx``, one 20-byte record per received chunk: float64 receive time (session clock),
uint64 end offset in ``.bin``, uint32 tag (what the chunk is, device specific). Files are only
ever appended to; a background thread fsyncs them at least every ``fsync_interval_s``, so a killed
recorder loses at most that much. Readers tolerate a torn last record.
"""

from __future__ import annotations

import csv
import errno
import io
import os
import shutil
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

IDX = struct.Struct("<dQI")
IDX_DTYPE = np.dtype([("t", "<f8"), ("end", "<u8"), ("tag", "<u4")])
EVENT_COLUMNS = ("t", "stream", "kind", "count", "detail")


class DiskFull(Exception):
    """Free space fell below the reserve (or a write failed with ENOSPC)."""


class _Appender:
    """A file opened for appending, with a lock and fsync bookkeeping."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.handle = open(self.path, "ab")
        self.lock = threading.Lock()
        self.dirty = False

    def write(self, data: bytes) -> None:
        with self.lock:
            try:
                self.handle.write(data)
            except OSError as exc:
                if exc.errno == errno.ENOSPC:
                    raise DiskFull(f"{self.path}: no space left on device") from None
                raise
            self.dirty = True

    def sync(self) -> None:
        with self.lock:
            if not self.dirty:
                return
            try:
                self.handle.flush()
                os.fsync(self.handle.fileno())
            except OSError as exc:
                if exc.errno == errno.ENOSPC:
                    raise DiskFull(f"{self.path}: no space left on device") from None
                raise
            self.dirty = False

    def close(self) -> None:
        try:
            self.sync()
        finally:
            self.handle.close()


class RawLog:
    """``raw/<name>.bin`` + ``raw/<name>.idx``: bytes as received, with receive stamps."""

    def __init__(self, raw_dir: Path, name: str):
        self.name = name
        self.bin = _Appender(Path(raw_dir) / f"{name}.bin")
        self.idx = _Appender(Path(raw_dir) / f"{name}.idx")
        self.size = self.bin.path.stat().st_size
        self._lock = threading.Lock()

    @property
    def files(self) -> list[str]:
        """Names of the two files relative to the session (``raw/...``)."""
        return [f"raw/{self.bin.path.name}", f"raw/{self.idx.path.name}"]

    def append(self, data: bytes, t: float, tag: int = 0) -> None:
        """Append one received chunk stamped ``t`` (session clock)."""
        if not data:
            return
        with self._lock:
            self.bin.write(data)
            self.size += len(data)
            self.idx.write(IDX.pack(t, self.size, tag))

    def sync(self) -> None:
        self.bin.sync()
        self.idx.sync()

    def close(self) -> None:
        self.bin.close()
        self.idx.close()


@dataclass
class RawData:
    """A raw log read back: the bytes and, per chunk, stamp, end offset and tag."""

    data: bytes
    t: np.ndarray
    end: np.ndarray
    tag: np.ndarray
    notes: list[str]


def read_raw(raw_dir: Path, name: str) -> RawData:
    """Read ``raw/<name>.bin/.idx`` up to any damage (torn record, index beyond the data)."""
    raw_dir = Path(raw_dir)
    data = (raw_dir / f"{name}.bin").read_bytes() if (raw_dir / f"{name}.bin").exists() else b""
    blob = (raw_dir / f"{name}.idx").read_bytes() if (raw_dir / f"{name}.idx").exists() else b""
    notes = []
    whole = len(blob) // IDX.size * IDX.size
    if whole != len(blob):
        notes.append(f"raw/{name}.idx: ignored a torn last record ({len(blob) - whole} bytes)")
    idx = np.frombuffer(blob[:whole], IDX_DTYPE)
    end = idx["end"].astype(np.int64)
    bad = np.flatnonzero((end > len(data)) | (np.diff(end, prepend=0) <= 0))
    if len(bad):
        notes.append(f"raw/{name}.idx: record {bad[0]} and later do not match raw/{name}.bin; read up to it")
        idx, end = idx[: bad[0]], end[: bad[0]]
    t, tag = _monotonic(idx["t"].astype(float), name, notes), idx["tag"].astype(np.int64)
    stamped = int(end[-1]) if len(end) else 0
    if stamped < len(data):
        notes.append(f"raw/{name}.bin: {len(data) - stamped} bytes after the last stamp (written just before a stop) left out")
        data = data[:stamped]
    return RawData(data, t, end, tag, notes)


def _monotonic(t: np.ndarray, name: str, notes: list[str]) -> np.ndarray:
    """Receive stamps as the monotonic clock gave them: a stamp that is not finite or goes back
    (a damaged record) takes the stamp before it, so the chunk's bytes are kept."""
    held = np.maximum.accumulate(np.where(np.isfinite(t), t, -np.inf)) if len(t) else t
    held = np.where(np.isfinite(held), held, 0.0)  # before the first finite stamp: the clock's origin
    damaged = int(np.count_nonzero(held != t))
    if damaged:
        notes.append(f"raw/{name}.idx: {damaged} stamp(s) not finite or going back in time (first at record "
                     f"{int(np.argmax(held != t))}); each took the stamp before it")
    return held


class EventLog:
    """Append-only ``raw/events.csv`` (``t stream kind count detail``): every fault the recorder saw."""

    def __init__(self, path: Path):
        new = not Path(path).exists() or Path(path).stat().st_size == 0
        self.file = _Appender(path)
        if new:
            self.file.write(b"t,stream,kind,count,detail\n")

    def add(self, t: float, stream: str, kind: str, count: int, detail: str) -> None:
        out = io.StringIO()
        csv.writer(out, lineterminator="\n").writerow([repr(float(t)), stream, kind, int(count), detail])
        self.file.write(out.getvalue().encode())

    def sync(self) -> None:
        self.file.sync()

    def close(self) -> None:
        self.file.close()


class Flusher:
    """Background fsync of registered logs every ``interval_s``; checks free space against ``reserve_bytes``."""

    def __init__(self, logs: list, folder: Path, interval_s: float = 0.5, reserve_bytes: int = 64 << 20, on_full=None):
        self.logs = logs
        self.folder = Path(folder)
        self.interval_s = interval_s
        self.reserve_bytes = reserve_bytes
        self.on_full = on_full or (lambda message: None)
        self.free_bytes = shutil.disk_usage(self.folder).free
        self.full: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="flusher")

    def start(self) -> "Flusher":
        self._thread.start()
        return self

    def sync_all(self) -> None:
        """fsync everything now; records DiskFull instead of raising."""
        for log in list(self.logs):
            try:
                log.sync()
            except DiskFull as exc:
                self._full(str(exc))

    def _full(self, message: str) -> None:
        if self.full is None:
            self.full = message
            self.on_full(message)

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            started = time.monotonic()
            self.sync_all()
            self.free_bytes = shutil.disk_usage(self.folder).free
            if self.free_bytes < self.reserve_bytes:
                self._full(f"{self.folder}: only {self.free_bytes >> 20} MiB free (reserve {self.reserve_bytes >> 20} MiB)")
            self.last_sync_s = time.monotonic() - started

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self.sync_all()

"""Writing files safely: new files created exclusively, atomic replacement with fsync, and an
exclusive lock per folder.

Every writer of a session (manifest, streams, derived stages, the report) goes through these, so a
file planted under a temporary name (a symlink in a downloaded session) is never followed, and a
crash leaves either the old file or the new one, on disk.
"""

from __future__ import annotations

import errno
import fcntl
import os
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from h4lo.errors import BusyError


def fsync_dir(path: Path) -> None:
    """fsync a folder, so that the names created or renamed in it reach the disk."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_new(path: Path, data: bytes | str) -> None:
    """Create ``path`` (never following or replacing anything already there), write and fsync it."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
    with os.fdopen(fd, "wb") as handle:
        handle.write(data.encode() if isinstance(data, str) else data)
        handle.flush()
        os.fsync(handle.fileno())


def atomic_write(path: Path, data: bytes | str) -> None:
    """Replace ``path`` with ``data``: a fresh temporary file in the same folder (``mkstemp``,
    created exclusively), fsync, rename over ``path``, fsync of the folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, "wb") as handle:
            handle.write(data.encode() if isinstance(data, str) else data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


class _Held:
    """One folder's lock as held by this process: the open folder and how often it was taken."""

    def __init__(self, fd: int):
        self.fd, self.depth = fd, 1


_held: dict[str, _Held] = {}
_held_lock = threading.Lock()


@contextmanager
def folder_lock(folder: Path, what: str) -> Iterator[None]:
    """Hold an exclusive lock on ``folder`` (``flock`` on the folder itself; no file is created).

    Another process holding it makes this raise ``H4loError("<folder>: <what> busy ...")`` at once.
    Re-entrant within one process, so a command and the library calls it makes can all take it."""
    key = os.path.realpath(folder)
    with _held_lock:
        held = _held.get(key)
        if held is not None:
            held.depth += 1
        else:
            fd = os.open(key, os.O_RDONLY | os.O_DIRECTORY)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                    raise BusyError(f"{folder}: {what} busy (another h4lo command is writing it; "
                                    "try again when it has finished)") from None
                raise
            _held[key] = _Held(fd)
    try:
        yield
    finally:
        with _held_lock:
            held = _held[key]
            held.depth -= 1
            if held.depth == 0:
                del _held[key]
                os.close(held.fd)  # closing the last descriptor releases the flock

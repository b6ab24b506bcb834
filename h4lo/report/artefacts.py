"""Validated readers for the time columns a report shows (JSON documents are read by
``h4lo.jsonfiles``, maps by ``h4lo.mapfiles``).

Every reader raises ``H4loError`` with one line naming the file and what was expected.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError


def read_time_column(path: Path) -> np.ndarray:
    """The first column (``t``) of a CSV or TUM file as float64, read fast and validated."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise H4loError(f"{path}: cannot read ({exc})") from None
    lines = text.splitlines()
    if text and not text.endswith("\n"):
        lines = lines[:-1]  # a final line cut by a killed writer
    sep = "," if path.suffix == ".csv" else None
    skip = 1 if sep else 0
    first = [ln.split(sep, 1)[0] for ln in lines[skip:] if ln.strip() and not ln.startswith("#")]
    try:
        return np.array(first, dtype=np.float64)
    except ValueError:
        bad = next(i for i, v in enumerate(first) if not _is_float(v))
        raise H4loError(f"{path}: row {bad + 1}: time expected a number, got {first[bad]!r}")


def read_scan_times(path: Path) -> np.ndarray:
    """The revolution times ``t`` of a scans ``.npz`` stream."""
    try:
        with np.load(path) as npz:
            return np.asarray(npz["t"], dtype=np.float64)
    except KeyError:
        raise H4loError(f"{path}: expected an array 't' (scans stream)") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise H4loError(f"{path}: cannot read scans ({exc})") from None


def _is_float(value: str) -> bool:
    try:
        float(value)
    except ValueError:
        return False
    return True

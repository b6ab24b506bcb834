"""CSV tables as dictionaries of numpy columns, read with validation."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Mapping

import numpy as np

from h4lo.errors import H4loError

Table = dict[str, np.ndarray]


def format_csv_table(columns: Mapping[str, np.ndarray]) -> str:
    """Render columns of equal length as CSV text with a header line."""
    names = list(columns)
    arrays = [np.asarray(columns[n]) for n in names]
    lengths = {len(a) for a in arrays}
    if len(lengths) > 1:
        raise ValueError(f"columns differ in length: {dict(zip(names, map(len, arrays)))}")
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(names)
    float_cols = [a.dtype.kind == "f" for a in arrays]
    as_lists = [a.tolist() for a in arrays]
    for row in zip(*as_lists):
        writer.writerow(
            ["" if (f and v != v) else (repr(v) if f else v) for v, f in zip(row, float_cols)]
        )
    return out.getvalue()


def read_csv_table(
    path: Path,
    required: tuple[str, ...] = (),
    strings: tuple[str, ...] = (),
    sorted_by: str | None = None,
    finite: tuple[str, ...] = (),
) -> Table:
    """Read a CSV table with a header into columns.

    Columns named in ``strings`` stay text; every other column must be numeric (empty = NaN), and
    those named in ``finite`` must hold a finite number on every row.
    A missing column, a short row or a non-number raises H4loError naming the file and line. A
    final line without its newline (a writer killed mid-line) is ignored: the file is read up to the
    damage.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise H4loError(f"{path}: cannot read table ({exc})") from None
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise H4loError(f"{path}: empty file, expected a CSV header line")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in required if c not in header]
    if missing:
        raise H4loError(f"{path}:1: missing column(s) {', '.join(missing)}; header is {header}")
    body = rows[1:]
    for number, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise H4loError(f"{path}:{number}: expected {len(header)} fields, got {len(row)}")
    table: Table = {}
    for index, name in enumerate(header):
        values = [row[index] for row in body]
        if name in strings:
            table[name] = np.array(values, dtype=str)
            continue
        try:
            table[name] = np.array([float(v) if v != "" else np.nan for v in values], dtype=float)
        except ValueError:
            bad = next(i for i, v in enumerate(values) if not _is_number(v))
            raise H4loError(
                f"{path}:{bad + 2}: column {name!r} expected a number, got {values[bad]!r}"
            ) from None
    for name in finite:
        bad_rows = np.flatnonzero(~np.isfinite(table[name])) if name in table else []
        if len(bad_rows):
            raise H4loError(f"{path}:{bad_rows[0] + 2}: column {name!r} expected a finite number, "
                            f"got {body[bad_rows[0]][header.index(name)]!r}")
    if sorted_by is not None and sorted_by in table and len(body) > 1:
        steps = np.diff(table[sorted_by])
        if np.any(steps < 0):
            bad = int(np.argmax(steps < 0)) + 3
            raise H4loError(f"{path}:{bad}: column {sorted_by!r} is not sorted (goes back in time)")
    return table


def _is_number(value: str) -> bool:
    if value == "":
        return True
    try:
        float(value)
    except ValueError:
        return False
    return True

"""JSON documents: written with numpy values, read validated.

Every reader raises ``H4loError`` with one line naming the file and what was expected.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from h4lo.errors import H4loError


def json_default(value: Any) -> Any:
    """``json.dumps(default=...)`` for numpy scalars and arrays and paths."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def read_json(path: Path, required: tuple[str, ...] = ()) -> dict:
    """Read a JSON object and check it has the ``required`` keys."""
    try:
        doc = json.loads(Path(path).read_text())
    except OSError as exc:
        raise H4loError(f"{path}: cannot read ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        line = getattr(exc, "lineno", "?")
        raise H4loError(f"{path}:{line}: expected JSON ({exc.args[0].split(':')[0]})") from None
    if not isinstance(doc, dict):
        raise H4loError(f"{path}: expected a JSON object, got {type(doc).__name__}")
    missing = [k for k in required if k not in doc]
    if missing:
        raise H4loError(f"{path}: missing key(s) {', '.join(missing)}")
    return doc


def records(path: Path, doc: dict, key: str, fields: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The list ``doc[key]`` of objects as numeric columns; a bad entry names its index."""
    items = doc.get(key)
    if not isinstance(items, list):
        raise H4loError(f"{path}: {key!r} expected a list")
    columns: dict[str, list[float]] = {f: [] for f in fields}
    for index, item in enumerate(items):
        if not isinstance(item, dict):
            raise H4loError(f"{path}: {key}[{index}] expected an object")
        for f in fields:
            try:
                columns[f].append(float(item[f]))
            except KeyError:
                raise H4loError(f"{path}: {key}[{index}] missing {f!r}") from None
            except (TypeError, ValueError):
                raise H4loError(f"{path}: {key}[{index}].{f} expected a number") from None
    return {f: np.array(v, dtype=float) for f, v in columns.items()}

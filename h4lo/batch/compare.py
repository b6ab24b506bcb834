"""What two runs of the same sessions must agree on, byte for byte: every derived file, with the
times that differ between any two runs left out (``created``/``seconds`` in ``provenance.json``,
a plugin's own timing in its summary, the report's "generated" stamp)."""
from __future__ import annotations

import json
import re
from pathlib import Path

RUN_TIMES = ("created", "seconds")
"""Provenance fields that record when and how long, not what."""
PLUGIN_TIMES = ("seconds", "scans_per_s")
"""Summary fields in which a plugin reports its own speed."""


def derived_outputs(session: Path) -> dict[str, bytes]:
    """Every file under ``session/derived/`` (by path relative to the session), the times left out."""
    found = {}
    for path in sorted((Path(session) / "derived").rglob("*")):
        if not path.is_file():
            continue
        data = path.read_bytes()
        if path.name == "provenance.json":
            record = json.loads(data)
            for key in RUN_TIMES:
                record.pop(key, None)
            for key in PLUGIN_TIMES:
                record.get("summary", {}).pop(key, None)
            data = json.dumps(record, sort_keys=True).encode()
        elif path.name == "report.html":
            data = re.sub(rb"generated [^<]*", b"", data)
        found[str(path.relative_to(session))] = data
    return found


def differences(first: dict[str, bytes], second: dict[str, bytes]) -> list[str]:
    """The files that are in only one of two :func:`derived_outputs` or differ."""
    return sorted(name for name in first.keys() | second.keys() if first.get(name) != second.get(name))

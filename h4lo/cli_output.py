"""Printing command results: human lines, or one JSON document with --json."""

from __future__ import annotations

import json
import math
from typing import Any

import click


def emit(data: Any, json_mode: bool, lines: list[str]) -> None:
    """Print ``data`` as JSON in --json mode, else the human-readable ``lines``."""
    if json_mode:
        click.echo(json.dumps(data, indent=2, default=str))
    else:
        for line in lines:
            click.echo(line)


def figure(value: Any, digits: int = 3) -> str:
    """A number as people read it: ``digits`` significant digits, never an exponent
    (3.7843443040521962 -> 3.78, 1805.0 -> 1805, 0.012345 -> 0.0123); other values as text."""
    if isinstance(value, bool) or not isinstance(value, float):
        return str(value)
    if not math.isfinite(value) or value == 0 or value.is_integer():
        return str(int(value)) if math.isfinite(value) else str(value)
    decimals = max(0, digits - 1 - math.floor(math.log10(abs(value))))
    return f"{value:.{decimals}f}"

"""How much memory a probability grid of a session's scans needs at least, checked before the
grid plugin allocates anything: a cell size far too fine is refused in one line, not found out by
the operating system."""

from __future__ import annotations

import os

import numpy as np

from h4lo.errors import H4loError
from h4lo.session import Scans

GRID_BYTES_PER_CELL = 12  # a probability grid keeps float32 log-odds, float32 probability and an int32 stamp per cell


def largest_scan_area(scans: Scans, min_range: float, max_range: float) -> float:
    """The largest area (m²) the returns of one scan enclose: the triangles between the sensor and
    each pair of returns adjacent in angle (at most 180° apart), which lie inside any rectangle that
    holds the sensor and the returns, whatever its orientation."""
    r = scans.range.astype(np.float64)
    ok = np.isfinite(r) & (r >= max(min_range, 1e-6)) & (r <= max_range)
    if not ok.any():
        return 0.0
    scan_of = np.repeat(np.arange(len(scans)), np.diff(scans.offsets))[ok]
    a, r = scans.angle.astype(np.float64)[ok], r[ok]
    if np.any((np.diff(a) < 0) & (np.diff(scan_of) == 0)):  # devices send a scan in angle order: rarely needed
        order = np.lexsort((a, scan_of))
        a, r, scan_of = a[order], r[order], scan_of[order]
    first = np.flatnonzero(np.diff(np.concatenate([[-1], scan_of])))
    last = np.append(first[1:], len(r)) - 1
    nxt = np.arange(1, len(r) + 1)
    nxt[last] = first  # each scan's polygon closes back on its first return
    step = a[nxt] - a
    step[last] += 2 * np.pi
    wedge = np.where((step >= 0) & (step <= np.pi), 0.5 * r * r[nxt] * np.sin(np.clip(step, 0, np.pi)), 0.0)
    return float(np.bincount(scan_of, weights=wedge).max())


def grid_bytes(area: float, resolution: float) -> float:
    """Memory of grid cells of ``resolution`` covering ``area`` m²."""
    return area / resolution ** 2 * GRID_BYTES_PER_CELL


def available_memory() -> float:
    """Bytes of memory available to this process now (MemAvailable on Linux)."""
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def check_grid_memory(scans: Scans, cell_sizes: dict[str, float], min_range: float, max_range: float) -> None:
    """Refuse, in one line, a cell size (``cell_sizes``: parameter name -> metres) whose grid cannot
    fit in the memory available: every grid holds at least one whole scan (see
    :func:`largest_scan_area`)."""
    area, available = largest_scan_area(scans, min_range, max_range), available_memory()
    for name, size in cell_sizes.items():
        needed = grid_bytes(area, size)
        if needed > available:
            raise H4loError(f"--set poses.{name}={size:g}: a grid of this session's scans at this cell size needs "
                            f"at least {_bytes(needed)} of memory, more than the {_bytes(available)} available; "
                            f"use a coarser {name}")


def _bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} PiB"

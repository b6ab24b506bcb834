"""CARMEN log files (``.clf``) into sessions: laser scans and odometry.

Reads ``FLASER``/``RLASER`` (old format: 180° scans, ranges then laser pose, odometry pose,
``ipc_timestamp host logger_timestamp``), ``RAWLASER1..4``, ``ROBOTLASER0/1`` (scan geometry given
on the line) and ``ODOM`` lines; other messages (and comments, in any encoding) are ignored.
Timestamps are the lines' ``ipc_timestamp`` (epoch seconds), kept exactly. Readings at or above the
laser's maximum range are "no return" (range 0). Malformed lines (and a last line cut off) are
skipped; scans whose timestamp does not increase are dropped, and non-finite odometry poses left
out; all are counted in the session notes, which the import command prints.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError
from h4lo.geometry import Trajectory
from h4lo.importers.base import SessionImporter
from h4lo.params import Params, param
from h4lo.session import Scans, Session, nominal_rate

LASER_TAGS = ("FLASER", "RLASER", "RAWLASER1", "RAWLASER2", "RAWLASER3", "RAWLASER4", "ROBOTLASER0", "ROBOTLASER1")


@dataclass
class CarmenParams(Params):
    """Parameters of the ``carmen`` importer."""

    laser: str = param("FLASER", "which laser message to import (FLASER, RLASER, RAWLASER1, ROBOTLASER1, ...)",
                       choices=LASER_TAGS)
    max_range: float = param(80.0, "FLASER/RLASER readings at or above this are no return (m)", gt=0)


@dataclass
class CarmenLog:
    """What a log holds: scans (angles, ranges) with times, odometry poses, and counts."""

    t: list[float]
    angles: list[np.ndarray]
    ranges: list[np.ndarray]
    odom_t: list[float]
    odom: list[tuple[float, float, float]]
    odom_lines: int = 0
    lines: int = 0
    malformed: int = 0
    first_malformed: int = 0
    dropped_time: int = 0
    dropped_odom: int = 0
    no_return: int = 0

    def skip(self, number: int) -> None:
        """Count a malformed line."""
        self.malformed += 1
        self.first_malformed = self.first_malformed or number


def _parse_laser(tag: str, parts: list[str], max_range: float) -> tuple[np.ndarray, np.ndarray, float, tuple | None]:
    """Angles, ranges (0 = no return), time and odometry pose (or None) of one laser line;
    ValueError when the line is malformed."""
    if tag in ("FLASER", "RLASER"):
        n = int(parts[1])
        ranges = np.array(parts[2 : 2 + n], float)
        rest = parts[2 + n :]
        if n < 2 or len(ranges) != n or len(rest) < 9:
            raise ValueError("short line")
        angles = -np.pi / 2 + np.arange(n) * (np.pi / (n - 1))
        odom = (float(rest[3]), float(rest[4]), float(rest[5]))
        t = float(rest[6])
        limit = max_range
    else:
        start, fov, _res, limit = (float(v) for v in parts[2:6])
        n = int(parts[8])
        ranges = np.array(parts[9 : 9 + n], float)
        n_rem = int(parts[9 + n])
        rest = parts[10 + n + n_rem :]
        if n < 2 or len(ranges) != n:
            raise ValueError("short line")
        angles = start + np.arange(n) * (fov / (n - 1))
        if tag.startswith("ROBOTLASER"):
            if len(rest) < 14:
                raise ValueError("short line")
            odom = (float(rest[3]), float(rest[4]), float(rest[5]))
            t = float(rest[11])
        else:
            if len(rest) < 3:
                raise ValueError("short line")
            odom = None
            t = float(rest[0])
    if not np.isfinite(t):
        raise ValueError("timestamp not finite")
    bad = ~np.isfinite(ranges) | (ranges <= 0) | (ranges >= limit)
    return angles, np.where(bad, 0.0, ranges), t, odom


def read_carmen(path: Path, laser: str = "FLASER", max_range: float = 80.0) -> CarmenLog:
    """Parse a CARMEN log, skipping (and counting) malformed lines."""
    log = CarmenLog([], [], [], [], [])
    odom_lines: tuple[list, list] = ([], [])
    last_t = -np.inf
    with open(path, "rb") as fh:
        for number, raw in enumerate(fh, start=1):
            log.lines = number
            parts = raw.decode("ascii", "replace").split()
            if not parts or parts[0] not in (laser, "ODOM"):
                continue  # comments, other messages (whatever their bytes)
            if not raw.endswith(b"\n") and fh.peek(1) == b"":
                log.skip(number)  # a last line cut off: its last number may be cut too
                break
            try:
                if parts[0] == "ODOM":
                    x, y, th = (float(v) for v in parts[1:4])
                    t = float(parts[7])
                    if np.isfinite([x, y, th, t]).all() and (not odom_lines[0] or t > odom_lines[0][-1]):
                        odom_lines[0].append(t)
                        odom_lines[1].append((x, y, th))
                    continue
                angles, ranges, t, odom = _parse_laser(parts[0], parts, max_range)
            except (ValueError, IndexError):
                log.skip(number)
                continue
            if t <= last_t:
                log.dropped_time += 1
                continue
            log.no_return += int(np.count_nonzero(ranges == 0))
            log.t.append(t)
            log.angles.append(angles)
            log.ranges.append(ranges)
            last_t = t
            if odom is not None and np.all(np.isfinite(odom)):
                log.odom_t.append(t)
                log.odom.append(odom)
            elif odom is not None:
                log.dropped_odom += 1  # the scan is kept, without an odometry pose
    if odom_lines[0]:  # ODOM messages are the odometry when the log has them
        log.odom_t, log.odom = odom_lines
        log.odom_lines = len(odom_lines[0])
    return log


class CarmenImporter(SessionImporter, name="carmen", source_name="CARMEN log"):
    """Import a CARMEN ``.clf`` log: stream ``lidar`` (scans) and ``odometry`` (TUM)."""

    Params = CarmenParams

    def write(self, source: Path, out: Path, params: CarmenParams) -> Session:
        """The session ``out`` from the log ``source``; the log is copied under ``raw/``."""
        log = read_carmen(source, params.laser, params.max_range)
        if not log.t:
            where = f" ({log.malformed} malformed line(s), first at line {log.first_malformed})" if log.malformed else ""
            raise H4loError(f"{source}: no {params.laser} scans found{where}; expected CARMEN log lines")
        notes = f"CARMEN log {source.name}: {len(log.t)} {params.laser} scans"
        if log.malformed:
            notes += f"; skipped {log.malformed} malformed line(s) (first at line {log.first_malformed})"
        if log.dropped_time:
            notes += f"; {log.dropped_time} scans with non-increasing timestamps dropped"
        if log.dropped_odom:
            notes += f"; {log.dropped_odom} odometry poses that are not finite left out"
        session = Session.create(out, source.stem, notes=notes, clock="epoch",
                                 devices=[{"id": "laser", "type": "lidar", "model": f"CARMEN {params.laser}"}])
        raw = [session.keep_raw(source)]
        counts = np.array([len(r) for r in log.ranges])
        scans = Scans(t=np.array(log.t), offsets=np.concatenate([[0], np.cumsum(counts)]),
                      angle=np.concatenate(log.angles), range=np.concatenate(log.ranges),
                      quality=np.zeros(int(counts.sum()), np.uint8))
        session.write_scans("lidar", scans, device="laser", rate_hz=nominal_rate(scans.t), clock="session", raw=raw, decoder="carmen")
        if len(log.odom) >= 2:
            odom = np.array(log.odom, float)
            session.write_trajectory("odometry", Trajectory(np.array(log.odom_t), odom),
                                     device="laser", clock="session", raw=raw, decoder="carmen")
        return session

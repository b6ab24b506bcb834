"""Sessions on disk: the manifest, stream access and derived stage outputs (format v1).

A session is a folder::

    session.toml        manifest (format version, devices, floors, streams, clocks, access points)
    raw/                what the devices sent, append-only, never modified here
    streams/            decoded streams on the session clock
    derived/<stage>/    a stage's outputs and its provenance.json
"""

from __future__ import annotations

import io
import json
import os
import shutil
import tempfile
import tomllib
import zipfile
from contextlib import AbstractContextManager
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Mapping

import numpy as np
import tomli_w

from h4lo.errors import H4loError
from h4lo.files import atomic_write, folder_lock, fsync_dir, write_new
from h4lo.geometry import Trajectory, format_tum, read_tum
from h4lo.manifest import FORMAT_VERSION, STREAM_KINDS, inside_path, validate_manifest
from h4lo.jsonfiles import json_default
from h4lo.tables import Table, format_csv_table, read_csv_table

if TYPE_CHECKING:
    from h4lo.stage import StageResult

MANIFEST = "session.toml"
FOLDERS = ("raw", "streams", "derived")
STRING_COLUMNS = ("ap", "tag", "type", "stream", "kind", "detail", "rx", "action")


@dataclass
class Scans:
    """LiDAR revolutions in flat storage: scan i owns points ``offsets[i]:offsets[i+1]``.

    Angles are radians counter-clockwise in the sensor frame (x forward); ranges are metres with
    0 meaning no return; ``point_dt`` is when each point was measured, in seconds after ``t[i]``.
    """

    t: np.ndarray
    offsets: np.ndarray
    angle: np.ndarray
    range: np.ndarray
    quality: np.ndarray
    point_dt: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=np.float64)
        self.offsets = np.asarray(self.offsets, dtype=np.int64)
        self.angle = np.asarray(self.angle, dtype=np.float32)
        self.range = np.asarray(self.range, dtype=np.float32)
        self.quality = np.asarray(self.quality, dtype=np.uint8)
        if self.point_dt is not None:
            self.point_dt = np.asarray(self.point_dt, dtype=np.float32)

    def __len__(self) -> int:
        return len(self.t)

    def scan(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Angles and ranges of scan ``i``."""
        lo, hi = self.offsets[i], self.offsets[i + 1]
        return self.angle[lo:hi], self.range[lo:hi]

    def points(self, i: int, max_range: float = np.inf) -> np.ndarray:
        """Valid returns of scan ``i`` as (K, 2) points in the sensor frame."""
        angle, rng = self.scan(i)
        keep = (rng > 0) & (rng <= max_range) & np.isfinite(rng)
        a, r = angle[keep].astype(float), rng[keep].astype(float)
        return np.column_stack([r * np.cos(a), r * np.sin(a)])

    def problems(self) -> list[str]:
        """Structural problems of the arrays, one line each (empty when consistent)."""
        out = []
        m = len(self.angle)
        if len(self.offsets) != len(self.t) + 1:
            out.append(f"offsets has {len(self.offsets)} entries, expected {len(self.t) + 1}")
        elif len(self.offsets) and (self.offsets[0] != 0 or self.offsets[-1] != m):
            out.append(f"offsets must run from 0 to the point count {m}")
        elif np.any(np.diff(self.offsets) < 0):
            out.append("offsets decrease")
        for name in ("range", "quality") + (("point_dt",) if self.point_dt is not None else ()):
            if len(getattr(self, name)) != m:
                out.append(f"{name} has {len(getattr(self, name))} points, expected {m}")
        if not np.all(np.isfinite(self.t)):
            out.append(f"scan times are not finite (first at scan {int(np.argmax(~np.isfinite(self.t)))})")
        elif len(self.t) > 1 and np.any(np.diff(self.t) < 0):
            out.append(f"scan times not sorted (first at scan {int(np.argmax(np.diff(self.t) < 0)) + 1})")
        for name, label, fix in (("range", "ranges", " (use 0 for no return)"), ("angle", "angles", ""),
                                 ("point_dt", "point_dt values", "")):
            values = getattr(self, name)
            if values is not None and len(values) == m and not np.all(np.isfinite(values)):
                out.append(f"{label} contain NaN or inf (first at point {int(np.argmax(~np.isfinite(values)))}){fix}")
        return out


def nominal_rate(t: np.ndarray) -> float | None:
    """Mean rate (Hz) of sorted timestamps, or None when they span no time."""
    t = np.asarray(t, dtype=float)
    return float((len(t) - 1) / (t[-1] - t[0])) if len(t) > 1 and t[-1] > t[0] else None


class Session:
    """A session folder with its parsed manifest."""

    def __init__(self, path: Path, manifest: dict[str, Any]):
        self.path = Path(path)
        self.manifest = manifest
        self._root = self.path.resolve()

    # -- opening and creating -------------------------------------------------------------
    @classmethod
    def open(cls, path: Path | str) -> "Session":
        """Open and validate a session; H4loError when it is not one, or when a path its
        manifest names would lead out of the session folder."""
        path = Path(path)
        manifest_path = path / MANIFEST
        if not manifest_path.is_file():
            raise H4loError(f"{path}: not a session (no {MANIFEST})")
        try:
            manifest = tomllib.loads(manifest_path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise H4loError(f"{manifest_path}: malformed TOML ({exc})") from None
        except UnicodeDecodeError:
            raise H4loError(f"{manifest_path}: not UTF-8 text") from None
        validate_manifest(manifest, str(manifest_path))
        session = cls(path, manifest)
        for rel in (MANIFEST, *FOLDERS):
            session.resolve(rel)
        for name, entry in session.streams().items():
            for rel in (entry["file"], *entry.get("raw", [])):
                session.resolve(rel, f"{manifest_path}: [streams.{name}]")
        return session

    @classmethod
    def create(
        cls,
        path: Path | str,
        name: str,
        *,
        devices: Iterable[Mapping[str, Any]] = (),
        floors: Iterable[Mapping[str, Any]] | None = None,
        notes: str = "",
        clock: str = "monotonic",
    ) -> "Session":
        """Create an empty session; refuses a folder that exists and is not empty."""
        path = Path(path)
        refuse_existing(path)
        for sub in FOLDERS:
            (path / sub).mkdir(parents=True, exist_ok=True)
        manifest: dict[str, Any] = {
            "format_version": FORMAT_VERSION,
            "name": name,
            "created": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "notes": notes,
            "clock": {"reference": clock},
            "devices": [dict(d) for d in devices],
            "floors": [dict(f) for f in (floors or [{"index": 0, "name": "ground", "height": 0.0}])],
            "streams": {},
        }
        session = cls(path, manifest)
        session._save_manifest()
        return session

    # -- paths and the lock -----------------------------------------------------------------
    def resolve(self, rel: str, where: str | None = None) -> Path:
        """The path of ``rel`` (as a manifest names it) inside the session folder.

        H4loError (naming ``where``) when ``rel`` is absolute, has a ``..`` part, or leads through
        a symlink out of the session folder: every reader and writer of a session path uses this."""
        path = self.path / inside_path(rel, where or str(self.path))
        if not path.resolve().is_relative_to(self._root):
            raise H4loError(f"{path}: a symlink out of the session folder; refusing to read or write through it")
        return path

    def locked(self) -> AbstractContextManager[None]:
        """Hold the session's lock for a command that writes it: another process holding it makes
        this raise H4loError ("session busy"). Re-entrant within a process."""
        return folder_lock(self.path, "session")

    def leftovers(self) -> list[Path]:
        """Temporary files and folders of writes killed before their rename (``.<name>.*``)."""
        derived = self.path / "derived"
        found = [*self.path.glob(f".{MANIFEST}.*.tmp"), *(self.path / "streams").glob(".*.tmp"),
                 *(p for p in derived.glob(".*.*") if p.is_dir() or p.is_symlink()), *derived.glob("*/.*.tmp")]
        return sorted(p for p in found if p.parent.resolve().is_relative_to(self._root))

    def clear_leftovers(self) -> list[Path]:
        """Remove every leftover (see :meth:`leftovers`); returns what was removed."""
        with self.locked():
            removed = self.leftovers()
            for path in removed:
                if path.is_dir() and not path.is_symlink():
                    shutil.rmtree(path)
                else:
                    path.unlink()
        return removed

    def _save_manifest(self) -> None:
        atomic_write(self.resolve(MANIFEST), tomli_w.dumps(_toml_clean(self.manifest)))

    def update_manifest(self, **changes: Any) -> None:
        """Set top-level manifest entries and save atomically (write, then rename)."""
        with self.locked():
            manifest = {**self.manifest, **changes}
            validate_manifest(manifest, str(self.path / MANIFEST))
            self.manifest = manifest
            self._save_manifest()

    # -- streams --------------------------------------------------------------------------
    def streams(self) -> dict[str, dict[str, Any]]:
        """Manifest entries of the streams, by name."""
        return self.manifest.get("streams", {})

    def has_stream(self, name: str) -> bool:
        """Whether the manifest lists stream ``name``."""
        return name in self.streams()

    def stream_path(self, name: str) -> Path:
        """Path of the stream's file; H4loError when the manifest has no such stream."""
        entry = self.streams().get(name)
        if entry is None:
            raise H4loError(
                f"{self.path}: no stream {name!r} (has: {', '.join(self.streams()) or 'none'})"
            )
        return self.resolve(entry["file"], f"{self.path / MANIFEST}: [streams.{name}]")

    def _checked_path(self, name: str, kind: str) -> Path:
        path = self.stream_path(name)
        entry = self.streams()[name]
        if entry["kind"] != kind:
            raise H4loError(f"{self.path}: stream {name!r} is of kind {entry['kind']}, not {kind}")
        if not path.is_file():
            raise H4loError(f"{path}: stream file {name!r} listed in the manifest is missing")
        return path

    def read_table(self, name: str) -> Table:
        """Read a table stream (columns by name; text columns stay strings; finite times)."""
        path = self._checked_path(name, "table")
        return read_csv_table(path, required=("t",), strings=STRING_COLUMNS, sorted_by="t", finite=("t",))

    def read_scans(self, name: str = "lidar") -> Scans:
        """Read a scans stream; H4loError when the file is damaged or inconsistent."""
        path = self._checked_path(name, "scans")
        try:
            with np.load(path) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise H4loError(f"{path}: damaged scans file ({exc})") from None
        missing = [k for k in ("t", "offsets", "angle", "range", "quality") if k not in arrays]
        if missing:
            raise H4loError(f"{path}: missing array(s) {', '.join(missing)}")
        try:
            scans = Scans(**{k: arrays.get(k) for k in ("t", "offsets", "angle", "range", "quality", "point_dt")})
        except (TypeError, ValueError) as exc:
            raise H4loError(f"{path}: arrays of the wrong type ({exc})") from None
        problems = scans.problems()
        if problems:
            raise H4loError(f"{path}: {problems[0]}")
        return scans

    def read_trajectory(self, name: str) -> Trajectory:
        """Read a trajectory stream (TUM)."""
        return read_tum(self._checked_path(name, "trajectory"))

    def _add_stream(self, name: str, kind: str, data: bytes | str, overwrite: bool, entry: dict) -> None:
        with self.locked():
            if self.has_stream(name) and not overwrite:
                raise H4loError(f"{self.path}: stream {name!r} exists; refusing to overwrite it")
            rel = entry.pop("file", f"streams/{name}{STREAM_KINDS[kind]}")
            atomic_write(self.resolve(rel, f"stream {name!r}"), data)
            streams = dict(self.streams())
            streams[name] = {"kind": kind, "file": rel, **{k: v for k, v in entry.items() if v is not None}}
            self.update_manifest(streams=streams)

    def write_table(self, name: str, columns: Mapping[str, np.ndarray], overwrite: bool = False, **entry: Any) -> None:
        """Write a table stream and list it in the manifest (entry: device, rate_hz, clock, ...)."""
        if "t" not in columns:
            raise ValueError("a table stream needs a 't' column")
        self._add_stream(name, "table", format_csv_table(columns), overwrite, entry)

    def write_scans(self, name: str, scans: Scans, overwrite: bool = False, **entry: Any) -> None:
        """Write a scans stream (.npz) and list it in the manifest."""
        problems = scans.problems()
        if problems:
            raise ValueError(f"scans for {name!r}: {problems[0]}")
        buffer = io.BytesIO()
        arrays = {k: getattr(scans, k) for k in ("t", "offsets", "angle", "range", "quality")}
        if scans.point_dt is not None:
            arrays["point_dt"] = scans.point_dt
        np.savez_compressed(buffer, **arrays)
        self._add_stream(name, "scans", buffer.getvalue(), overwrite, entry)

    def write_trajectory(self, name: str, traj: Trajectory, overwrite: bool = False, **entry: Any) -> None:
        """Write a trajectory stream (TUM) and list it in the manifest."""
        self._add_stream(name, "trajectory", format_tum(traj), overwrite, entry)

    def keep_raw(self, source: Path) -> str:
        """Copy an original file or folder under raw/ (never over anything there); return its
        session-relative path for a stream's ``raw`` entry."""
        source = Path(source)
        with self.locked():
            target = self.resolve(f"raw/{source.name}", f"{source}")
            if target.exists() or target.is_symlink():
                raise H4loError(f"{target}: already in raw/; refusing to overwrite recorded data")
            target.parent.mkdir(parents=True, exist_ok=True)
            if source.is_dir():
                shutil.copytree(source, target)
            else:
                shutil.copyfile(source, target)
        return f"raw/{source.name}"

    # -- derived stage outputs --------------------------------------------------------------
    def derived_dir(self, stage: str) -> Path:
        """Folder of a stage's outputs."""
        if not stage or "/" in stage or stage.startswith("."):
            raise H4loError(f"{self.path}: {stage!r} is not a stage name")
        return self.resolve(f"derived/{stage}")

    def has_derived(self, stage: str) -> bool:
        """Whether the stage has complete outputs (its provenance.json exists)."""
        return (self.derived_dir(stage) / "provenance.json").is_file()

    def read_provenance(self, stage: str) -> dict[str, Any]:
        """The stage's provenance record; H4loError when missing or corrupt."""
        return read_stage_provenance(self.derived_dir(stage), stage)

    def write_derived(self, stage: str, result: "StageResult", provenance: Mapping[str, Any]) -> Path:
        """Replace the stage's folder with ``result.files`` plus provenance.json, atomically, holding
        the session's lock (see :func:`write_stage_dir`)."""
        with self.locked():
            return write_stage_dir(self.derived_dir(stage), stage, result, provenance)

    def poses(self) -> Trajectory:
        """The poses stage's trajectory (derived/poses/trajectory.tum)."""
        path = self.derived_dir("poses") / "trajectory.tum"
        if not path.is_file():
            raise H4loError(f"{self.path}: no poses yet (run 'h4lo poses {self.path}')")
        return read_tum(path)

    # -- building knowledge ---------------------------------------------------------------
    def floors(self) -> list[dict[str, Any]]:
        """Floors with index, name and height (m)."""
        return self.manifest.get("floors") or [{"index": 0, "name": "ground", "height": 0.0}]

    def floor_of(self, z: np.ndarray) -> np.ndarray:
        """Floor index of each height: the floor whose height is nearest."""
        floors = self.floors()
        heights = np.array([f.get("height", 0.0) for f in floors], dtype=float)
        indices = np.array([f.get("index", i) for i, f in enumerate(floors)], dtype=int)
        z = np.atleast_1d(np.asarray(z, dtype=float))
        return indices[np.argmin(np.abs(z[:, None] - heights[None, :]), axis=1)]

    def rooms(self) -> list[dict[str, Any]]:
        """Named rooms (``name``, ``floor``, ``polygon`` in building-frame metres); may be empty."""
        return self.manifest.get("rooms", [])

    def access_points(self) -> dict[str, dict[str, Any]]:
        """Known access point positions by id (may be empty)."""
        return self.manifest.get("access_points", {})


def refuse_existing(path: Path) -> None:
    """H4loError when ``path`` exists and is not an empty folder (a new session goes there)."""
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise H4loError(f"{path}: already exists and is not empty; refusing to overwrite it")


def read_stage_provenance(folder: Path, stage: str) -> dict[str, Any]:
    """``provenance.json`` of a stage's folder; H4loError when missing or corrupt."""
    path = Path(folder) / "provenance.json"
    try:
        record = json.loads(path.read_text())
    except FileNotFoundError:
        raise H4loError(f"{path}: stage {stage!r} has not been run") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise H4loError(f"{path}: corrupt provenance ({exc})") from None
    if not isinstance(record, dict):
        raise H4loError(f"{path}: corrupt provenance (expected a JSON object)")
    return record


def write_stage_dir(final: Path, stage: str, result: "StageResult", provenance: Mapping[str, Any]) -> Path:
    """Replace the folder ``final`` with ``result.files`` plus provenance.json, atomically (a
    session's ``derived/<stage>/``, or a model folder); the caller holds the folder's lock.

    Every file is created exclusively (``O_EXCL``) in a fresh temporary folder beside ``final`` and
    fsynced with its folders, then the folder is renamed into place. What a killed earlier write of
    the same folder left beside it (``.<name>.XXXX/``) is removed first; a file name that would
    leave the folder (absolute, ``..``) is refused."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    for leftover in final.parent.glob(f".{final.name}.*"):
        if leftover.is_dir() and not leftover.is_symlink():
            shutil.rmtree(leftover)
    tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}."))
    old = None
    try:
        record = {**provenance, "stage": stage, "files": sorted(result.files), "summary": result.summary}
        files = {**result.files, "provenance.json": json.dumps(record, indent=2, default=json_default) + "\n"}
        folders = {tmp}
        for rel, content in files.items():
            target = tmp / inside_path(rel, f"{final}: output of stage {stage!r}")
            for parent in reversed(target.relative_to(tmp).parents[:-1]):
                (tmp / parent).mkdir(exist_ok=True)
                folders.add(tmp / parent)
            write_new(target, content)
        for folder in sorted(folders, key=lambda p: -len(p.parts)):
            fsync_dir(folder)
        if final.exists():
            old = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.old."))
            os.replace(final, old)
        os.replace(tmp, final)
        fsync_dir(final.parent)
    except BaseException:
        if old is not None and not final.exists():
            os.replace(old, final)
            old = None
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    return final


def _toml_clean(value: Any) -> Any:
    """Drop None values and convert numpy scalars so tomli_w can write the manifest."""
    if isinstance(value, dict):
        return {str(k): _toml_clean(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_toml_clean(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value

"""Validation of a session on disk: every problem on one line."""

from __future__ import annotations

from pathlib import Path

from h4lo.errors import H4loError
from h4lo.frame import stale_frame
from h4lo.geometry import read_tum
from h4lo.session import Session

REPORT_FOLDER = "report"  # derived/report/ holds the HTML report, not a stage's outputs


def _truncation(path: Path) -> str | None:
    """A problem line when a text stream's last line was cut off (a writer killed mid-line)."""
    size = path.stat().st_size
    if size == 0:
        return f"{path}: empty file"
    with path.open("rb") as handle:
        handle.seek(-1, 2)
        if handle.read(1) != b"\n":
            return f"{path}: truncated (last line has no end); readers stop before it"
    return None


def stream_problems(session: Session, name: str, entry: dict) -> list[str]:
    """Problems of one stream: missing file, truncation, unsorted time, malformed rows."""
    path = session.stream_path(name)
    problems = [f"{session.resolve(raw)}: raw file of stream {name!r} is missing"
                for raw in entry.get("raw", []) if not session.resolve(raw).is_file()]
    if not path.is_file():
        return problems + [f"{path}: stream {name!r} is missing"]
    if entry["kind"] in ("table", "trajectory"):
        cut = _truncation(path)
        if cut:
            problems.append(cut)
    try:
        if entry["kind"] == "table":
            session.read_table(name)
        elif entry["kind"] == "scans":
            session.read_scans(name)
        else:
            session.read_trajectory(name)
    except H4loError as exc:
        problems.append(str(exc))
    return problems


def derived_problems(session: Session) -> list[str]:
    """Problems of derived stage folders: unreadable provenance, files it lists that are gone or
    unreadable (trajectories are read), and leftovers of interrupted writes."""
    problems = []
    derived = session.path / "derived"
    folders = sorted(p for p in derived.iterdir() if p.is_dir() and not p.name.startswith(".")) if derived.is_dir() else []
    for folder in folders:
        if folder.name == REPORT_FOLDER:
            continue
        if not (folder / "provenance.json").is_file():
            problems.append(f"{folder}: no provenance.json (an interrupted stage run?)")
            continue
        try:
            record = session.read_provenance(folder.name)
        except H4loError as exc:
            problems.append(str(exc))
            continue
        files = record.get("files", [])
        for rel in files if isinstance(files, list) else []:
            try:
                path = session.resolve(f"derived/{folder.name}/{rel}", str(folder / "provenance.json"))
                if not path.is_file():
                    problems.append(f"{path}: listed in provenance but missing")
                elif path.suffix == ".tum":
                    read_tum(path)
            except H4loError as exc:
                problems.append(str(exc))
    problems += [f"{path}: left behind by an interrupted write ({_size(path)}); the stage's next run or "
                 f"'h4lo check --repair' removes it" for path in session.leftovers()]
    return problems


def _size(path: Path) -> str:
    files = [path] if not path.is_dir() else [p for p in path.rglob("*") if p.is_file() and not p.is_symlink()]
    total = sum(p.lstat().st_size for p in files)
    return f"{total / 1e6:.1f} MB" if total >= 1e5 else f"{total} bytes"


def recording_faults(session: Session) -> list[str]:
    """The faults that left a recorded stream without data (``no_answer`` in ``streams/drops.csv``)."""
    if not session.has_stream("drops") or not session.stream_path("drops").is_file():
        return []
    try:
        drops = session.read_table("drops")
    except H4loError:
        return []  # reported with the stream's problems
    return [f"{session.path}: {stream} on {detail}; no data was recorded from it"
            for stream, kind, detail in zip(drops.get("stream", []), drops.get("kind", []), drops.get("detail", []))
            if kind == "no_answer"]


def check_session(path: Path) -> list[str]:
    """Every problem of the session at ``path``, one line each (empty when it is sound)."""
    try:
        session = Session.open(path)
    except H4loError as exc:
        return [str(exc)]
    problems = []
    for name, entry in session.streams().items():
        problems += stream_problems(session, name, entry)
    return problems + recording_faults(session) + derived_problems(session) + stale_outputs(session)


def stale_outputs(session: Session) -> list[str]:
    """What no longer fits the stage outputs now in the session, one line each (a ``[frame]``
    found on other poses than derived/poses/ holds). The pipeline reports what a stage run made
    stale."""
    return [why for why in (stale_frame(session),) if why]

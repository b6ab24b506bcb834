"""The workspace: a folder of sessions (folders with ``session.toml``) and models (folders with
``model.json``), with what the workbench's front page shows of each."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from h4lo.errors import H4loError
from h4lo.session import MANIFEST, Session

MAX_DEPTH = 4                 # how deep below the workspace sessions and models are looked for
SKIP = {"raw", "streams", "derived", "plans", "node_modules", "__pycache__"}


def find_targets(root: Path) -> tuple[list[str], list[str]]:
    """Session and model folders below ``root`` as workspace-relative POSIX paths, sorted."""
    root = root.resolve()
    sessions, models = [], []

    def walk(folder: Path, depth: int) -> None:
        try:
            children = sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))
        except OSError:
            return
        for child in children:
            if child.is_symlink() and not child.resolve().is_relative_to(root):
                continue  # never leave the workspace through a link
            rel = child.relative_to(root).as_posix()
            if (child / MANIFEST).is_file():
                sessions.append(rel)
            elif (child / "model.json").is_file():
                models.append(rel)
            elif depth < MAX_DEPTH and child.name not in SKIP:
                walk(child, depth + 1)

    if (root / MANIFEST).is_file():
        sessions.append(".")
    else:
        walk(root, 1)
    return sessions, models


def session_row(root: Path, rel: str, config: dict, config_path: Path | None) -> dict[str, Any]:
    """One session for the front page: name, floors, frame, check problems and stage status."""
    from h4lo.check import check_session
    from h4lo.pipeline import run_pipeline
    from h4lo.stage import no_progress

    path = root / rel
    row: dict[str, Any] = {"id": rel, "name": path.name}
    try:
        session = Session.open(path)
    except H4loError as exc:
        return {**row, "problems": [str(exc)], "stages": []}
    m = session.manifest
    row.update(name=m.get("name", path.name), created=m.get("created", ""),
               floors=[{"index": f.get("index"), "name": f.get("name"), "plan": bool(f.get("plan") or f.get("geojson"))}
                       for f in session.floors()],
               frame=(m.get("frame") or {}).get("reference"), streams=sorted(session.streams()),
               problems=check_session(path))
    try:
        outcomes = run_pipeline(session, {}, {}, config, config_path, lambda s: no_progress, dry_run=True)
        row["stages"] = [{"stage": o.stage, "plugin": o.plugin, "status": _status(o.status), "detail": o.detail}
                         for o in outcomes]
    except H4loError as exc:
        row["stages"], row["problems"] = [], row["problems"] + [str(exc)]
    return row


def _status(status: str) -> str:
    return {"cached": "up to date", "kept": "imported", "would run": "out of date"}.get(status, status)


def model_row(root: Path, rel: str) -> dict[str, Any]:
    """One model for the front page: plugin, sessions trained on and the summary figures."""
    from h4lo.jsonfiles import read_json

    path = root / rel
    row: dict[str, Any] = {"id": rel, "name": path.name}
    try:
        prov = read_json(path / "provenance.json")
    except H4loError as exc:
        return {**row, "problems": [str(exc)]}
    summary = prov.get("summary", {})
    row.update(plugin=prov.get("plugin"), states_plugin=prov.get("states_plugin"),
               sessions=prov.get("sessions", []),
               figures={k: summary[k] for k in ("states", "aps", "observations") if k in summary})
    return row

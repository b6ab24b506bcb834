"""Command ``h4lo export FORMAT MODEL_OR_SESSION --out PATH``."""
from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from h4lo.errors import H4loError

FORMATS = ("uji", "ipin", "find3", "anyplace", "geojson")


def _rooms_and_floors(source: Path, session) -> tuple[list[dict], list[dict], list[Path]]:
    """Rooms, floors and folders of the session (or, for a model, of all its training sessions
    still on disk)."""
    from h4lo.session import Session

    if session is not None:
        sessions = [session]
    else:
        meta = json.loads((source / "model.json").read_text())
        sessions = [Session.open(p) for p in meta.get("sessions_paths", []) if (Path(p) / "session.toml").is_file()]
    rooms = {(r["floor"], r["name"], str(r["polygon"])): r for s in sessions for r in s.rooms()}
    floors = {int(f.get("index", i)): f for s in sessions for i, f in enumerate(s.floors())}
    return list(rooms.values()), [floors[k] for k in sorted(floors)], [s.path for s in sessions]


def _states(source: Path) -> list[dict]:
    path = source / "states.json" if (source / "model.json").is_file() else source / "derived" / "states" / "states.json"
    if not path.is_file():
        raise H4loError(f"{path}: no states to export (label the session or train a model first)")
    try:
        return json.loads(path.read_text())["states"]
    except (ValueError, KeyError) as e:
        raise H4loError(f"{path}: expected a states.json with a 'states' list ({e})") from None


def _ipin(source: Path, session, fp) -> str:
    """A session's RSS rows as an IPIN logfile, with its checkpoints (else the fingerprints'
    positions) as POSI lines."""
    from h4lo.evaluate.checkpoints import read_checkpoints
    from h4lo.export.ipin import write_ipin
    from h4lo.rss import read_rss

    if session is None:
        raise H4loError(f"{source}: a model has no log to write; the ipin format takes a session")
    cp = session.path / "checkpoints.csv"
    if cp.is_file():
        positions = read_checkpoints(cp)
    else:
        ok = np.isfinite(fp.xy).all(axis=1)
        positions = {"t": fp.t[ok], "x": fp.xy[ok, 0], "y": fp.xy[ok, 1], "floor": fp.floor[ok]}
    return write_ipin(read_rss(session)[0], positions)


@click.command("export")
@click.argument("fmt", metavar="FORMAT", type=click.Choice(FORMATS))
@click.argument("source", type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(path_type=Path), required=True,
              help="File to write (a folder for geojson: one floor-<k>.geojson per floor).")
@click.option("--family", default="h4lo", show_default=True, help="FIND3 family name.")
def export(fmt: str, source: Path, out: Path, family: str) -> None:
    """Write SOURCE (a session or a model folder) in an exchange FORMAT: uji (UJIIndoorLoc CSV),
    ipin (IPIN logfile), find3 (FIND3 learning JSON lines), anyplace (Anyplace radio map),
    geojson (levels, rooms and states per floor)."""
    from h4lo.export.survey import fingerprints_of

    if not source.exists():
        raise H4loError(f"{source}: no such session or model folder")
    if fmt == "geojson":
        from h4lo.export.geojson import floor_collections, plan_outlines
        from h4lo.session import Session

        session = Session.open(source) if (source / "session.toml").is_file() else None
        rooms, floors, folders = _rooms_and_floors(source, session)
        outlines = {k: v for folder in folders for k, v in plan_outlines(folder, floors).items()}
        cols = floor_collections(_states(source), rooms, floors, outlines)
        out.mkdir(parents=True, exist_ok=True)
        for f, doc in cols.items():
            (out / f"floor-{f}.geojson").write_text(json.dumps(doc))
        click.echo(f"wrote {len(cols)} floor(s) to {out}")
        return
    fp, session = fingerprints_of(source)
    rooms, _, _ = _rooms_and_floors(source, session)
    if fmt == "uji":
        from h4lo.export.uji import write_uji
        text = write_uji(fp, rooms)
    elif fmt == "ipin":
        text = _ipin(source, session, fp)
    elif fmt == "find3":
        from h4lo.export.find3 import write_find3
        text = write_find3(fp, family, rooms)
    else:
        from h4lo.export.anyplace import write_anyplace
        text = write_anyplace(fp)
    if out.exists() and out.is_dir():
        raise H4loError(f"{out}: is a folder; give a file path for {fmt}")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    click.echo(f"wrote {len(fp.t)} fingerprint(s) over {len(fp.aps)} access point(s) to {out}")

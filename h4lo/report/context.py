"""What a section sees: the session (or model dir), its artefacts, and figure embedding."""

from __future__ import annotations

import base64
import io
import itertools
from pathlib import Path
from typing import Any, Callable, TypeVar

import numpy as np

from h4lo.errors import H4loError
from h4lo.evaluate.checkpoints import CHECKPOINTS, read_checkpoints
from h4lo.frame import frame_pose
from h4lo.geometry import Trajectory, compose, read_tum, transform_points
from h4lo import jsonfiles, mapfiles
from h4lo.plans import FloorPlan, read_floor_plan
from h4lo.report import artefacts
from h4lo.report.section import MissingArtefact
from h4lo.session import MANIFEST, STRING_COLUMNS, Session
from h4lo.states.files import States, read_states
from h4lo.tables import Table, read_csv_table

T = TypeVar("T")
MODEL_STAGES = ("poses", "states", "fingerprints")  # whose files a model dir holds directly


def is_localisation_dir(folder: Path) -> bool:
    """Whether ``folder`` is a session's ``derived/localisation[-NAME]/`` with its provenance."""
    folder = Path(folder)
    return (folder.name.split("-", 1)[0] == "localisation" and folder.parent.name == "derived"
            and (folder / "provenance.json").is_file() and (folder.parent.parent / MANIFEST).is_file())


class ReportContext:
    """Artefact access for report sections.

    Everything is in the building frame: the poses, pose graph, landmarks and occupancy maps
    (written in the session's own frame) are placed by ``[frame]``, so they lie under the states,
    labels, estimates, plans and access points (identity when the session is not registered).

    Loaders raise ``MissingArtefact`` when a file is absent (the report shows "missing: ...") and
    ``H4loError`` when it is corrupt (the report names it). Results are cached, so sections can
    ask for the same artefact freely.
    """

    def __init__(self, target: Path):
        self.target = Path(target)
        if not self.target.is_dir():
            raise H4loError(f"{self.target}: not a folder (expected a session or a model dir)")
        if (self.target / MANIFEST).is_file():
            self.kind = "session"
            self.session: Session | None = Session.open(self.target)
            self.manifest: dict[str, Any] = self.session.manifest
        elif any(self.target.glob("model.*")) or (self.target / "radio_map.csv").is_file():
            self.kind = "model"
            self.session = None
            building = self.target / "building.json"  # floors, frame and access points of its sessions
            self.manifest = jsonfiles.read_json(building) if building.is_file() else {}
        elif is_localisation_dir(self.target):
            self.kind = "localisation"  # one model's results on a session: SESSION/derived/localisation-NAME
            self.session = Session.open(self.target.parent.parent)
            self.manifest = self.session.manifest
        else:
            raise H4loError(
                f"{self.target}: neither a session ({MANIFEST}), a model dir (model.json) nor a "
                f"session's derived/localisation[-NAME]/"
            )
        self.frame = frame_pose(self.manifest)  # session frame -> building frame, (x, y, yaw)
        self.params: Any = None  # the current section's Params, set by the report builder
        self.problems: list[str] = []  # corrupt optional inputs met by the current section
        self._cache: dict[str, Any] = {}
        self._ids = itertools.count()

    # -- where things are ---------------------------------------------------------------
    @property
    def name(self) -> str:
        """The session's name (or the model dir's folder name); a localisation's output adds its name."""
        if self.kind == "localisation":
            return f"{self.manifest.get('name') or self.target.parent.parent.name} ({self.target.name})"
        return str(self.manifest.get("name") or self.target.name)

    def path(self, rel: str) -> Path:
        """Where artefact ``rel`` (e.g. ``derived/states/states.json``) lives for this target.

        In a model dir the derived files sit directly in the folder. A localisation's folder holds
        its estimates and the states they refer to (the model's); the streams and poses are its
        session's, and the session's own states and fingerprints are not this experiment's.
        """
        direct = self.target / rel
        parts = rel.split("/", 2)
        if self.kind == "model" and parts[0] == "derived" and parts[1] in MODEL_STAGES:
            return direct if direct.exists() else self.target / parts[2]
        if self.kind == "localisation":
            if rel.startswith("derived/localisation/"):
                return self.target / parts[2]
            if rel == "derived/states/states.json":
                return self.target / "states.json"
            if rel.startswith(("derived/states/", "derived/fingerprints/")):
                return direct  # absent: not this experiment's
            return self.target.parent.parent / rel
        return direct

    def has(self, rel: str) -> bool:
        """Whether artefact ``rel`` exists."""
        return self.path(rel).is_file()

    def need(self, *rels: str) -> list[Path]:
        """Paths of the artefacts, raising ``MissingArtefact`` naming every absent one."""
        absent = [r for r in rels if not self.has(r)]
        if absent:
            raise MissingArtefact(*absent)
        return [self.path(r) for r in rels]

    def optional(self, loader: Callable[..., T], *args: Any) -> T | None:
        """``loader(*args)``, or None when its input is missing or corrupt.

        A corrupt input's message is kept in ``problems``; the report prints it under the section.
        """
        try:
            return loader(*args)
        except MissingArtefact:
            return None
        except H4loError as exc:
            if str(exc) not in self.problems:
                self.problems.append(str(exc))
            return None

    def _cached(self, key: str, make: Callable[[], T]) -> T:
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    # -- artefacts --------------------------------------------------------------------------
    def trajectory(self) -> Trajectory:
        """``derived/poses/trajectory.tum``."""
        (path,) = self.need("derived/poses/trajectory.tum")

        def load() -> Trajectory:
            traj = read_tum(path)
            return Trajectory(traj.t, compose(np.broadcast_to(self.frame, traj.poses.shape), traj.poses), traj.z)

        return self._cached("trajectory", load)

    def placed(self, xy: np.ndarray) -> np.ndarray:
        """Points ``(N, 2)`` of the session's own frame in the building frame."""
        return transform_points(self.frame, np.asarray(xy, float).reshape(-1, 2))

    def ground_truth(self) -> Trajectory:
        """The ``ground_truth`` stream."""
        return self._cached("ground_truth", lambda: self._stream_trajectory("ground_truth"))

    def _stream_trajectory(self, name: str) -> Trajectory:
        if self.session is None or not self.session.has_stream(name):
            raise MissingArtefact(f"streams/{name}.tum")
        path = self.session.stream_path(name)
        if not path.is_file():
            raise MissingArtefact(str(path.relative_to(self.target)))
        return self.session.read_trajectory(name)

    def floors(self) -> list[int]:
        """Floor indices known from the manifest and the states (at least ``[0]``)."""
        found = {int(f.get("index", i)) for i, f in enumerate(self.manifest.get("floors", []))}
        try:  # a corrupt states.json is reported by the sections that draw states
            found |= set(self.states().floor.astype(int).tolist())
        except (MissingArtefact, H4loError):
            pass
        return sorted(found) or [0]

    def floor_name(self, floor: int) -> str:
        """Human name of a floor (``floor 1`` when the manifest does not name it)."""
        for i, f in enumerate(self.manifest.get("floors", [])):
            if int(f.get("index", i)) == floor and f.get("name"):
                return f"floor {floor} ({f['name']})"
        return f"floor {floor}"

    def trajectory_floors(self, traj: Trajectory) -> np.ndarray:
        """Floor index of every pose (from its height and the manifest's floors)."""
        if self.session is None:
            return np.zeros(len(traj), dtype=int)
        return self.session.floor_of(traj.z) if len(traj) else np.zeros(0, dtype=int)

    def occupancy_map(self, floor: int = 0) -> mapfiles.OccupancyMap:
        """``derived/poses/map_floor<k>.yaml`` (``map.yaml`` for floor 0)."""
        rel = f"derived/poses/map_floor{floor}.yaml"
        if not self.has(rel) and floor == 0:
            rel = "derived/poses/map.yaml"
        (path,) = self.need(rel)
        return self._cached(rel, lambda: mapfiles.in_frame(mapfiles.read_map(path), self.frame))

    def plan(self, floor: int = 0) -> FloorPlan:
        """Floor ``floor``'s plan (image and GeoJSON lines, building frame) from the manifest."""
        if self.session is None:
            raise MissingArtefact(MANIFEST)
        session = self.session
        plan = self._cached(f"plan/{floor}", lambda: read_floor_plan(session, floor))
        if plan is None:
            raise MissingArtefact(f"a plan of floor {floor} (h4lo floor --plan)")
        return plan

    def checkpoints(self) -> Table:
        """``checkpoints.csv``: where the surveyor marked being, and when (``t x y floor``)."""
        (path,) = self.need(CHECKPOINTS)
        return self._cached(CHECKPOINTS, lambda: read_checkpoints(path))

    def graph(self) -> dict:
        """``derived/poses/graph.json`` with node columns under ``"node"``."""
        (path,) = self.need("derived/poses/graph.json")

        def load() -> dict:
            doc = jsonfiles.read_json(path, required=("nodes", "edges"))
            nodes = jsonfiles.records(path, doc, "nodes", ("id", "x", "y"))
            nodes["x"], nodes["y"] = self.placed(np.column_stack([nodes["x"], nodes["y"]])).T
            edges = jsonfiles.records(path, doc, "edges", ("from", "to"))
            kinds = np.array([str(e.get("kind", "odometry")) for e in doc["edges"]])
            return {**doc, "node": nodes, "edge": edges, "edge_kind": kinds}

        return self._cached("graph", load)

    def landmarks(self) -> dict[str, np.ndarray]:
        """``derived/poses/landmarks.json`` as columns (``type`` as strings)."""
        (path,) = self.need("derived/poses/landmarks.json")

        def load() -> dict[str, np.ndarray]:
            doc = jsonfiles.read_json(path, required=("landmarks",))
            cols = jsonfiles.records(
                path, doc, "landmarks", ("id", "x", "y", "floor", "a", "b", "alpha")
            )
            cols["x"], cols["y"] = self.placed(np.column_stack([cols["x"], cols["y"]])).T
            cols["alpha"] = cols["alpha"] + self.frame[2]
            cols["type"] = np.array([str(m.get("type", "?")) for m in doc["landmarks"]])
            cols["n_obs"] = np.array([float(m.get("n_obs", 0)) for m in doc["landmarks"]])
            return cols

        return self._cached("landmarks", load)

    def layout(self) -> np.ndarray:
        """The building's wall polygon ``streams/layout.csv`` (``x y``, building frame), (N, 2)."""
        table = self._table("streams/layout.csv", ("x", "y"))
        return np.column_stack([table["x"], table["y"]])

    def steps(self) -> Table:
        """``derived/poses/steps.csv`` (ActionSLAM)."""
        steps = dict(self._table("derived/poses/steps.csv", ("t", "x", "y", "floor")))
        steps["x"], steps["y"] = self.placed(np.column_stack([steps["x"], steps["y"]])).T
        return steps

    def states(self) -> States:
        """``derived/states/states.json``."""
        (path,) = self.need("derived/states/states.json")
        return self._cached("states", lambda: read_states(path))

    def labels(self) -> Table:
        """``derived/states/labels.csv`` (one row per RSS sample)."""
        return self._table("derived/states/labels.csv", ("t", "ap", "rssi", "x", "y", "floor", "state"))

    def radio_map(self) -> Table:
        """``derived/fingerprints/radio_map.csv`` (``state ap mean std n``)."""
        return self._table("derived/fingerprints/radio_map.csv", ("state", "ap", "mean", "std", "n"))

    def localisation(self) -> tuple[str, Table, dict | None]:
        """Estimates and evaluation: ``derived/localisation`` if present, else the fingerprint
        stage's held-out self-evaluation. Returns ``(stage, estimates, evaluation or None)``."""
        for stage in ("localisation", "fingerprints"):
            rel = f"derived/{stage}/estimates.csv"
            if self.has(rel):
                table = self._table(rel, ("t", "x", "y", "floor", "state"))
                ev = f"derived/{stage}/evaluation.json"
                evaluation = self._json(ev, ("n", "mean", "median")) if self.has(ev) else None
                return stage, table, evaluation
        raise MissingArtefact("derived/localisation/estimates.csv")

    def drops(self) -> Table:
        """``streams/drops.csv`` (every loss or fault the recorder accounted)."""
        return self._table("streams/drops.csv", ("t", "stream", "kind", "count"))

    def stream_times(self) -> dict[str, np.ndarray]:
        """Sample times of every stream listed in the manifest (drops and missing files skipped)."""
        if self.session is None:
            raise MissingArtefact("session.toml")

        def load() -> dict[str, np.ndarray]:
            out = {}
            for name, entry in self.session.streams().items():
                path = self.session.stream_path(name)
                if name == "drops" or not path.is_file():
                    continue
                if entry["kind"] == "scans":
                    out[name] = artefacts.read_scan_times(path)
                else:
                    out[name] = artefacts.read_time_column(path)
            return out

        return self._cached("stream_times", load)

    def _table(self, rel: str, required: tuple[str, ...]) -> Table:
        (path,) = self.need(rel)
        return self._cached(
            rel, lambda: read_csv_table(path, required=required, strings=STRING_COLUMNS)
        )

    def _json(self, rel: str, required: tuple[str, ...]) -> dict:
        (path,) = self.need(rel)
        return self._cached(rel, lambda: jsonfiles.read_json(path, required=required))

    # -- embedding figures -------------------------------------------------------------------
    def new_id(self, stem: str) -> str:
        """An id unique within the report (for SVG groups the page's script looks up)."""
        return f"h4lo-{next(self._ids)}-{stem}"

    @staticmethod
    def png(fig: Any, alt: str, dpi: int = 100) -> str:
        """The matplotlib figure as an ``<img>`` with a PNG data URI; a figure from ``figures.style.new_figure``."""
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=dpi)
        data = base64.b64encode(buffer.getvalue()).decode("ascii")
        return f'<img class="figure" alt="{_attr(alt)}" src="data:image/png;base64,{data}">'

    @staticmethod
    def png_bytes(data: bytes, alt: str) -> str:
        """PNG bytes rendered elsewhere (e.g. by VTK) as an ``<img>`` with a data URI."""
        if not data.startswith(b"\x89PNG"):
            raise H4loError(f"figure {alt!r}: expected PNG data")
        encoded = base64.b64encode(data).decode("ascii")
        return f'<img class="figure" alt="{_attr(alt)}" src="data:image/png;base64,{encoded}">'

    @staticmethod
    def svg(fig: Any, alt: str) -> str:
        """The matplotlib figure as inline SVG (keeps element ids for interaction)."""
        buffer = io.StringIO()
        fig.savefig(buffer, format="svg", metadata={"Date": None})  # no timestamp: a report is reproducible
        text = buffer.getvalue()
        text = text[text.index("<svg") :]
        return f'<div class="figure svg" role="img" aria-label="{_attr(alt)}">{text}</div>'


def _attr(text: str) -> str:
    return text.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;")

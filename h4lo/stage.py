"""The plugin contract: what a stage returns, how it reports progress, and one Protocol per group.

This module sits at the bottom of the package (it imports nothing of h4lo's but for type checks),
so the session layer, the pipeline and every plugin can share it. Plugin authors import from here
and from :mod:`h4lo.params`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Protocol, runtime_checkable

if TYPE_CHECKING:
    from h4lo.session import Session

API_VERSION = 1
"""The plugin API this h4lo supports; a plugin declares ``api_version = API_VERSION``."""

Progress = Callable[[int, int], None]
"""``progress(done, total)``: called as a stage's work advances."""


def no_progress(done: int, total: int) -> None:
    """A progress callback that shows nothing."""


@dataclass
class StageResult:
    """What a stage returns: files for its derived/<stage>/ folder and a small JSON summary."""

    files: dict[str, bytes | str]
    summary: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Plugin(Protocol):
    """What every plugin has: its entry-point name, the API version and its parameters class."""

    name: ClassVar[str]
    api_version: ClassVar[int]
    Params: ClassVar[type]


@runtime_checkable
class Importer(Plugin, Protocol):
    """Group ``h4lo.importers``: a foreign recording into a new session folder."""

    def import_session(self, source: Path, out: Path, params: Any) -> "Session":
        """Create the session ``out`` from ``source`` (refusing an existing non-empty ``out``)."""


@runtime_checkable
class PosesPlugin(Plugin, Protocol):
    """Group ``h4lo.poses``: one pose per scan or step, and optionally a map and a graph.

    ``needs`` names the streams the plugin reads; ``priority`` ranks it when the pipeline picks a
    plugin for a session by itself (the applicable plugin with the highest priority; 0 = only when
    asked for by name)."""

    needs: ClassVar[tuple[str, ...]]
    priority: ClassVar[int]

    def run(self, session: "Session", params: Any, progress: Progress) -> StageResult:
        """``trajectory.tum`` and any of ``map.pgm``/``map.yaml``/``graph.json``/``landmarks.json``."""


@runtime_checkable
class StatesPlugin(Plugin, Protocol):
    """Group ``h4lo.states``: location states over one or several sessions of one building."""

    def run_many(self, sessions: list["Session"], params: Any, progress: Progress) -> list[StageResult]:
        """One state set shared by ``sessions``; ``states.json`` and ``labels.csv`` per session."""


@runtime_checkable
class FingerprintsPlugin(Plugin, Protocol):
    """Group ``h4lo.fingerprints``: a model trained on labelled RSS and localisation with it."""

    def run(self, session: "Session", params: Any, progress: Progress) -> StageResult:
        """Train on this session's labels and evaluate on held-out blocks of it."""

    def train(self, sessions: list["Session"], params: Any, progress: Progress) -> StageResult:
        """A model (the files of a model folder) from several labelled sessions."""

    def localise(self, model_dir: Path, session: "Session", params: Any) -> StageResult:
        """``estimates.csv`` (and an evaluation when the session has ground truth)."""


@runtime_checkable
class ReportSection(Plugin, Protocol):
    """Group ``h4lo.report_sections``: one section of the HTML report."""

    def render(self, ctx: Any) -> Any:
        """A ``h4lo.report.Section``, or None when the section has nothing to show."""


GROUP_PROTOCOLS: dict[str, type] = {
    "importers": Importer,
    "poses": PosesPlugin,
    "states": StatesPlugin,
    "fingerprints": FingerprintsPlugin,
    "report_sections": ReportSection,
}
"""Entry-point group (without the ``h4lo.`` prefix) → the Protocol its plugins implement."""


def required_methods(group: str) -> tuple[str, ...]:
    """The methods a plugin of ``group`` must have: those its Protocol declares."""
    declared = [vars(cls) for cls in GROUP_PROTOCOLS[group].__mro__ if cls.__module__ == __name__]
    return tuple(dict.fromkeys(name for names in declared for name, value in names.items()
                               if callable(value) and not name.startswith("_")))

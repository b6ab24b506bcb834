"""The plugin contract: what a stage returns, how it reports progress, and one Protocol per group.

This module sits at the bottom of the package (it imports nothing of h4lo's but its error type),
so the session layer, the pipeline and every plugin can share it. Plugin authors import from here
and from :mod:`h4lo.params`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Iterable, Iterator, Protocol, runtime_checkable

from h4lo.errors import H4loError

if TYPE_CHECKING:
    from h4lo.session import Session

API_VERSION = 1
"""The plugin API this h4lo supports; a plugin declares ``api_version = API_VERSION``."""

Progress = Callable[[int, int], None]
"""``progress(done, total)``: called as a stage's work advances."""


def no_progress(done: int, total: int) -> None:
    """A progress callback that shows nothing."""


class PluginBase:
    """Base of the plugin base classes h4lo ships: ``api_version`` set, and the class attributes a
    subclass declares given as class keywords (``class Doors(SectionPlugin, name="doors", order=45)``);
    a keyword the class does not declare is refused."""

    api_version: ClassVar[int] = API_VERSION

    def __init_subclass__(cls, **declared: Any) -> None:
        super().__init_subclass__()
        known = {key for klass in cls.__mro__ for key in vars(klass).get("__annotations__", {})}
        unknown = sorted(set(declared) - known)
        if unknown:
            raise TypeError(f"{cls.__name__}: unknown class keyword(s) {', '.join(unknown)}; "
                            f"expected {', '.join(sorted(known))}")
        for key, value in declared.items():
            setattr(cls, key, value)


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

    def run_many(self, sessions: list["Session"], params: Any, progress: Progress) -> Iterable[StageResult]:
        """One state set shared by ``sessions``; ``states.json`` and ``labels.csv`` per session, in
        their order (a generator lets the pipeline write each as it comes: bounded memory)."""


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


def run_plugin(group: str, plugin: Any, sessions: list["Session"], params: Any,
               progress: Progress = no_progress) -> Iterator[StageResult]:
    """Run a stage plugin of ``group`` as its Protocol says: a states plugin once over all
    ``sessions`` (one result each, yielded as the plugin gives them), any other on its one session."""
    if group != "states":
        if len(sessions) != 1:
            raise H4loError(f"a {group} plugin runs on one session at a time, got {len(sessions)}")
        return iter([plugin.run(sessions[0], params, progress)])
    return _one_each(plugin, plugin.run_many(sessions, params, progress), len(sessions))


def _one_each(plugin: Any, results: Iterable[StageResult], expected: int) -> Iterator[StageResult]:
    """``results``, refusing a plugin that gives more or fewer than one per session."""
    count = 0
    for result in results:
        count += 1
        if count > expected:
            break
        yield result
    if count != expected:
        raise H4loError(f"states plugin {plugin.name!r} returned {'more than ' if count > expected else ''}"
                        f"{min(count, expected)} results for {expected} sessions")


def required_methods(group: str) -> tuple[str, ...]:
    """The methods a plugin of ``group`` must have: those its Protocol declares."""
    declared = [vars(cls) for cls in GROUP_PROTOCOLS[group].__mro__ if cls.__module__ == __name__]
    return tuple(dict.fromkeys(name for names in declared for name, value in names.items()
                               if callable(value) and not name.startswith("_")))

"""Runs stages, skipping a stage whose provenance still matches: a session's stages in order
(``h4lo run``), one states plugin over several sessions and a model trained on them
(``h4lo train``), a session localised with a model (``h4lo localise``).

A stage's cache key hashes the plugin (name, distribution version), its parameters and the key of
what it was computed from (the session's streams, the stage before it, the model), so a changed
parameter reruns that stage and those after it, and nothing else. Every run goes through
:func:`run_cached`, which writes each result with its provenance. A run reads and writes only the
folders of the sessions (and model) it is given, so different sessions can be run in parallel.
"""

from __future__ import annotations

import hashlib
import json
import time
import tomllib
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from h4lo import provenance
from h4lo.check import stale_outputs
from h4lo.errors import H4loError
from h4lo.evaluate.localisation import localisation_stage
from h4lo.files import folder_lock
from h4lo.floors.files import FLOORS, read_floors
from h4lo.frame import poses_digest
from h4lo.geometry import parse_tum
from h4lo.params import make_params, params_dict, parse_dotted_sets
from h4lo.plans import set_floor
from h4lo.plugins import list_plugins, load_plugin, plugin_info
from h4lo.session import Session, read_stage_provenance, write_stage_dir
from h4lo.stage import Progress, StageResult, no_progress, run_plugin

STAGES = ("poses", "states", "fingerprints")
SESSION_CONFIG = "h4lo.toml"  # a session's own parameters (edits made for it: rejected loops, state edits)
# manifest entries a stage reads besides the streams (in its key, so the later stages follow): the
# states are placed in the building frame and named by rooms; the poses need neither
MANIFEST_INPUTS = {"states": ("frame", "rooms")}
DEFAULT_PLUGINS = {"states": "buffer", "fingerprints": "hmm"}

ProgressFactory = Callable[[str], Progress]
MODEL_FILES = ("model.json", "model.npz")  # what a model folder's digest covers


def quiet(stage: str) -> Progress:
    """A progress factory that shows nothing."""
    return no_progress


@dataclass
class StageOutcome:
    """What happened to one stage in a run."""

    stage: str
    plugin: str | None
    status: str  # "ran", "cached", "kept" (imported outputs), "missing"
    seconds: float = 0.0
    summary: dict[str, Any] = field(default_factory=dict)
    detail: str = ""


def parse_sets(sets: tuple[str, ...] | list[str]) -> dict[str, dict[str, str]]:
    """Parse ``--set stage.param=value`` options into {stage: {param: value}}."""
    parsed = parse_dotted_sets(sets, "stage", "poses.resolution=0.05")
    unknown = [stage for stage in parsed if stage not in STAGES]
    if unknown:
        raise H4loError(f"--set {unknown[0]}.…: unknown stage {unknown[0]!r}; expected one of {', '.join(STAGES)}")
    return parsed


def load_config(path: Path | None) -> dict[str, dict[str, Any]]:
    """Read an ``h4lo.toml`` of per-stage tables (``[poses] plugin = "grid"``, parameters...)."""
    if path is None or not Path(path).is_file():
        return {}
    try:
        config = tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as exc:
        raise H4loError(f"{path}: malformed TOML ({exc})") from None
    except UnicodeDecodeError as exc:
        raise H4loError(f"{path}: not UTF-8 text (byte {exc.start}); expected a TOML configuration file") from None
    for stage, table in config.items():
        if stage not in STAGES or not isinstance(table, dict):
            raise H4loError(f"{path}: unknown table [{stage}]; expected one of {', '.join(STAGES)}")
    return config


def session_config(session: Session) -> dict[str, dict[str, Any]]:
    """The session's own ``h4lo.toml`` (``SESSION/h4lo.toml``): per-stage tables like the workspace's,
    applied after it; a table naming a ``plugin`` applies only when that plugin runs."""
    return load_config(session.path / SESSION_CONFIG)


def set_session_param(session: Session, stage: str, name: str, value: Any, plugin: str | None = None) -> None:
    """Set parameter ``name`` (dots for nested groups) of ``stage`` in the session's own h4lo.toml,
    and the stage's ``plugin`` when given; ``value`` None removes the parameter. Written atomically."""
    import tomli_w

    from h4lo.files import atomic_write

    if stage not in STAGES:
        raise H4loError(f"{stage!r}: unknown stage; expected one of {', '.join(STAGES)}")
    config = session_config(session)
    table = config.setdefault(stage, {})
    if plugin is not None:
        table["plugin"] = plugin
    *groups, leaf = name.split(".")
    for g in groups:
        table = table.setdefault(g, {})
    if value is None:
        table.pop(leaf, None)
    else:
        table[leaf] = value
    atomic_write(session.path / SESSION_CONFIG, tomli_w.dumps(config))


def _deep_merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        out[key] = _deep_merge(out[key], value) if isinstance(value, Mapping) and isinstance(out.get(key), Mapping) else value
    return out


UNREAD_MANIFEST = ("notes", "created")
"""Manifest fields no stage reads (the report shows them)."""


def first_stage_manifest(session: Session) -> dict[str, Any]:
    """The manifest the first stage may read: all of it but :data:`UNREAD_MANIFEST` and the
    entries that enter the key at a later stage (:data:`MANIFEST_INPUTS`: frame and rooms, so that
    registering a session or naming its rooms does not redo its poses)."""
    later = {k for keys in MANIFEST_INPUTS.values() for k in keys}
    return {k: v for k, v in session.manifest.items() if k not in UNREAD_MANIFEST and k not in later}


def streams_digest(session: Session) -> str:
    """The first stage's input: a hash over the manifest it may read (:func:`first_stage_manifest`:
    streams, clocks, floors, access points, the devices with the tag's lever arm, the name...) and
    the contents of every stream file and every other file under ``streams/`` (a layout polygon,
    walls)."""
    digest = hashlib.sha256()
    digest.update(json.dumps(first_stage_manifest(session), sort_keys=True, default=str).encode())
    folder = session.path / "streams"
    files = {session.path / entry["file"] for entry in session.streams().values()}
    files |= {p for p in folder.rglob("*") if not p.name.startswith(".")} if folder.is_dir() else set()
    for path in sorted(p for p in files if p.is_file()):
        digest.update(str(path.relative_to(session.path)).encode())
        with path.open("rb") as handle:
            for chunk in iter(lambda: handle.read(1 << 20), b""):
                digest.update(chunk)
    return digest.hexdigest()


def report_key(session: Session) -> str:
    """The key of what a session's report shows: its whole manifest and streams, the key of every
    other folder in ``derived/``, and the code that draws it (h4lo's version and the installed
    report sections)."""
    from h4lo import __version__

    derived = session.path / "derived"
    folders = sorted(p for p in derived.iterdir() if p.is_dir() and p.name != "report" and not p.name.startswith(".")) \
        if derived.is_dir() else []
    stages = [(p.name, _stage_identity(p)) for p in folders]
    sections = [(p.name, p.distribution, p.version) for p in list_plugins("report_sections")]
    return digest(json.dumps(session.manifest, sort_keys=True, default=str), streams_digest(session), stages,
                  sections, __version__)


def _stage_identity(folder: Path) -> str | None:
    """A derived folder's cache key (its provenance without the times, for a stage an importer
    wrote without one); None when it has no provenance."""
    record = _provenance(folder, folder.name)
    if record is None:
        return None
    return record.get("key") or digest({k: v for k, v in record.items() if k not in ("created", "seconds")})


def run_report(session: Session, out: Path | None = None, force: bool = False) -> StageOutcome:
    """The session's HTML report: into ``derived/report/`` with its provenance, skipped while what
    it shows has not changed; or to ``out`` (always drawn). Its summary has the report's path."""
    from h4lo.report.build import build_report, render_report

    started = time.perf_counter()
    if out is not None:
        path = build_report(session.path, out)
        return StageOutcome("report", "report", "written", round(time.perf_counter() - started, 3), {"path": str(path)})
    folder = session.derived_dir("report")
    key = report_key(session)
    previous = _provenance(folder, "report")
    if not force and previous is not None and previous.get("key") == key and (folder / "report.html").is_file():
        return StageOutcome("report", "report", "cached", summary=previous.get("summary", {}))
    page = render_report(session.path)
    seconds = round(time.perf_counter() - started, 3)
    summary = {"path": str(folder / "report.html"), "bytes": len(page.encode())}
    write_stage_dir(folder, "report", StageResult({"report.html": page}, summary), provenance.report(key, seconds))
    return StageOutcome("report", "report", "written", seconds, summary)


def stage_key(stage: str, plugin: str, version: str, params: Mapping[str, Any], upstream: str) -> str:
    """The cache key of a stage run."""
    payload = json.dumps([stage, plugin, version, params, upstream], sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()


def digest(*parts: Any) -> str:
    """One hash of several keys or digests (in order)."""
    return hashlib.sha256(json.dumps(parts, default=str).encode()).hexdigest()


def manifest_inputs(session: Session, stage: str) -> dict[str, Any]:
    """The manifest entries ``stage`` reads besides the streams (:data:`MANIFEST_INPUTS`)."""
    return {k: session.manifest[k] for k in MANIFEST_INPUTS.get(stage, ()) if session.manifest.get(k)}


def session_inputs(session: Session) -> str:
    """The key of what later stages read from a session: its streams, its derived poses and the
    manifest entries the states read (frame, rooms)."""
    return digest(streams_digest(session), poses_digest(session), manifest_inputs(session, "states"))


def model_digest(model_dir: Path) -> str:
    """A hash of a model folder's model files."""
    sha = hashlib.sha256()
    for name in MODEL_FILES:
        path = Path(model_dir) / name
        sha.update(path.read_bytes() if path.is_file() else b"")
    return sha.hexdigest()


def run_cached(stage: str, group: str, plugin_name: str, params: Any, upstreams: list[str], folders: list[Path],
               call: Callable[[], Iterable[StageResult]], force: bool = False,
               inputs: Mapping[str, Any] | None = None, dry_run: bool = False) -> tuple[list[StageOutcome], list[str]]:
    """Run ``call`` (one result per folder, in order) unless every folder's provenance already
    holds this run's key, and write each result with its provenance (``inputs`` added) into its
    folder as it comes, after checking it (:func:`check_outputs`): a generator's results are never
    all held at once. Each provenance's ``seconds`` is the time from the start of the run to that
    result. ``dry_run``: run nothing, the outcomes say "would run" where a run was due."""
    info = plugin_info(group, plugin_name)
    keys = [stage_key(stage, plugin_name, info.version, params_dict(params), up) for up in upstreams]
    previous = [_provenance(folder, stage) for folder in folders]
    if not force and all(p is not None and p.get("key") == k for p, k in zip(previous, keys)):
        return [StageOutcome(stage, plugin_name, "cached", summary=p.get("summary", {})) for p in previous], keys
    if dry_run:
        return [StageOutcome(stage, plugin_name, "would run", detail="not run yet" if p is None else
                             "inputs or parameters changed") for p in previous], keys
    started = time.perf_counter()
    outcomes = []
    for folder, result, key, upstream in zip(folders, call(), keys, upstreams, strict=True):
        check_outputs(stage, plugin_name, result)
        seconds = round(time.perf_counter() - started, 3)
        write_stage_dir(folder, stage, result, provenance.record(group, plugin_name, params, key=key, upstream=upstream,
                                                                 seconds=seconds, **(inputs or {})))
        outcomes.append(StageOutcome(stage, plugin_name, "ran", seconds, result.summary))
    return outcomes, keys


def check_outputs(stage: str, plugin_name: str, result: StageResult) -> None:
    """Refuse a result that 'h4lo check' would reject once written: its trajectories must read."""
    for rel, content in result.files.items():
        if rel.endswith(".tum"):
            text = content if isinstance(content, str) else content.decode("utf-8", "replace")
            parse_tum(text, f"{stage} plugin {plugin_name!r} wrote {rel}")


def _provenance(folder: Path, stage: str) -> dict[str, Any] | None:
    """The folder's provenance, or None when it has none (never run, or interrupted)."""
    return read_stage_provenance(folder, stage) if (Path(folder) / "provenance.json").is_file() else None


def choose_plugin(session: Session, stage: str, explicit: str | None, config: Mapping[str, Any]) -> str | None:
    """The plugin a stage runs: explicit choice, then h4lo.toml, then the stage's default.

    None means: keep the stage's outputs an importer wrote (``imported_by`` in their provenance);
    naming a plugin replaces them. The poses stage's default is the installed poses plugin with the
    highest ``priority`` whose ``needs`` the session's streams meet.
    """
    if explicit:
        return explicit
    configured = session_config(session).get(stage, {}).get("plugin") or config.get(stage, {}).get("plugin")
    if configured:
        return str(configured)
    if session.has_derived(stage) and "imported_by" in session.read_provenance(stage):
        return None
    if stage != "poses":
        return DEFAULT_PLUGINS[stage]
    return automatic_poses_plugin(session)


def automatic_poses_plugin(session: Session) -> str:
    """The poses plugin the session's streams suit best (see :class:`h4lo.stage.PosesPlugin`)."""
    ranked = []
    for info in list_plugins("poses"):
        try:
            plugin = load_plugin("poses", info.name)
        except H4loError:
            continue  # a broken plugin is reported by `h4lo plugins check`, and never chosen
        if plugin.priority > 0 and all(session.has_stream(s) for s in plugin.needs):
            ranked.append((plugin.priority, info.name))
    if not ranked:
        raise H4loError(f"{session.path}: no installed poses plugin applies to its streams "
                        f"({', '.join(session.streams()) or 'none'}); name one with --poses")
    return max(ranked)[1]


def resolve_params(plugin: Any, stage: str, config: Mapping[str, Any], sets: Mapping[str, Any], config_path: Path | None,
                   session: Session | None = None, plugin_name: str | None = None) -> Any:
    """Params from defaults, then the h4lo.toml table, then the session's own h4lo.toml (when its
    table names no plugin or ``plugin_name``), then --set."""
    from_config = {k: v for k, v in config.get(stage, {}).items() if k != "plugin"}
    make_params(plugin, from_config, f"{config_path} [{stage}]")
    own = session_config(session).get(stage, {}) if session is not None else {}
    if own and own.get("plugin", plugin_name) == plugin_name:
        from_config = _deep_merge(from_config, {k: v for k, v in own.items() if k != "plugin"})
        make_params(plugin, from_config, f"{session.path / SESSION_CONFIG} [{stage}]")
    return make_params(plugin, {**from_config, **sets.get(stage, {})}, f"--set {stage}")


def run_stage(session: Session, stage: str, plugin_name: str, plugin: Any, params: Any, upstream: str,
              progress: Progress, force: bool = False, dry_run: bool = False) -> tuple[StageOutcome, str]:
    """Run (or skip, when cached) one stage of a session with a loaded plugin; returns its outcome
    (with what the run made stale, e.g. a ``[frame]`` found on other poses) and its cache key.
    ``dry_run``: only tell (status "would run" when not cached)."""
    inputs = manifest_inputs(session, stage)
    if inputs:
        upstream = digest(upstream, inputs)
    with session.locked():
        before = stale_outputs(session)
        (outcome,), (key,) = run_cached(stage, stage, plugin_name, params, [upstream], [session.derived_dir(stage)],
                                        lambda: run_plugin(stage, plugin, [session], params, progress), force,
                                        dry_run=dry_run)
        if outcome.status == "ran":
            outcome.detail = "; ".join(why for why in stale_outputs(session) if why not in before)
        if stage == "poses":
            fill_floors(session)
    return outcome, key


def fill_floors(session: Session) -> None:
    """Add the floors the poses found (``derived/poses/floors.json``) that the manifest's
    ``[[floors]]`` lacks (through :func:`h4lo.plans.set_floor`, as ``h4lo floor`` does), so that
    every stage after numbers and places them alike; the floors the manifest has keep their names,
    heights and plans."""
    path = session.derived_dir("poses") / FLOORS
    if not path.is_file():
        return
    have = {int(f.get("index", i)) for i, f in enumerate(session.floors())}
    for floor in read_floors(path):
        if floor["index"] not in have:
            set_floor(session, floor["index"], name=floor["name"], height=floor["height"])


def run_pipeline(
    session: Session,
    choices: Mapping[str, str | None],
    sets: Mapping[str, Mapping[str, str]],
    config: Mapping[str, Any],
    config_path: Path | None,
    progress_for: ProgressFactory = quiet,
    stages: tuple[str, ...] = STAGES,
    dry_run: bool = False,
) -> list[StageOutcome]:
    """Run the stages in order, holding the session's lock; a stage whose plugin is not installed
    ends the run as 'missing'. ``dry_run``: run nothing, only tell which stages are up to date
    ("cached") and which would run."""
    with session.locked():
        return _run_stages(session, choices, sets, config, config_path, progress_for, stages, dry_run)


def _run_stages(session: Session, choices: Mapping[str, str | None], sets: Mapping[str, Mapping[str, str]],
                config: Mapping[str, Any], config_path: Path | None, progress_for: ProgressFactory,
                stages: tuple[str, ...], dry_run: bool) -> list[StageOutcome]:
    outcomes: list[StageOutcome] = []
    upstream = streams_digest(session)
    for stage in stages:
        explicit = choices.get(stage)
        name = choose_plugin(session, stage, explicit, config)
        if name is None:
            previous = session.read_provenance(stage)
            upstream = previous.get("key", upstream)
            outcomes.append(StageOutcome(stage, previous.get("plugin"), "kept", summary=previous.get("summary", {}),
                                         detail=f"imported by {previous['imported_by']}"))
            continue
        try:
            plugin = load_plugin(stage, name)
        except H4loError as exc:
            if explicit:
                raise
            outcomes.append(StageOutcome(stage, name, "missing", detail=str(exc)))
            break
        params = resolve_params(plugin, stage, config, sets, config_path, session, name)
        outcome, upstream = run_stage(session, stage, name, plugin, params, upstream, progress_for(stage),
                                      dry_run=dry_run)
        outcomes.append(outcome)
    ran = {o.stage for o in outcomes}
    outcomes.extend(StageOutcome(s, None, "missing", detail="not run: an earlier stage is missing")
                    for s in stages if s not in ran)
    return outcomes


def train(sessions: list[Session], states_name: str, fingerprints_name: str, sets: Mapping[str, Mapping[str, Any]],
          out: Path, progress_for: ProgressFactory = quiet, force: bool = False) -> tuple[list[StageOutcome], StageOutcome]:
    """Label ``sessions`` with one shared state set (each session's ``derived/states/``) and train
    a fingerprint model on them into the folder ``out``; both steps are cached like the stages of
    :func:`run_pipeline`. Returns the states outcome of every session and the model's outcome."""
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not (out / "model.json").is_file():
        raise H4loError(f"{out}: exists, is not empty and is not a model; refusing to overwrite it")
    states_plugin = load_plugin("states", states_name)
    model_plugin = load_plugin("fingerprints", fingerprints_name)
    states_params = make_params(states_plugin, sets.get("states", {}), "--set states")
    model_params = make_params(model_plugin, sets.get("fingerprints", {}), "--set fingerprints")
    paths = [str(s.path) for s in sessions]
    with ExitStack() as locks:  # every session and the model folder, for the whole training
        for session in sessions:
            locks.enter_context(session.locked())
        out.mkdir(parents=True, exist_ok=True)
        locks.enter_context(folder_lock(out, "model folder"))
        return _train(sessions, states_name, states_plugin, states_params, fingerprints_name, model_plugin,
                      model_params, out, paths, progress_for, force)


def _train(sessions: list[Session], states_name: str, states_plugin: Any, states_params: Any, fingerprints_name: str,
           model_plugin: Any, model_params: Any, out: Path, paths: list[str], progress_for: ProgressFactory,
           force: bool) -> tuple[list[StageOutcome], StageOutcome]:
    joint = digest(*[session_inputs(s) for s in sessions])
    labelled, keys = run_cached(
        "states", "states", states_name, states_params, [joint] * len(sessions), [s.derived_dir("states") for s in sessions],
        lambda: run_plugin("states", states_plugin, sessions, states_params, progress_for("states")), force,
        {"sessions": paths})

    def train_model() -> list[StageResult]:
        model = model_plugin.train(sessions, model_params, progress_for("fingerprints"))
        model.files["states.json"] = (sessions[0].derived_dir("states") / "states.json").read_text()
        model.files.update(building_files(sessions[0]))
        return [model]

    (trained,), _ = run_cached("model", "fingerprints", fingerprints_name, model_params, [digest(*keys)], [out],
                               train_model, force, {"sessions": paths, "states_plugin": states_name,
                                                    "states_parameters": params_dict(states_params)})
    return labelled, trained


def building_files(session: Session) -> dict[str, str | bytes]:
    """What a model folder keeps of the building, for its report: the floors, frame and known
    access points of the session (``building.json``) and its occupancy maps (``map*.pgm/.yaml``)."""
    building = {k: session.manifest[k] for k in ("floors", "frame", "access_points") if k in session.manifest}
    files: dict[str, str | bytes] = {"building.json": json.dumps(building, indent=1, default=str)}
    for path in sorted(session.derived_dir("poses").glob("map*.*")):
        if path.suffix in (".pgm", ".yaml"):
            files[path.name] = path.read_bytes()
    return files


def localise(model_dir: Path, session: Session, sets: Mapping[str, Mapping[str, Any]], force: bool = False,
             output: str | None = None) -> StageOutcome:
    """Localise every RSS sample of ``session`` with the model in ``model_dir`` into its
    ``derived/localisation/`` (``derived/localisation-OUTPUT/`` for a named output), with the
    model's ``states.json`` (what the estimates' states are); cached on the session's inputs, the
    model and the parameters: the model's own, overridden by ``sets["fingerprints"]``."""
    from h4lo.fingerprint.model import load_model

    folder = session.derived_dir(localisation_stage(output))
    _, meta = load_model(model_dir)
    name = str(meta.get("plugin", "hmm"))
    plugin = load_plugin("fingerprints", name)
    params = make_params(plugin, {**meta.get("params", {}), **sets.get("fingerprints", {})}, "--set fingerprints")
    trained = _provenance(Path(model_dir), "model") or {}

    def run() -> list[StageResult]:
        result = plugin.localise(Path(model_dir), session, params)
        states = Path(model_dir) / "states.json"
        if states.is_file():
            result.files.setdefault("states.json", states.read_text())
        return [result]

    with session.locked():
        upstream = digest(session_inputs(session), model_digest(model_dir))
        (outcome,), _ = run_cached("localisation", "fingerprints", name, params, [upstream], [folder], run, force,
                                   {"model": str(model_dir), "states_plugin": trained.get("states_plugin"),
                                    "output": output})
    return outcome

"""Runs the stages of a session in order, skipping a stage whose provenance still matches.

A stage's cache key hashes the plugin (name, distribution version), its parameters, the contents of
every stream in the session and the key of the stage before it, so a changed parameter reruns that
stage and those after it, and nothing else.
"""

from __future__ import annotations

import hashlib
import json
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from h4lo.errors import H4loError
from h4lo.frame import stale_frame
from h4lo.params import make_params, params_dict, parse_dotted_sets
from h4lo.plugins import list_plugins, load_plugin, plugin_info
from h4lo.stage import Progress
from h4lo.session import Session

STAGES = ("poses", "states", "fingerprints")
DEFAULT_PLUGINS = {"states": "buffer", "fingerprints": "hmm"}

ProgressFactory = Callable[[str], Progress]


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
    for stage, table in config.items():
        if stage not in STAGES or not isinstance(table, dict):
            raise H4loError(f"{path}: unknown table [{stage}]; expected one of {', '.join(STAGES)}")
    return config


def streams_digest(session: Session) -> str:
    """A hash over every stream file's contents and its manifest entry."""
    digest = hashlib.sha256()
    for name, entry in sorted(session.streams().items()):
        digest.update(json.dumps([name, entry], sort_keys=True, default=str).encode())
        path = session.path / entry["file"]
        if path.is_file():
            with path.open("rb") as handle:
                for chunk in iter(lambda: handle.read(1 << 20), b""):
                    digest.update(chunk)
    digest.update(json.dumps(session.manifest.get("clocks", {}), sort_keys=True).encode())
    digest.update(json.dumps(session.manifest.get("frame", {}), sort_keys=True).encode())
    return digest.hexdigest()


def stage_key(stage: str, plugin: str, version: str, params: Mapping[str, Any], upstream: str) -> str:
    """The cache key of a stage run."""
    payload = json.dumps([stage, plugin, version, params, upstream], sort_keys=True, default=str)
    return hashlib.sha256(payload.encode()).hexdigest()


def choose_plugin(session: Session, stage: str, explicit: str | None, config: Mapping[str, Any]) -> str | None:
    """The plugin a stage runs: explicit choice, then h4lo.toml, then the stage's default.

    None means: keep the stage's outputs an importer wrote (``imported_by`` in their provenance);
    naming a plugin replaces them. The poses stage's default is the installed poses plugin with the
    highest ``priority`` whose ``needs`` the session's streams meet.
    """
    if explicit:
        return explicit
    configured = config.get(stage, {}).get("plugin")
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


def resolve_params(plugin: Any, stage: str, config: Mapping[str, Any], sets: Mapping[str, Any], config_path: Path | None) -> Any:
    """Params from defaults, then the h4lo.toml table, then --set."""
    from_config = {k: v for k, v in config.get(stage, {}).items() if k != "plugin"}
    make_params(plugin, from_config, f"{config_path} [{stage}]")
    return make_params(plugin, {**from_config, **sets.get(stage, {})}, f"--set {stage}")


def run_stage(session: Session, stage: str, plugin_name: str, plugin: Any, params: Any, upstream: str,
              progress: Progress, force: bool = False) -> tuple[StageOutcome, str]:
    """Run (or skip, when cached) one stage with a loaded plugin; returns its outcome and cache key."""
    info = plugin_info(stage, plugin_name)
    values = params_dict(params)
    key = stage_key(stage, plugin_name, info.version, values, upstream)
    if not force and session.has_derived(stage):
        previous = session.read_provenance(stage)
        if previous.get("key") == key:
            return StageOutcome(stage, plugin_name, "cached", summary=previous.get("summary", {})), key
    started = time.perf_counter()
    result = plugin.run_many([session], params, progress)[0] if stage == "states" else plugin.run(session, params, progress)
    seconds = time.perf_counter() - started
    provenance = {
        "plugin": plugin_name,
        "distribution": info.distribution,
        "version": info.version,
        "parameters": values,
        "key": key,
        "upstream": upstream,
        "seconds": round(seconds, 3),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    session.write_derived(stage, result, provenance)
    warning = stale_frame(session) if stage == "poses" else None
    return StageOutcome(stage, plugin_name, "ran", seconds, result.summary, detail=warning or ""), key


def run_pipeline(
    session: Session,
    choices: Mapping[str, str | None],
    sets: Mapping[str, Mapping[str, str]],
    config: Mapping[str, Any],
    config_path: Path | None,
    progress_for: ProgressFactory,
    stages: tuple[str, ...] = STAGES,
) -> list[StageOutcome]:
    """Run the stages in order; a stage whose plugin is not installed ends the run as 'missing'."""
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
        params = resolve_params(plugin, stage, config, sets, config_path)
        outcome, upstream = run_stage(session, stage, name, plugin, params, upstream, progress_for(stage))
        outcomes.append(outcome)
    ran = {o.stage for o in outcomes}
    outcomes.extend(StageOutcome(s, None, "missing", detail="not run: an earlier stage is missing")
                    for s in stages if s not in ran)
    return outcomes

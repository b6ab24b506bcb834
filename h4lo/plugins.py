"""The plugin registry: entry points listed without importing, loaded lazily, checked.

Groups: ``h4lo.importers``, ``h4lo.poses``, ``h4lo.states``, ``h4lo.fingerprints`` and
``h4lo.report_sections``. A plugin is a class with ``name``, ``api_version``, a ``Params``
dataclass and the method of its group (see docs/plugins.md).
"""

from __future__ import annotations

import dataclasses
import hashlib
import sys
import types
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from h4lo.errors import H4loError
from h4lo.stage import API_VERSION, GROUP_PROTOCOLS, required_methods

GROUPS = tuple(GROUP_PROTOCOLS)


@dataclass(frozen=True)
class PluginInfo:
    """An installed plugin as its entry point describes it (nothing imported)."""

    group: str
    name: str
    target: str
    distribution: str
    version: str


@dataclass(frozen=True)
class PluginProblem:
    """A plugin that cannot be used, with the reason on one line."""

    info: PluginInfo
    problem: str


def _group_name(group: str) -> str:
    short = group.removeprefix("h4lo.")
    if short not in GROUP_PROTOCOLS:
        raise H4loError(f"unknown plugin group {group!r}; expected one of {', '.join(GROUPS)}")
    return short


def list_plugins(group: str | None = None) -> list[PluginInfo]:
    """Installed plugins (of one group, or all), sorted by group and name, without importing them."""
    groups = [_group_name(group)] if group else list(GROUPS)
    found = []
    for short in groups:
        for ep in metadata.entry_points(group=f"h4lo.{short}"):
            dist = getattr(ep, "dist", None)
            found.append(
                PluginInfo(
                    group=short,
                    name=ep.name,
                    target=ep.value,
                    distribution=dist.name if dist else "?",
                    version=dist.version if dist else "?",
                )
            )
    return sorted(set(found), key=lambda p: (GROUPS.index(p.group), p.name))


def _find(group: str, name: str) -> tuple[PluginInfo, metadata.EntryPoint]:
    short = _group_name(group)
    matches = [ep for ep in metadata.entry_points(group=f"h4lo.{short}") if ep.name == name]
    if not matches:
        known = ", ".join(p.name for p in list_plugins(short)) or "none"
        raise H4loError(f"unknown {short} plugin {name!r}; installed: {known}")
    ep = matches[0]
    dist = getattr(ep, "dist", None)
    info = PluginInfo(short, ep.name, ep.value, dist.name if dist else "?", dist.version if dist else "?")
    return info, ep


def _instantiate(info: PluginInfo, ep: metadata.EntryPoint) -> Any:
    where = f"{info.group} plugin {info.name!r} ({info.target}, from {info.distribution})"
    try:
        cls = ep.load()
        plugin = cls()
    except H4loError as exc:
        raise H4loError(f"{where}: {exc}") from None
    except Exception as exc:  # a broken third-party plugin must not take the rest down
        raise H4loError(f"{where} failed to load: {type(exc).__name__}: {exc}".splitlines()[0]) from None
    api = getattr(plugin, "api_version", None)
    if api != API_VERSION:
        raise H4loError(f"{where}: api_version {api!r}, this h4lo supports {API_VERSION}")
    missing = [m for m in required_methods(info.group) if not callable(getattr(plugin, m, None))]
    if missing:
        raise H4loError(f"{where}: missing method(s) {', '.join(missing)}")
    if info.group == "poses" and not (isinstance(getattr(plugin, "needs", None), tuple)
                                      and isinstance(getattr(plugin, "priority", None), int)):
        raise H4loError(f"{where}: a poses plugin declares 'needs' (a tuple of stream names) and 'priority' (an int)")
    params = getattr(plugin, "Params", None)
    if not (isinstance(params, type) and dataclasses.is_dataclass(params)):
        raise H4loError(f"{where}: 'Params' must be a dataclass")
    try:
        params()
    except Exception as exc:
        raise H4loError(f"{where}: default Params are invalid ({exc})") from None
    return plugin


def load_plugin(group: str, name: str) -> Any:
    """Import and instantiate one plugin; H4loError (one line) when unknown or broken."""
    info, ep = _find(group, name)
    return _instantiate(info, ep)


def source_digest(obj: Any) -> str:
    """A short hash of the Python sources of the package that defines ``obj`` (a plugin, a class
    or a module): what a benchmark's cache of imported sessions keys on besides the file and the
    parameters, so that a session imported by other code is not reused."""
    module = obj if isinstance(obj, types.ModuleType) else sys.modules[getattr(obj, "__module__", None) or type(obj).__module__]
    folder = Path(module.__file__).parent
    digest = hashlib.sha1()
    for file in sorted(folder.glob("*.py")):
        digest.update(file.name.encode() + b"\0" + file.read_bytes())
    return digest.hexdigest()[:10]


def plugin_info(group: str, name: str) -> PluginInfo:
    """The entry-point description of one plugin (nothing imported)."""
    return _find(group, name)[0]


def check_plugins(group: str | None = None) -> tuple[list[PluginInfo], list[PluginProblem]]:
    """Load every plugin; return those that work and one problem per broken one."""
    good, bad = [], []
    for info in list_plugins(group):
        try:
            _find_and_load(info)
        except H4loError as exc:
            bad.append(PluginProblem(info, str(exc)))
        else:
            good.append(info)
    return good, bad


def _find_and_load(info: PluginInfo) -> Any:
    for ep in metadata.entry_points(group=f"h4lo.{info.group}"):
        if ep.name == info.name and ep.value == info.target:
            return _instantiate(info, ep)
    raise H4loError(f"{info.group} plugin {info.name!r} disappeared while checking")

"""What a stage folder's ``provenance.json`` records: the plugin (name, distribution, version),
its parameters and when, plus what the stage was computed from (its cache key, the inputs).

Every record is built here: by the pipeline for the stages it runs, by an importer for a stage it
writes itself (marked ``imported_by``)."""

from __future__ import annotations

import time
from typing import Any

from h4lo.params import params_dict
from h4lo.plugins import plugin_info


def record(group: str, plugin: str, params: Any, **inputs: Any) -> dict[str, Any]:
    """The provenance of a run of the ``group`` plugin ``plugin`` with ``params``; ``inputs`` name
    what it was computed from (``key``, ``upstream``, ``sessions``, ``model``, ``seconds``...)."""
    info = plugin_info(group, plugin)
    return {"plugin": plugin, "distribution": info.distribution, "version": info.version,
            "parameters": params_dict(params), **inputs,
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def report(key: str, seconds: float) -> dict[str, Any]:
    """The provenance of a session's report (``derived/report/``): h4lo's version and the key of
    what it shows (see :func:`h4lo.pipeline.report_key`)."""
    from h4lo import __version__

    return {"plugin": "report", "distribution": "h4lo", "version": __version__, "key": key, "seconds": seconds,
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def imported(importer: str, params: Any, **inputs: Any) -> dict[str, Any]:
    """The provenance of a stage an importer wrote: kept by the pipeline until a plugin is named."""
    return record("importers", importer, params, imported_by=importer, **inputs)

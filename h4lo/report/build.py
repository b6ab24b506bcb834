"""Assemble the report: summary, sections from the ``h4lo.report_sections`` plugins, one HTML file."""

from __future__ import annotations

import json
import re
from contextlib import nullcontext
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Collection, Mapping

import jinja2

from h4lo import __version__
from h4lo.errors import H4loError
from h4lo.files import atomic_write
from h4lo.jsonfiles import json_default
from h4lo.params import make_params
from h4lo.plugins import list_plugins, load_plugin
from h4lo.report import summary as summary_mod
from h4lo.report.context import ReportContext
from h4lo.report.section import MissingArtefact, Section, error_section, missing_section

Settings = Mapping[str, Mapping[str, Any]]

_env = jinja2.Environment(
    loader=jinja2.PackageLoader("h4lo.report", "templates"),
    autoescape=jinja2.select_autoescape(["j2", "html"]),
    trim_blocks=True,
    lstrip_blocks=True,
)


@dataclass
class Rendered:
    """A section ready for the template."""

    title: str
    html: str
    order: int
    anchor: str


def default_out(target: Path) -> Path:
    """``SESSION/derived/report/report.html``, or ``MODEL_DIR/report.html``."""
    target = Path(target)
    if (target / "session.toml").is_file():
        return target / "derived" / "report" / "report.html"
    return target / "report.html"


def build_report(
    target: Path, out: Path | None = None, settings: Settings | None = None,
    only: Collection[str] | None = None,
) -> Path:
    """Render the report of a session, model dir or a session's localisation folder to ``out``
    (default: ``default_out``; a localisation's ``derived/report/localisation-NAME.html``).

    ``settings`` maps a section name to its parameter overrides (``{"coverage": {"min_samples": 5}}``);
    ``only`` names the sections to render (default: all installed). Returns the written path.
    """
    ctx = ReportContext(Path(target))
    if out is None:
        own = "report" if ctx.kind == "session" else ctx.target.name  # a localisation's: derived/report/<its folder>.html
        out = ctx.session.resolve(f"derived/report/{own}.html") if ctx.session is not None else default_out(ctx.target)
    out = _writable(out)
    with _locked(ctx):
        return _write(out, _render(ctx, settings, only))


def render_report(target: Path, settings: Settings | None = None, only: Collection[str] | None = None) -> str:
    """The HTML page of the report of a session or model dir (see :func:`build_report`), read
    under the session's lock."""
    ctx = ReportContext(Path(target))
    with _locked(ctx):
        return _render(ctx, settings, only)


def _locked(ctx: ReportContext):
    return ctx.session.locked() if ctx.session is not None else nullcontext()


def _render(ctx: ReportContext, settings: Settings | None, only: Collection[str] | None) -> str:
    sections = render_sections(ctx, settings or {}, only)
    return _env.get_template("report.html.j2").render(
        title=f"h4lo report: {ctx.name}",
        subtitle=f"{ctx.kind} {ctx.target}",
        summary=summary_mod.summary_cards(ctx),
        notes=summary_mod.notes(ctx),
        sections=sections,
        states_json=_script_json(summary_mod.state_details(ctx)),
        version=__version__,
        generated=_now(),
    )


def build_comparison(
    targets: list[Path], out: Path, names: list[str] | None = None
) -> Path:
    """A report over several sessions or model dirs side by side, with error statistics per
    experiment. ``names`` label the experiments (default: each target's name)."""
    from h4lo.report import comparison

    if len(targets) < 2:
        raise H4loError("a comparison needs at least two sessions or model dirs")
    contexts = [ReportContext(Path(t)) for t in targets]
    out = _writable(Path(out))
    labels = list(names) if names else comparison.unique_names([c.name for c in contexts])
    if len(labels) != len(contexts):
        raise H4loError(f"--name given {len(labels)} times for {len(contexts)} experiments")
    experiments, sections = comparison.compare(contexts, labels)
    page = _env.get_template("comparison.html.j2").render(
        title=f"h4lo comparison: {', '.join(labels)}",
        subtitle=" · ".join(str(c.target) for c in contexts),
        experiments=experiments,
        sections=[_anchored(s, k) for k, s in enumerate(sections)],
        states_json="{}",
        version=__version__,
        generated=_now(),
    )
    return _write(out, page)


def render_sections(
    ctx: ReportContext, settings: Settings, only: Collection[str] | None = None
) -> list[Rendered]:
    """Render the installed section plugins (or those in ``only``) in order; failures become
    notes, never exceptions. Parameters are checked before anything is rendered."""
    installed = list_plugins("report_sections")
    names = {p.name for p in installed}
    for option, given in (("--set", settings), ("--only", only or ())):
        unknown = sorted(set(given) - names)
        if unknown:
            raise H4loError(f"{option} {unknown[0]}: no report section of that name; "
                            f"installed: {', '.join(sorted(names))}")
    results: list[Section] = []
    ready = []
    for info in installed:
        if only is not None and info.name not in only:
            continue
        try:
            plugin = load_plugin("report_sections", info.name)
        except H4loError as exc:
            results.append(error_section(info.name, str(exc)))
            continue
        ready.append((plugin, make_params(plugin, settings.get(info.name, {}), f"--set {info.name}")))
    for plugin, params in ready:
        title = getattr(plugin, "title", plugin.name)
        order = getattr(plugin, "order", 100)
        ctx.params, ctx.problems = params, []
        try:
            section = plugin.render(ctx)
        except MissingArtefact as exc:
            section = missing_section(title, exc.what, order)
        except H4loError as exc:
            section = error_section(title, str(exc), order)
        except Exception as exc:  # a broken plugin must not take the rest of the report down
            section = error_section(title, f"section {plugin.name!r} failed: {type(exc).__name__}: {exc}", order)
        if section is not None:
            section.html += "".join(error_section("", p).html for p in ctx.problems
                                    if p not in section.html)
            results.append(section)
    results.sort(key=lambda s: s.order)
    return [_anchored(s, k) for k, s in enumerate(results)]


def _anchored(section: Section, k: int) -> Rendered:
    slug = re.sub(r"[^a-z0-9]+", "-", section.title.lower()).strip("-") or "section"
    return Rendered(section.title, section.html, section.order, f"s{k}-{slug}")


def _script_json(data: Any) -> str:
    """JSON safe inside a <script> element: no '<', '>' or '&' at all (escaped as \\u003c ...), so
    no name can end the element or open a comment in it."""
    text = json.dumps(data, separators=(",", ":"), default=json_default)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


def _writable(out: Path) -> Path:
    """``out`` after creating its folder; H4loError before any rendering when that fails."""
    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise H4loError(f"{out}: cannot write the report ({exc.strerror})") from None
    return out


def _write(out: Path, page: str) -> Path:
    try:
        atomic_write(out, page)
    except OSError as exc:
        raise H4loError(f"{out}: cannot write the report ({exc.strerror})") from None
    return out

"""Core commands: check, plugins, run, poses, simulate, import."""

from __future__ import annotations

import dataclasses
import sys
import typing
from pathlib import Path
from typing import Any, Callable

import click

from h4lo.check import check_session
from h4lo.cli_output import emit
from h4lo.errors import H4loError
from h4lo.pipeline import load_config, parse_sets, run_pipeline, run_stage, streams_digest
from h4lo.params import describe, make_params
from h4lo.plugins import check_plugins, list_plugins, load_plugin
from h4lo.stage import Progress, no_progress
from h4lo.session import Session

session_argument = click.argument("session", type=click.Path(path_type=Path))


def progress_factory(json_mode: bool) -> Callable[[str], Progress]:
    """A maker of progress callbacks: a bar on a terminal, nothing in --json mode or when piped."""
    if json_mode or not sys.stderr.isatty():
        return lambda stage: no_progress

    def make(stage: str) -> Progress:
        state: dict[str, Any] = {}

        def update(done: int, total: int) -> None:
            bar = state.get("bar")
            if bar is None:
                bar = state["bar"] = click.progressbar(length=total, label=f"{stage:<13}", file=sys.stderr)
                bar.__enter__()
            bar.update(done - bar.pos)
            if done >= total:
                bar.__exit__(None, None, None)
                state["bar"] = None

        return update

    return make


@click.command()
@session_argument
@click.option("--repair", is_flag=True, help="Rebuild streams from raw/ (raw/ is never touched).")
@click.option("--json", "json_mode", is_flag=True, help="Print the problems as JSON.")
def check(session: Path, repair: bool, json_mode: bool) -> None:
    """Validate SESSION and report each problem on one line (exit 1 when any)."""
    actions: list[str] = []
    if repair:
        from h4lo.record.replay import repair_session

        actions = repair_session(Session.open(session))
    problems = check_session(session)
    emit({"session": str(session), "repaired": actions, "problems": problems}, json_mode,
         [f"repaired: {a}" for a in actions] + problems + ([] if problems else [f"{session}: ok"]))
    sys.exit(1 if problems else 0)


@click.group()
def plugins() -> None:
    """List or check the installed plugins."""


@plugins.command("list")
@click.option("--params", "with_params", is_flag=True, help="Also load each plugin and list its parameters.")
@click.option("--json", "json_mode", is_flag=True)
def plugins_list(with_params: bool, json_mode: bool) -> None:
    """List every plugin by group (without importing any, unless --params)."""
    found = list_plugins()
    rows = [dataclasses.asdict(p) for p in found]
    lines = []
    for group in dict.fromkeys(p.group for p in found):
        lines.append(f"{group}:")
        for info, row in zip(found, rows):
            if info.group != group:
                continue
            lines.append(f"  {info.name:<14} {info.target}  ({info.distribution} {info.version})")
            if with_params:
                row["params"] = plugin_parameters(info.group, info.name)
                lines += [f"      {p['name']} = {p['default']!r}  ({p['type']}) {p['help']}" for p in row["params"]]
    emit(rows, json_mode, lines)


def plugin_parameters(group: str, name: str) -> list[dict[str, Any]]:
    """A plugin's parameters as documented (name, type, default, help); a broken plugin has none."""
    try:
        plugin = load_plugin(group, name)
    except H4loError:
        return []
    return [dataclasses.asdict(p) for p in describe(plugin.Params)]


@plugins.command("check")
@click.option("--json", "json_mode", is_flag=True)
def plugins_check(json_mode: bool) -> None:
    """Import every plugin and check its API; one line per broken plugin (exit 1 when any)."""
    good, bad = check_plugins()
    emit({"ok": [dataclasses.asdict(p) for p in good], "broken": [b.problem for b in bad]}, json_mode,
         [f"ok      {p.group}/{p.name}" for p in good] + [f"broken  {b.problem}" for b in bad])
    sys.exit(1 if bad else 0)


def _outcome_line(o: Any) -> str:
    text = f"{o.stage:<13} {o.status:<8} {o.plugin or '-':<12}"
    if o.status == "ran":
        text += f" {o.seconds:.1f} s"
    figures = ", ".join(f"{k}={v}" for k, v in o.summary.items() if isinstance(v, (int, float, str)))
    return text + (f"  {figures}" if figures else "") + (f"  ({o.detail})" if o.detail else "")


@click.command()
@session_argument
@click.option("--poses", "poses_plugin", help="Poses plugin (default: grid for LiDAR sessions).")
@click.option("--states", "states_plugin", help="States plugin (default: buffer).")
@click.option("--fingerprints", "fingerprints_plugin", help="Fingerprints plugin (default: hmm).")
@click.option("--set", "sets", multiple=True, metavar="STAGE.PARAM=VALUE", help="Override a parameter.")
@click.option("--config", type=click.Path(path_type=Path), default=Path("h4lo.toml"), show_default=True,
              help="Optional per-stage configuration file.")
@click.option("--report", "report_path", type=click.Path(path_type=Path),
              help="Where to write the HTML report (default SESSION/derived/report/report.html).")
@click.option("--json", "json_mode", is_flag=True, help="Print the outcome as JSON, no progress bars.")
def run(session: Path, poses_plugin: str | None, states_plugin: str | None, fingerprints_plugin: str | None,
        sets: tuple[str, ...], config: Path, report_path: Path | None, json_mode: bool) -> None:
    """Run every stage on SESSION in order, skipping stages whose inputs have not changed."""
    opened = Session.open(session)
    choices = {"poses": poses_plugin, "states": states_plugin, "fingerprints": fingerprints_plugin}
    config_data = load_config(config if config.is_file() else None)
    outcomes = run_pipeline(opened, choices, parse_sets(sets), config_data, config, progress_factory(json_mode))
    report = write_report(session, report_path)
    emit({"session": str(session), "stages": [dataclasses.asdict(o) for o in outcomes], "report": report},
         json_mode, [_outcome_line(o) for o in outcomes] + [f"report        {report['status']}  {report['path']}"])


def write_report(session: Path, out: Path | None) -> dict[str, str]:
    """Render the session's HTML report (the pipeline's last step)."""
    from h4lo.report.build import build_report

    return {"status": "written", "path": str(build_report(session, out))}


@click.command()
@session_argument
@click.option("--plugin", "plugin_name", default="grid", show_default=True, help="Poses plugin.")
@click.option("--set", "sets", multiple=True, metavar="poses.PARAM=VALUE", help="Override a parameter.")
@click.option("--json", "json_mode", is_flag=True)
def poses(session: Path, plugin_name: str, sets: tuple[str, ...], json_mode: bool) -> None:
    """Estimate poses and a map of SESSION with one poses plugin (replaces earlier poses)."""
    opened = Session.open(session)
    parsed = parse_sets(sets)
    if set(parsed) - {"poses"}:
        raise H4loError(f"--set: only poses.* parameters apply here, got {', '.join(sorted(set(parsed) - {'poses'}))}")
    plugin = load_plugin("poses", plugin_name)
    params = make_params(plugin, parsed.get("poses", {}), "--set poses")
    outcome, _ = run_stage(opened, "poses", plugin_name, plugin, params, streams_digest(opened),
                           progress_factory(json_mode)("poses"), force=True)
    emit(dataclasses.asdict(outcome), json_mode, [_outcome_line(outcome)])


@click.command()
@click.option("--out", type=click.Path(path_type=Path), required=True, help="New session folder.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--floors", type=int, default=1, show_default=True, help="1, or 2 with stairs.")
@click.option("--minutes", type=float, default=2.0, show_default=True)
@click.option("--access-points", type=int, default=8, show_default=True, help="6 to 12.")
def simulate(out: Path, seed: int, floors: int, minutes: float, access_points: int) -> None:
    """Write a synthetic session (building, walk, LiDAR, IMU, RSS, wrist, ground truth) to OUT."""
    from h4lo.simulate import simulate_session

    session = simulate_session(out, seed=seed, floors=floors, minutes=minutes, access_points=access_points)
    click.echo(f"wrote {session.path} ({', '.join(session.streams())})")


class ImporterGroup(click.Group):
    """``h4lo import NAME SOURCE --out DIR``: one sub-command per importer plugin, options from its Params."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [p.name for p in list_plugins("importers")]

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in self.list_commands(ctx):
            return None
        return importer_command(name)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(p.name, f"{p.target} ({p.distribution})") for p in list_plugins("importers")]
        with formatter.section("Importers"):
            formatter.write_dl(rows)


def _option_for(field: dataclasses.Field, hint: Any) -> click.Option:
    flag = "--" + field.name.replace("_", "-")
    default = field.default if field.default is not dataclasses.MISSING else None
    help_text = field.metadata.get("help")
    if hint is bool:
        return click.Option([f"{flag}/--no-{field.name.replace('_', '-')}"], default=default, show_default=True,
                            help=help_text)
    return click.Option([flag, field.name], default=None, show_default=str(default), help=help_text)


def importer_command(name: str) -> click.Command:
    """A click command for one importer, with an option per field of its Params."""
    plugin = load_plugin("importers", name)
    hints = typing.get_type_hints(plugin.Params)
    fields = [f for f in dataclasses.fields(plugin.Params) if f.init]

    def callback(source: Path, out: Path, **options: Any) -> None:
        given = {k: v for k, v in options.items() if v is not None}
        params = make_params(plugin, given, f"h4lo import {name} --option")
        if not source.exists():
            raise H4loError(f"{source}: no such file or folder")
        session = plugin.import_session(source, out, params)
        click.echo(f"imported {source} -> {session.path} ({', '.join(session.streams())})")

    return click.Command(
        name,
        callback=callback,
        params=[click.Argument(["source"], type=click.Path(path_type=Path)),
                click.Option(["--out"], type=click.Path(path_type=Path), required=True, help="New session folder.")]
        + [_option_for(f, hints.get(f.name)) for f in fields],
        help=(plugin.__doc__ or f"Import with the {name} importer.").strip().splitlines()[0],
    )


import_group = ImporterGroup("import", help="Import a foreign recording (bag, log, dataset) as a session.")

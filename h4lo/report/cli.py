"""``h4lo report TARGET... [--out FILE.html]``: one report, or a comparison of several targets."""

from __future__ import annotations

import json
from pathlib import Path

import click

from h4lo.errors import H4loError
from h4lo.params import parse_dotted_sets


@click.command()
@click.argument("targets", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(path_type=Path), help="HTML file to write (default: "
              "SESSION/derived/report/report.html, MODEL_DIR/report.html, "
              "SESSION/derived/report/localisation-NAME.html; required to compare).")
@click.option("--name", "names", multiple=True, help="Label of each target in a comparison (in order).")
@click.option("--set", "sets", multiple=True, metavar="SECTION.PARAM=VALUE",
              help="Override a section parameter, e.g. radio_map.length_scale=3.")
@click.option("--only", "only", multiple=True, metavar="SECTION",
              help="Render only this section (repeatable), e.g. --only map --only coverage.")
@click.option("--json", "json_mode", is_flag=True, help="Print the written path as JSON.")
def report(targets: tuple[Path, ...], out: Path | None, names: tuple[str, ...],
           sets: tuple[str, ...], only: tuple[str, ...], json_mode: bool) -> None:
    """Render the HTML report of a SESSION, a MODEL_DIR or a SESSION/derived/localisation[-NAME]
    folder; with several targets, compare them."""
    from h4lo.report.build import build_comparison, build_report

    settings = parse_dotted_sets(sets, "section", "coverage.min_samples=5")
    if len(targets) == 1:
        if names:
            raise H4loError("--name labels the experiments of a comparison (give several targets)")
        path = build_report(targets[0], out, settings, only or None)
    else:
        if out is None:
            raise H4loError("--out FILE.html is required when comparing several targets")
        if settings or only:
            raise H4loError("--set and --only apply to the report of one target, not to a comparison")
        path = build_comparison(list(targets), out, list(names) or None)
    size = path.stat().st_size
    if json_mode:
        click.echo(json.dumps({"report": str(path), "bytes": size}))
    else:
        click.echo(f"report written: {path} ({size / 1e6:.1f} MB)")

"""The ``h4lo`` command: a lazy click group, so a command's module is imported only when it runs."""

from __future__ import annotations

import importlib
import importlib.util
import sys

import click

from h4lo.errors import H4loError

# command name -> (module, attribute, one-line help)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "check": ("h4lo.cli_core", "check", "Validate a session; --repair rebuilds streams from raw/."),
    "plugins": ("h4lo.cli_core", "plugins", "List or check the installed plugins."),
    "run": ("h4lo.cli_core", "run", "Run every stage on a session, skipping what is up to date."),
    "poses": ("h4lo.cli_core", "poses", "Estimate poses and a map with one poses plugin."),
    "simulate": ("h4lo.cli_core", "simulate", "Write a synthetic session with ground truth."),
    "import": ("h4lo.cli_core", "import_group", "Import a foreign recording as a session."),
    "record": ("h4lo.record.cli", "record", "Record a session from the helmet's devices."),
    "replay": ("h4lo.record.cli", "replay", "Decode raw/ again and compare it with streams/."),
    "import-rss": ("h4lo.record.cli", "import_rss", "Add gateway RSS logs to a session."),
    "train": ("h4lo.fingerprint.cli", "train", "Train a fingerprint model on sessions."),
    "localise": ("h4lo.fingerprint.cli", "localise", "Localise a session's RSS with a model."),
    "frame": ("h4lo.frame_cli", "frame", "Put a session into the building frame."),
    "eval": ("h4lo.cli", "eval_group", "Measure errors: relations, ATE, localisation."),
    "report": ("h4lo.report.cli", "report", "Render the HTML report of a session or model."),
    "floor": ("h4lo.edit_cli", "floor", "Name a floor, set its height, attach and scale its plan."),
    "room": ("h4lo.edit_cli", "room", "Name a room or zone by its polygon."),
    "loops": ("h4lo.edit_cli", "loops", "List loop closures; reject one or take it back."),
    "state": ("h4lo.edit_cli", "state", "Split, merge or exclude states."),
    "checkpoint": ("h4lo.edit_cli", "checkpoint", "Mark checkpoints and score the localisation at them."),
    "serve": ("h4lo.serve.cli", "serve", "The survey workbench in the browser."),
    "export": ("h4lo.export.cli", "export", "Write a session or model in an exchange format."),
}

EVAL_COMMANDS: dict[str, tuple[str, str, str]] = {
    "relations": ("h4lo.evaluate.slam_cli", "relations", "Relation error (Kümmerle et al.)."),
    "ate": ("h4lo.evaluate.slam_cli", "ate", "Absolute trajectory error after SE(2) alignment."),
    "localisation": ("h4lo.evaluate.localisation_cli", "localisation", "Localisation error statistics."),
}


def _available(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def one_line(message: str) -> str:
    """A message on one line (a library's error text may hold line breaks)."""
    return " ".join(part.strip() for part in message.splitlines() if part.strip())


class LazyGroup(click.Group):
    """A group whose commands live in modules imported on first use."""

    def __init__(self, *args, lazy: dict[str, tuple[str, str, str]], **kwargs):
        super().__init__(*args, **kwargs)
        self.lazy = lazy

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(name for name, (module, _, _) in self.lazy.items() if _available(module))

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in self.lazy or not _available(self.lazy[name][0]):
            return None
        module, attr, _ = self.lazy[name]
        return getattr(importlib.import_module(module), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, self.lazy[name][2]) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except H4loError as exc:
            click.echo(f"error: {one_line(str(exc))}", err=True)
            sys.exit(2)


@click.group(cls=LazyGroup, lazy=COMMANDS, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="h4lo")
def main() -> None:
    """h4lo: a surveyor's walk into labelled RF fingerprints and a localisation model."""


@click.group("eval", cls=LazyGroup, lazy=EVAL_COMMANDS)
def eval_group() -> None:
    """Measure errors of poses and localisation."""
if __name__ == "__main__":
    main()

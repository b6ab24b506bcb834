"""Commands over many sessions: the ``--jobs``/``--dask`` options, the progress display (one bar
per session and a total, on a terminal only) and the summary table (or one JSON document)."""
from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path
from typing import Any, Callable, TextIO

import click

from h4lo.batch import Task, TaskResult, run_tasks
from h4lo.errors import H4loError


BATCH_OPTIONS: list[tuple[list[str], dict[str, Any]]] = [
    (["--jobs", "-j"], {"type": click.IntRange(min=1), "default": None,
                        "help": "Sessions processed at once, each in its own process [default: the number of cores]."}),
    (["--dask"], {"metavar": "ADDRESS",
                  "help": "Run on the dask.distributed scheduler at ADDRESS (sessions on storage the workers share), "
                          "or 'local' for a LocalCluster of --jobs workers. Needs h4lo[dask]."}),
]


def batch_options(command: Callable) -> Callable:
    """Add ``--jobs`` and ``--dask`` to a command."""
    for decls, attrs in reversed(BATCH_OPTIONS):
        command = click.option(*decls, **attrs)(command)
    return command


def batch_params() -> list[click.Option]:
    """``--jobs`` and ``--dask`` for a command built from parts (``h4lo import NAME``)."""
    return [click.Option(decls, **attrs) for decls, attrs in BATCH_OPTIONS]


def check_batch(paths: list[Path], jobs: int | None, dask: str | None) -> None:
    """Refuse what a batch cannot do: one folder twice, ``--jobs`` for an existing cluster."""
    seen: dict[Path, Path] = {}
    for path in paths:
        real = path.resolve()
        if real in seen:
            raise H4loError(f"{path}: given twice (also as {seen[real]}); each session once")
        seen[real] = path
    if jobs is not None and dask not in (None, "local"):
        raise H4loError(f"--jobs: the cluster at {dask} has its own workers; --jobs sizes local runs and --dask local")


def run_batch(tasks: list[Task], jobs: int | None, dask: str | None, json_mode: bool, noun: str = "session") -> None:
    """Run ``tasks`` (progress bars on a terminal), print the summary table or the JSON document,
    and exit 1 when any task failed."""
    display = Bars(tasks, sys.stderr) if not json_mode and sys.stderr.isatty() else None
    started = time.perf_counter()
    try:
        results = run_tasks(tasks, jobs, dask, display.event if display else lambda message: None)
    finally:
        if display:
            display.close()
    seconds = time.perf_counter() - started
    failed = [r for r in results if not r.ok]
    if json_mode:
        click.echo(_json({"tasks": [_document(r) for r in results], "ok": len(results) - len(failed),
                          "failed": len(failed), "seconds": round(seconds, 3)}))
    else:
        for line in summary_table(results, noun):
            click.echo(line)
        click.echo(f"{len(results)} {noun}s in {seconds:.1f} s: {len(results) - len(failed)} ok, {len(failed)} failed")
        for r in results:
            if r.output:
                click.echo(f"output of {r.label}:\n  " + "\n  ".join(r.output.splitlines()[-20:]), err=True)
    sys.exit(1 if failed else 0)


def _json(data: Any) -> str:
    import json

    return json.dumps(data, indent=2, default=str)


def _document(result: TaskResult) -> dict[str, Any]:
    return {"label": result.label, "ok": result.ok, "seconds": result.seconds, "cpu_seconds": result.cpu_seconds,
            "error": result.error or None,
            **result.document}


def summary_table(results: list[TaskResult], noun: str) -> list[str]:
    """One row per task: stages run (a report written counts) and skipped (cached or kept), time,
    and ``ok`` or the error."""
    width = max([len(noun), *(len(r.label) for r in results)])
    lines = [f"{noun:<{width}}  {'ran':>3}  {'skipped':>7}  {'time':>8}  status"]
    for r in results:
        ran, skipped = (r.count("ran", "written"), r.count("cached", "kept")) if r.ok else ("-", "-")
        lines.append(f"{r.label:<{width}}  {ran:>3}  {skipped:>7}  {r.seconds:>6.1f} s  {status(r)}")
    return lines


def status(result: TaskResult) -> str:
    """``ok`` (with the stages that could not run), or ``failed: <the one line>``."""
    if not result.ok:
        return f"failed: {result.error}"
    missing = [s["stage"] for s in result.document.get("stages", []) if s.get("status") == "missing"]
    notes = [f"missing: {', '.join(missing)}"] * bool(missing) + [result.document.get("note") or ""]
    return "; ".join(["ok", *filter(None, notes)])


class Bars:
    """Progress bars on a terminal: one per session (the running ones when they do not all fit)
    and a total; redrawn in place at most ten times a second."""

    def __init__(self, tasks: list[Task], stream: TextIO, width: int = 20):
        self.tasks, self.stream, self.width = tasks, stream, width
        self.stage: dict[int, str] = {}
        self.fraction: dict[int, float] = {}
        self.finished: dict[int, TaskResult] = {}
        self.drawn, self.last = 0, 0.0
        self.label_width = min(40, max(len(t.label) for t in tasks)) if tasks else 0

    def event(self, message: list) -> None:
        """Take one message of a worker (see :mod:`h4lo.batch.tasks`)."""
        kind, index, payload = message
        if index in self.finished:
            return  # a late progress message of a task already done
        if kind == "start":
            self.stage[index], self.fraction[index] = "started", 0.0
        elif kind == "stage":
            self.stage[index], self.fraction[index] = payload, 0.0
        elif kind == "progress":
            stage, done, total = payload
            self.stage[index], self.fraction[index] = stage, done / total if total else 1.0
        elif kind == "done":
            self.finished[index] = payload
        self.draw(force=kind == "done")

    def session_fraction(self, index: int) -> float:
        """How far one task is: its steps done and the part of the current one."""
        if index in self.finished:
            return 1.0
        steps = self.tasks[index].steps
        stage = self.stage.get(index)
        if stage not in steps:
            return 0.0
        return (steps.index(stage) + self.fraction.get(index, 0.0)) / len(steps)

    def lines(self, rows: int) -> list[str]:
        """The display: session lines (all, or the running ones when they do not fit) and the total."""
        shown = range(len(self.tasks))
        if len(self.tasks) > rows - 1:
            shown = [i for i in shown if i in self.stage and i not in self.finished][: max(rows - 1, 0)]
        lines = [self.session_line(i) for i in shown]
        total = sum(self.session_fraction(i) for i in range(len(self.tasks))) / max(len(self.tasks), 1)
        failed = sum(1 for r in self.finished.values() if not r.ok)
        lines.append(f"{'total':<{self.label_width}}  {len(self.finished)}/{len(self.tasks)} done"
                     f"{f', {failed} failed' if failed else '':<10} {self.bar(total)}")
        return lines

    def session_line(self, index: int) -> str:
        label = self.tasks[index].label[-self.label_width:]
        if index in self.finished:
            r = self.finished[index]
            word = "done" if r.ok else "failed"
            return f"{label:<{self.label_width}}  {word:<13}{self.bar(1.0)}  {r.seconds:.1f} s"
        stage = self.stage.get(index, "waiting")
        return f"{label:<{self.label_width}}  {stage:<13}{self.bar(self.session_fraction(index))}"

    def bar(self, fraction: float) -> str:
        filled = int(round(fraction * self.width))
        return f"[{'#' * filled}{'-' * (self.width - filled)}] {100 * fraction:3.0f}%"

    def draw(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self.last < 0.1:
            return
        self.last = now
        size = shutil.get_terminal_size()
        lines = [line[: size.columns - 1] for line in self.lines(size.lines - 1)]
        text = f"\x1b[{self.drawn}F" if self.drawn else ""
        text += "".join(f"\x1b[2K{line}\n" for line in lines)
        text += "\x1b[2K\n" * max(self.drawn - len(lines), 0)  # clear what a longer display left
        extra = max(self.drawn - len(lines), 0)
        if extra:
            text += f"\x1b[{extra}F"
        self.stream.write(text)
        self.stream.flush()
        self.drawn = len(lines)

    def close(self) -> None:
        """Draw the final state (it stays on the terminal above the summary)."""
        self.draw(force=True)

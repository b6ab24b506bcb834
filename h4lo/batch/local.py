"""Tasks in parallel processes on this machine: at most ``jobs`` at once, one fresh process per
task (forked from a server that has the pipeline imported already, so a start costs milliseconds).

A process of its own per session keeps a crash to that session: a worker killed by a signal or an
exit without a result gives that session one line ("worker died ...") and the others go on, which
a shared pool (``concurrent.futures``, whose pool breaks as a whole) does not give. What a worker
prints (warnings) goes to a file and comes back with its result instead of into the progress
display.
"""
from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import tempfile
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, Callable

from h4lo.batch.tasks import Task, TaskResult, execute, limit_threads

PRELOAD = ["h4lo.pipeline", "h4lo.report.build", "h4lo.batch.local"]
"""Imported once by the fork server, so that a worker starts with the pipeline and report loaded."""


@dataclass
class _Running:
    process: Any
    connection: Connection
    output: Path
    result: TaskResult | None = None


def run_local(tasks: list[Task], jobs: int, threads: int, on_event: Callable[[list], None]) -> list[TaskResult]:
    """Run ``tasks`` in at most ``jobs`` worker processes of ``threads`` threads each; every
    message of a worker goes to ``on_event``; the results in the order of ``tasks``."""
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(PRELOAD)
    results: list[TaskResult | None] = [None] * len(tasks)
    pending = list(range(len(tasks)))
    running: dict[int, _Running] = {}
    with tempfile.TemporaryDirectory(prefix="h4lo-workers-") as folder:
        try:
            while pending or running:
                while pending and len(running) < jobs:
                    index = pending.pop(0)
                    running[index] = _start(context, tasks[index], index, threads, Path(folder))
                by_connection = {r.connection: i for i, r in running.items()}
                for connection in wait(list(by_connection), timeout=0.5):
                    index = by_connection[connection]
                    if _receive(running[index], on_event):
                        results[index] = _finish(running.pop(index), tasks[index])
                        on_event(["done", index, results[index]])
        finally:
            for worker in running.values():  # interrupted: end the workers this run started
                worker.process.terminate()
                worker.process.join()
    return [r for r in results if r is not None]


def _start(context: Any, task: Task, index: int, threads: int, folder: Path) -> _Running:
    receiver, sender = context.Pipe(duplex=False)
    output = folder / f"{index}.out"
    process = context.Process(target=work_in_process, args=(task, index, threads, sender, str(output)),
                              name=f"h4lo-worker-{index}", daemon=True)
    process.start()
    sender.close()  # the worker holds the only sending end: its exit ends the pipe
    return _Running(process, receiver, output)


def work_in_process(task: Task, index: int, threads: int, connection: Connection, output: str) -> None:
    """The body of a worker process: ``task`` with ``threads`` threads, what it prints into the
    file ``output``, its messages and result into ``connection``."""
    with open(output, "ab", buffering=0) as log:
        for fd in (1, 2):
            os.dup2(log.fileno(), fd)
    limit_threads(threads)
    result = execute(task, index, connection.send)
    sys.stdout.flush()
    sys.stderr.flush()
    connection.send(["result", index, result])
    connection.close()


def _receive(worker: _Running, on_event: Callable[[list], None]) -> bool:
    """Take one message of a worker; True once it has ended (its result came, or the pipe closed)."""
    try:
        message = worker.connection.recv()
    except (EOFError, OSError):
        return True
    if message[0] == "result":
        worker.result = message[2]
        return True
    on_event(message)
    return False


def _finish(worker: _Running, task: Task) -> TaskResult:
    """The worker's result, or one line on how it died; with what it printed."""
    worker.process.join()
    worker.connection.close()
    result = worker.result or TaskResult(task.label, False, 0.0, error=died(worker.process.exitcode))
    if worker.output.is_file():
        result.output = worker.output.read_text(errors="replace").strip()
    return result


def died(exitcode: int | None) -> str:
    """Why a worker ended without a result, from its exit code."""
    if exitcode is not None and exitcode < 0:
        try:
            return f"worker died (signal {signal.Signals(-exitcode).name})"
        except ValueError:
            return f"worker died (signal {-exitcode})"
    return f"worker died (exit code {exitcode}) before giving a result"

"""Tasks on a dask.distributed cluster: an existing scheduler (``--dask tcp://host:8786``) or a
LocalCluster started for the run (``--dask local``). The sessions must live on storage every
worker sees at the same path; h4lo must be installed on the workers.

dask is optional (``pip install 'h4lo[dask]'``) and imported only here. A worker's progress
comes back as events of a topic of this run (``Worker.log_event`` → ``Client.subscribe_topic``);
a task whose worker died (``KilledWorker``, after the scheduler's retries) is one line for its
session.
"""
from __future__ import annotations

import logging
import queue
import uuid
from contextlib import contextmanager
from typing import Any, Callable, Iterator

from h4lo.batch.tasks import Task, TaskResult, execute, limit_threads
from h4lo.errors import H4loError

LOCAL = "local"
"""The ``--dask`` address that starts a LocalCluster on this machine."""


def import_distributed() -> Any:
    """The ``distributed`` module, or a one-line error saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise H4loError("--dask needs dask.distributed, which is not installed: pip install 'h4lo[dask]'") from None
    return distributed


@contextmanager
def connect(address: str, jobs: int) -> Iterator[Any]:
    """A client of the scheduler at ``address``, or of a LocalCluster of ``jobs`` one-thread
    worker processes for ``local``."""
    distributed = import_distributed()
    if address == LOCAL:
        with distributed.LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                      dashboard_address=None, silence_logs=logging.ERROR) as cluster:
            with distributed.Client(cluster) as client:
                yield client
        return
    try:
        client = distributed.Client(address, timeout="5s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise H4loError(f"--dask {address}: no dask scheduler answered there ({' '.join(str(exc).split())})") from None
    with client:
        yield client


def run_on_worker(task: Task, index: int, topic: str) -> TaskResult:
    """A task on a dask worker: one thread for the numeric libraries (the worker's threads are
    its parallelism), progress as events of ``topic``."""
    from distributed import get_worker

    limit_threads(1)
    worker = get_worker()
    return execute(task, index, lambda message: worker.log_event(topic, message))


def run_dask(tasks: list[Task], address: str, jobs: int, on_event: Callable[[list], None]) -> list[TaskResult]:
    """Run ``tasks`` on the cluster at ``address`` (``local``: a LocalCluster of ``jobs``
    workers); every progress message goes to ``on_event``; results in the order of ``tasks``."""
    distributed = import_distributed()
    topic = f"h4lo-progress-{uuid.uuid4().hex}"
    events: queue.Queue = queue.Queue()
    results: list[TaskResult | None] = [None] * len(tasks)
    with connect(address, jobs) as client:
        client.subscribe_topic(topic, lambda event: events.put(event[1]))
        futures = {client.submit(run_on_worker, task, i, topic, pure=False, key=f"h4lo-{i}-{topic}"): i
                   for i, task in enumerate(tasks)}
        pending = set(futures)
        try:
            while pending:
                try:
                    done, pending = distributed.wait(pending, timeout=0.5, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    done = set()
                _drain(events, on_event)
                for future in done:
                    index = futures[future]
                    results[index] = _outcome(future, tasks[index], distributed)
                    on_event(["done", index, results[index]])
            _drain(events, on_event)
        finally:
            client.unsubscribe_topic(topic)
            client.cancel(list(pending))
    return [r for r in results if r is not None]


def _drain(events: queue.Queue, on_event: Callable[[list], None]) -> None:
    while True:
        try:
            message = events.get_nowait()
        except queue.Empty:
            return
        on_event(list(message))


def _outcome(future: Any, task: Task, distributed: Any) -> TaskResult:
    """The task's result, or one line saying how its worker failed."""
    try:
        return future.result()
    except distributed.KilledWorker:
        return TaskResult(task.label, False, 0.0, error="worker died (the cluster lost every worker that ran it)")
    except Exception as exc:  # the task could not be run there (e.g. h4lo missing on the workers)
        return TaskResult(task.label, False, 0.0, error=f"on the cluster: {type(exc).__name__}: {' '.join(str(exc).split())}")

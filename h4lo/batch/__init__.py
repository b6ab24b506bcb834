"""Many sessions at once: the tasks of a batch (one per session) in parallel local processes
(:mod:`h4lo.batch.local`) or on a dask.distributed cluster (:mod:`h4lo.batch.cluster`), with the
same results as one after another.

Every task runs the same pipeline functions as a command on one session (the provenance cache
included: a session already up to date costs a few hashes), and every session is locked while it
is written, so two runs never write one session at once.
"""
from __future__ import annotations

import os
from typing import Callable

from h4lo.batch.tasks import Task, TaskResult

__all__ = ["Task", "TaskResult", "cores", "run_tasks"]


def cores() -> int:
    """The cores this process may run on (its CPU affinity)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def run_tasks(tasks: list[Task], jobs: int | None = None, dask: str | None = None,
              on_event: Callable[[list], None] = lambda message: None) -> list[TaskResult]:
    """Run ``tasks``, at most ``jobs`` at once (default: the number of cores), in local
    processes, or on the dask cluster at ``dask`` (``"local"``: a LocalCluster of ``jobs``
    workers). ``on_event`` gets every progress message (see :mod:`h4lo.batch.tasks`) and
    ``["done", index, result]``. The results come in the order of ``tasks``."""
    jobs = max(1, min(jobs or cores(), len(tasks) or 1))
    if dask is not None:
        from h4lo.batch.cluster import run_dask

        return run_dask(tasks, dask, jobs, on_event)
    from h4lo.batch.local import run_local

    return run_local(tasks, jobs, max(1, cores() // jobs), on_event)

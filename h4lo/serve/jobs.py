"""Pipeline runs started from the workbench: one at a time, in a worker thread, each with a list of
events (progress per stage, outcomes, the one-line error) that the page follows as server-sent events."""
from __future__ import annotations

import itertools
import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from h4lo.errors import H4loError

log = logging.getLogger("h4lo.serve")
PROGRESS_EVERY_S = 0.25  # at most this often a progress event per stage


@dataclass
class Job:
    """One run: its events in order and whether it has finished."""

    id: int
    session: str
    what: str
    events: list[dict[str, Any]] = field(default_factory=list)
    done: bool = False
    changed: threading.Condition = field(default_factory=threading.Condition)

    def emit(self, **event: Any) -> None:
        with self.changed:
            self.events.append({"time": round(time.time(), 3), **event})
            self.changed.notify_all()


class Jobs:
    """Runs jobs one after another (the machine's cores go to the stages, not to parallel runs)."""

    def __init__(self) -> None:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="h4lo-job")
        self._ids = itertools.count(1)
        self.jobs: dict[int, Job] = {}
        self._lock = threading.Lock()

    def start(self, session: str, what: str, work: Callable[[Job], dict[str, Any]]) -> Job:
        """Queue ``work(job)``; its return value ends the job as a ``done`` event."""
        with self._lock:
            job = Job(next(self._ids), session, what)
            self.jobs[job.id] = job
        job.emit(kind="queued", what=what)

        def run() -> None:
            job.emit(kind="started")
            try:
                result = work(job)
                job.emit(kind="done", result=result)
            except H4loError as exc:
                job.emit(kind="error", message=str(exc))
            except Exception as exc:  # a bug, not a user mistake: log it whole, show one line
                log.exception("job %s failed", job.id)
                job.emit(kind="error", message=f"internal error: {type(exc).__name__}: {exc}")
            finally:
                with job.changed:
                    job.done = True
                    job.changed.notify_all()

        self._pool.submit(run)
        return job

    def shutdown(self) -> None:
        """Wait for the running job, drop the queued ones."""
        self._pool.shutdown(wait=True, cancel_futures=True)


def progress_events(job: Job) -> Callable[[str], Callable[[int, int], None]]:
    """A progress factory for the pipeline that turns progress into (throttled) job events."""
    def make(stage: str) -> Callable[[int, int], None]:
        last = [0.0]

        def update(done: int, total: int) -> None:
            now = time.monotonic()
            if now - last[0] >= PROGRESS_EVERY_S or done >= total:
                last[0] = now
                job.emit(kind="progress", stage=stage, done=int(done), total=int(total))

        return update

    return make


def run_session_stages(path: Path, config: dict, config_path: Path | None, stages: tuple[str, ...],
                       job: Job) -> dict[str, Any]:
    """What ``h4lo run`` does (up to the last of ``stages``), reporting to ``job``; the report is
    written after a run of every stage, as ``h4lo run`` does."""
    from h4lo.pipeline import STAGES
    import dataclasses

    from h4lo.pipeline import run_pipeline
    from h4lo.report.build import build_report
    from h4lo.session import Session

    session = Session.open(path)
    outcomes = []
    for o in run_pipeline(session, {}, {}, config, config_path, progress_events(job), stages=stages):
        job.emit(kind="stage", **{k: v for k, v in dataclasses.asdict(o).items() if k != "summary"})
        outcomes.append(dataclasses.asdict(o))
    if tuple(stages) != STAGES:
        return {"stages": outcomes}
    report = build_report(path, None)
    return {"stages": outcomes, "report": str(report.relative_to(path))}

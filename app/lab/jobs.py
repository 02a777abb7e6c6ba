"""Headless runs and a small thread-pool job queue for the long ones.

:func:`run_headless` runs a Scenario to its end in short chunks (a few ms
of compute each) so the live sessions' tick thread is never starved: the
compiled kernel holds the GIL while it runs. :class:`JobQueue` runs such
work on a few worker threads, reports progress (0 to 1) and keeps the
latest finished jobs for lookup. With a journal (the run store), every status
change is written down, so a restarted server reports the jobs a crash cut
short as ``interrupted`` (:meth:`JobQueue.adopt`).
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from app.lab.session import RunRecord
from sim.scenario import Scenario
from sim.simulation import Simulation, trace_from_samples
from sim.trace import Trace

log = logging.getLogger("mmlab.jobs")

CHUNK_TARGET_S = 0.004
"""Wall time aimed at per kernel call (s)."""

JobStatus = Literal["queued", "running", "done", "failed", "cancelled", "interrupted"]
"""``interrupted``: the server process ended (crash, kill) while the job was queued or running."""
ACTIVE: tuple[JobStatus, ...] = ("queued", "running")


class JobCancelledError(RuntimeError):
    """The job was cancelled (server shutting down)."""


class JobQueueFullError(RuntimeError):
    """Too many jobs queued or running."""


def run_headless(scenario: Scenario, progress: Callable[[float], None] | None = None,
                 cancel: threading.Event | None = None) -> Trace:
    """Run ``scenario`` from its initial state to the end, in chunks sized to
    ``CHUNK_TARGET_S`` of compute; ``progress(fraction)`` after each chunk.
    Divergence ends the run early (the Trace says so); ``cancel`` raises
    :class:`JobCancelledError`."""
    start = time.perf_counter()
    sim = Simulation(scenario)
    record = RunRecord()
    total = scenario.timing.n_steps
    chunk = 64
    while sim.step_index < total and sim.status == "running":
        if cancel is not None and cancel.is_set():
            raise JobCancelledError("cancelled")
        n = min(chunk, total - sim.step_index)
        t0 = time.perf_counter()
        record.add(sim.advance(n))
        spent = time.perf_counter() - t0
        chunk = max(1, min(20_000, int(n * CHUNK_TARGET_S / max(spent, 1e-6))))
        if progress is not None:
            progress(sim.step_index / total)
        time.sleep(0)  # let the tick thread in
    status = "finished" if sim.status == "running" else sim.status
    return trace_from_samples(scenario, record.samples(), status, sim.t_fail, time.perf_counter() - start, sim._stats)


@dataclass
class Job:
    """One unit of queued work and what became of it."""

    id: str
    name: str
    kind: str = "scenario"
    params: dict[str, Any] | None = None
    """What the job needs to be run again (JSON-ready), journaled with it."""
    status: JobStatus = "queued"
    progress: float = 0.0
    created: float = field(default_factory=time.time)
    started: float | None = None
    finished: float | None = None
    result: dict[str, Any] | None = None
    error: str | None = None
    exception: BaseException | None = field(default=None, repr=False)
    """The exception a failed job raised (not journaled)."""
    done: threading.Event = field(default_factory=threading.Event, repr=False)
    cancel: threading.Event = field(default_factory=threading.Event, repr=False)

    def view(self) -> dict[str, Any]:
        """Plain-data view (times in s since the epoch)."""
        return {"id": self.id, "name": self.name, "status": self.status, "progress": self.progress,
                "created": self.created, "started": self.started, "finished": self.finished,
                "result": self.result, "error": self.error}

    def record(self) -> dict[str, Any]:
        """The journal row: the view without progress, plus kind and params."""
        view = self.view()
        del view["progress"]
        return {**view, "kind": self.kind, "params": self.params}


class JobJournal(Protocol):
    """Where job status changes are written (:class:`app.lab.store.RunStore`)."""

    def save_job(self, job: dict[str, Any]) -> None: ...


class JobQueue:
    """Thread-pool queue; ``fn(job)`` returns the job's result dict.

    ``max_pending`` bounds queued + running jobs; the last ``keep`` jobs stay
    visible after they end. ``journal`` (optional) gets every status change;
    a journal that fails is logged, never raised into the job.
    """

    def __init__(self, workers: int = 1, max_pending: int = 16, keep: int = 200, journal: JobJournal | None = None) -> None:
        self.max_pending = max_pending
        self.keep = keep
        self.journal = journal
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="mmlab-job")
        self._jobs: OrderedDict[str, Job] = OrderedDict()
        self._lock = threading.Lock()
        self._closed = False

    def pending(self) -> int:
        """Jobs queued or running."""
        with self._lock:
            return sum(j.status in ACTIVE for j in self._jobs.values())

    def _journal(self, job: Job) -> None:
        if self.journal is None:
            return
        try:
            self.journal.save_job(job.record())
        except Exception as exc:  # the job goes on; after a crash it may show a stale status
            log.warning("could not journal job %s (%s): %s", job.id, job.status, exc)

    def _register_locked(self, job: Job) -> None:
        self._jobs.pop(job.id, None)
        self._jobs[job.id] = job
        while len(self._jobs) > self.keep:
            oldest = next(iter(self._jobs.values()))
            if oldest.status in ACTIVE:
                break
            self._jobs.popitem(last=False)

    def submit(self, name: str, fn: Callable[[Job], dict[str, Any] | None], kind: str = "scenario",
               params: dict[str, Any] | None = None, job_id: str | None = None) -> Job:
        """Queue ``fn``; raises :class:`JobQueueFullError` when the queue is full or closed.

        ``job_id``: run again under the id of an earlier job that has ended (it replaces that job,
        keeping its creation time)."""
        with self._lock:
            if self._closed:
                raise JobQueueFullError("the server is shutting down")
            if sum(j.status in ACTIVE for j in self._jobs.values()) >= self.max_pending:
                raise JobQueueFullError(f"{self.max_pending} jobs are already queued or running; try again later")
            previous = self._jobs.get(job_id) if job_id is not None else None
            if previous is not None and previous.status in ACTIVE:
                raise ValueError(f"job {job_id} is still {previous.status}")
            job = Job(job_id or uuid.uuid4().hex[:12], name, kind=kind, params=params)
            if previous is not None:
                job.created = previous.created
            self._register_locked(job)
        self._journal(job)
        self._pool.submit(self._run, job, fn)
        return job

    def adopt(self, job: Job) -> None:
        """Make an ended job (e.g. read back from the journal) visible to :meth:`get`; not run."""
        if job.status in ACTIVE:
            raise ValueError(f"job {job.id} is {job.status}: only ended jobs can be adopted")
        job.done.set()
        with self._lock:
            self._register_locked(job)

    def _run(self, job: Job, fn: Callable[[Job], dict[str, Any] | None]) -> None:
        try:
            if job.cancel.is_set():
                raise JobCancelledError("cancelled")
            job.status, job.started = "running", time.time()
            self._journal(job)
            job.result = fn(job)
            job.progress, job.status = 1.0, "done"
        except JobCancelledError:
            job.status, job.error = "cancelled", "cancelled: the server shut down"
        except Exception as exc:  # a job's failure is reported on the job, never raised
            job.status, job.error, job.exception = "failed", f"{type(exc).__name__}: {exc}", exc
        finally:
            job.finished = time.time()
            self._journal(job)
            job.done.set()

    def get(self, job_id: str) -> Job | None:
        with self._lock:
            return self._jobs.get(job_id)

    def shutdown(self) -> None:
        """Cancel queued and running jobs and wait for the workers."""
        with self._lock:
            self._closed = True
            jobs = list(self._jobs.values())
        for job in jobs:
            job.cancel.set()
        self._pool.shutdown(wait=True, cancel_futures=True)
        for job in jobs:  # futures cancelled before they started
            if job.status == "queued":
                job.status, job.error, job.finished = "cancelled", "cancelled: the server shut down", time.time()
                self._journal(job)
                job.done.set()


def job_from_record(row: dict[str, Any], interrupted_error: str) -> Job:
    """A journal row as an ended :class:`Job`; a row still ``queued``/``running`` (its process died) becomes
    ``interrupted`` with ``interrupted_error``."""
    status = row["status"]
    error = row.get("error")
    if status in ACTIVE:
        status, error = "interrupted", interrupted_error
    job = Job(row["id"], row["name"], kind=row.get("kind") or "scenario", params=row.get("params"), status=status,
              created=row["created"], started=row.get("started"), finished=row.get("finished"),
              result=row.get("result"), error=error)
    if status == "done":
        job.progress = 1.0
    return job

"""Headless runs and a fair job queue for the long ones.

:func:`run_headless` runs a Scenario to its end in short chunks (a few ms
of compute each) so the live sessions' tick thread is never starved: the
compiled kernel holds the GIL while it runs. The adaptive integrator's
steps per call are capped (``Simulation.advance(max_steps=...)``), so a
:class:`~app.lab.budget.Deadline` and the cancel flag are checked at least
every fraction of a second however stiff the run; a run over its budget
ends with :class:`OverBudgetError` carrying the trace so far.

:class:`JobQueue` runs such work on a few worker threads, taking the queued
jobs client by client (:class:`~app.lab.fair_queue.FairQueue`: one client's
many jobs delay its own, and no client runs on every worker), reports
progress (0 to 1), cancels on request and keeps the latest finished jobs for
lookup. With a journal (the run store), every status change is written down,
so a restarted server reports the jobs a crash cut short as ``interrupted``
(:meth:`JobQueue.adopt`); on shutdown the running jobs stop at their next
chunk and end ``interrupted`` too.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from app.lab.budget import ADAPTIVE_STEP_CAP, Deadline, OverBudgetError
from app.lab.fair_queue import FairQueue
from app.lab.run_record import RunRecord
from app.lab.spill import SpilledRecord
from app.lab.store import RunStore
from sim.scenario import Scenario
from sim.simulation import Simulation, trace_from_samples
from sim.trace import Trace

log = logging.getLogger("mmlab.jobs")

CHUNK_TARGET_S = 0.004
"""Wall time aimed at per kernel call (s)."""
SHUTDOWN_WAIT_S = 5.0
"""Longest shutdown waits for the running jobs to stop at their next chunk (s)."""
SHUTDOWN_ERROR = "interrupted: the server shut down while the job ran; submit it again"

JobStatus = Literal["queued", "running", "done", "failed", "cancelled", "interrupted"]
"""``interrupted``: the server process ended (crash, kill, shutdown) while the job was queued or running."""
ACTIVE: tuple[JobStatus, ...] = ("queued", "running")


class JobCancelledError(RuntimeError):
    """The job was cancelled (by request, or the server shutting down): see ``Job.cancel_reason``."""


class JobQueueFullError(RuntimeError):
    """Too many jobs queued or running (in all, or of one client)."""


class RunOverBudgetError(OverBudgetError):
    """A headless run passed its budget; ``trace`` is the run so far (status ``cancelled``), or None when it
    went straight to the store (then ``result`` says where)."""

    def __init__(self, message: str, trace: Trace | None) -> None:
        super().__init__(message)
        self.trace = trace
        self.result: dict[str, Any] | None = None
        """What the job shows as its result (the stored run so far), set by whoever stores the trace."""


class _Sink(Protocol):
    def add(self, chunk: dict[str, Any]) -> None: ...


@dataclass
class _Ran:
    """How a headless run ended: status, failure time, wall time (s), integrator stats, and the
    over-budget error if its deadline passed."""

    status: str
    t_fail: float | None
    wall: float
    stats: Any
    over_budget: OverBudgetError | None = None


def _drive(scenario: Scenario, record: _Sink, progress: Callable[[float], None] | None,
           cancel: threading.Event | None, deadline: Deadline | None) -> _Ran:
    """Run ``scenario`` into ``record`` chunk by chunk (see :func:`run_headless`)."""
    start = time.perf_counter()
    sim = Simulation(scenario)
    total = scenario.timing.n_steps
    chunk = 64
    cap = ADAPTIVE_STEP_CAP
    while sim.step_index < total and sim.status == "running":
        if cancel is not None and cancel.is_set():
            raise JobCancelledError("cancelled")
        n = min(chunk, total - sim.step_index)
        t0 = time.perf_counter()
        before = sim.step_index
        record.add(sim.advance(n, max_steps=cap))
        spent = time.perf_counter() - t0
        done = sim.step_index - before
        # a period longer than the cap: the next call gets twice as many steps (up to 8x, so the cancel flag
        # and the deadline are still looked at every second or so)
        cap = ADAPTIVE_STEP_CAP if done else min(2 * cap, 8 * ADAPTIVE_STEP_CAP)
        chunk = max(1, min(20_000, int(max(done, 1) * CHUNK_TARGET_S / max(spent, 1e-6))))
        if progress is not None:
            progress(sim.step_index / total)
        if deadline is not None:
            try:
                deadline.check(sim.step_index / total)
            except OverBudgetError as exc:
                return _Ran("cancelled", None, time.perf_counter() - start, sim._stats, exc)
        time.sleep(0)  # let the tick thread in
    status = "finished" if sim.status == "running" else sim.status
    return _Ran(status, sim.t_fail, time.perf_counter() - start, sim._stats)


def run_headless(scenario: Scenario, progress: Callable[[float], None] | None = None,
                 cancel: threading.Event | None = None, deadline: Deadline | None = None) -> Trace:
    """Run ``scenario`` from its initial state to the end, in chunks sized to
    ``CHUNK_TARGET_S`` of compute; ``progress(fraction)`` after each chunk.
    Divergence ends the run early (the Trace says so); ``cancel`` raises
    :class:`JobCancelledError`; a ``deadline`` passed raises :class:`RunOverBudgetError`
    with the trace so far."""
    record = RunRecord()
    ran = _drive(scenario, record, progress, cancel, deadline)
    trace = trace_from_samples(scenario, record.samples(), ran.status, ran.t_fail, ran.wall, ran.stats)
    if ran.over_budget is not None:
        raise RunOverBudgetError(str(ran.over_budget), trace) from None
    return trace


def run_headless_stored(store: RunStore, scenario: Scenario, progress: Callable[[float], None] | None = None,
                        cancel: threading.Event | None = None, deadline: Deadline | None = None) -> dict[str, Any]:
    """:func:`run_headless`, its samples written to files next to the store as it runs and then into the store
    (:class:`~app.lab.spill.SpilledRecord`): a job's memory stays a few blocks whatever the run's length.
    Returns the stored run (``run_id, status, t_fail, metrics``); over its deadline it raises
    :class:`RunOverBudgetError` whose ``result`` is the run so far, stored."""
    with SpilledRecord(store.path.parent) as record:
        ran = _drive(scenario, record, progress, cancel, deadline)
        record.finish()
        metrics = record.trace(scenario, ran.status, ran.t_fail, ran.wall).metrics()
        run_id = store.add_archive(scenario, ran.status, metrics, record.pack(scenario))
    result = {"run_id": run_id, "status": ran.status, "t_fail": ran.t_fail, "metrics": metrics}
    if ran.over_budget is not None:
        exc = RunOverBudgetError(str(ran.over_budget), None)
        exc.result = result
        raise exc from None
    return result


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
    client: str = ""
    """Who queued it (the fair queue's key; not journaled)."""
    secret: str = field(default_factory=lambda: secrets.token_urlsafe(18), repr=False)
    """Cancels the job (``DELETE /jobs/{id}`` with ``X-Job-Secret``); shown once, when it is queued."""
    done: threading.Event = field(default_factory=threading.Event, repr=False)
    cancel: threading.Event = field(default_factory=threading.Event, repr=False)
    cancel_reason: tuple[JobStatus, str] = ("cancelled", "cancelled")
    """Status and error the job ends with once ``cancel`` is set."""

    def request_cancel(self, status: JobStatus, error: str) -> None:
        """Ask the job to stop at its next chunk, ending ``status`` with ``error``."""
        self.cancel_reason = (status, error)
        self.cancel.set()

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
    """Fair job queue on ``workers`` threads; ``fn(job)`` returns the job's result dict.

    ``max_pending`` bounds queued + running jobs, ``max_per_client`` those of one client; a client runs
    at most ``max(1, workers - 1)`` jobs at once, so with two workers or more one worker is always left
    to the others. The last ``keep`` jobs stay visible after they end. ``journal`` (optional) gets every
    status change; a journal that fails is logged, never raised into the job.
    """

    def __init__(self, workers: int = 1, max_pending: int = 16, keep: int = 200, journal: JobJournal | None = None,
                 max_per_client: int | None = None) -> None:
        self.max_pending = max_pending
        self.max_per_client = max_per_client or max_pending
        self.keep = keep
        self.journal = journal
        self._queue: FairQueue[tuple[Job, Callable[[Job], dict[str, Any] | None]]] = FairQueue(max(1, workers - 1))
        self._jobs: OrderedDict[str, Job] = OrderedDict()
        self._lock = threading.Lock()
        self._closed = False
        self._workers = [threading.Thread(target=self._work, name=f"mmlab-job-{i}", daemon=True) for i in range(workers)]
        for worker in self._workers:
            worker.start()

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
               params: dict[str, Any] | None = None, job_id: str | None = None, client: str = "") -> Job:
        """Queue ``fn`` for ``client``; raises :class:`JobQueueFullError` when the queue (or the client's
        share of it) is full or closed.

        ``job_id``: run again under the id of an earlier job that has ended (it replaces that job,
        keeping its creation time)."""
        with self._lock:
            if self._closed:
                raise JobQueueFullError("the server is shutting down")
            active = [j for j in self._jobs.values() if j.status in ACTIVE]
            if len(active) >= self.max_pending:
                raise JobQueueFullError(f"{self.max_pending} jobs are already queued or running; try again later")
            mine = sum(j.client == client for j in active)
            if mine >= self.max_per_client:
                raise JobQueueFullError(f"you already have {mine} jobs queued or running (the limit per client); "
                                        "wait for one to end or cancel one (DELETE /jobs/{id})")
            previous = self._jobs.get(job_id) if job_id is not None else None
            if previous is not None and previous.status in ACTIVE:
                raise ValueError(f"job {job_id} is still {previous.status}")
            job = Job(job_id or uuid.uuid4().hex[:12], name, kind=kind, params=params, client=client)
            if previous is not None:
                job.created = previous.created
            self._register_locked(job)
        self._journal(job)
        self._queue.put(client, (job, fn))
        return job

    def adopt(self, job: Job) -> None:
        """Make an ended job (e.g. read back from the journal) visible to :meth:`get`; not run."""
        if job.status in ACTIVE:
            raise ValueError(f"job {job.id} is {job.status}: only ended jobs can be adopted")
        job.done.set()
        with self._lock:
            self._register_locked(job)

    def _end_unstarted(self, job: Job, status: JobStatus, error: str) -> None:
        job.status, job.error, job.finished = status, error, time.time()
        self._journal(job)
        job.done.set()

    def cancel(self, job_id: str, error: str = "cancelled: by request") -> Job | None:
        """Cancel a queued job at once, a running one at its next chunk (it ends ``cancelled``); None if unknown."""
        job = self.get(job_id)
        if job is None or job.status not in ACTIVE:
            return job
        job.request_cancel("cancelled", error)
        if self._queue.remove(lambda item: item[0] is job) is not None:
            self._end_unstarted(job, "cancelled", error)
        return job

    def _work(self) -> None:
        while True:
            taken = self._queue.get()
            if taken is None:
                return
            client, (job, fn) = taken
            try:
                self._run(job, fn)
            finally:
                self._queue.done(client)

    def _run(self, job: Job, fn: Callable[[Job], dict[str, Any] | None]) -> None:
        try:
            if job.cancel.is_set():
                raise JobCancelledError("cancelled")
            job.status, job.started = "running", time.time()
            self._journal(job)
            job.result = fn(job)
            job.progress, job.status = 1.0, "done"
        except JobCancelledError:
            job.status, job.error = job.cancel_reason
        except OverBudgetError as exc:
            job.status, job.error = "cancelled", f"cancelled: {exc}"
            job.result = getattr(exc, "result", None)
        except Exception as exc:  # a job's failure is reported on the job, never raised
            job.status, job.error, job.exception = "failed", f"{type(exc).__name__}: {exc}", exc
        finally:
            job.finished = time.time()
            self._journal(job)
            job.done.set()

    def get(self, job_id: str) -> Job | None:
        with self._lock:
            return self._jobs.get(job_id)

    def shutdown(self, wait_s: float = SHUTDOWN_WAIT_S) -> None:
        """Stop: queued jobs and running ones (at their next chunk) end ``interrupted``; waits at most
        ``wait_s`` s for the workers (daemon threads: a stuck one does not hold the process)."""
        with self._lock:
            self._closed = True
            jobs = list(self._jobs.values())
        for job in jobs:
            if job.status in ACTIVE:
                job.request_cancel("interrupted", SHUTDOWN_ERROR)
        for job, _ in self._queue.close():
            self._end_unstarted(job, "interrupted", SHUTDOWN_ERROR)
        end = time.monotonic() + wait_s
        for worker in self._workers:
            worker.join(max(0.0, end - time.monotonic()))
        stuck = [w.name for w in self._workers if w.is_alive()]
        if stuck:
            log.warning("%d job worker(s) still busy at shutdown; leaving them", len(stuck))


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

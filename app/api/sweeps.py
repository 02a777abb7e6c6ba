"""ITAE grid sweeps over REST: queue one axis's (Kp, Kd) tuning, follow it, apply its best gains.

A sweep is :func:`experiments.tuning.tune_axis` run in this process (no
worker processes) as a job of the server's queue, in short chunks so the
live sessions' tick thread gets the GIL between them. Every finished chunk
of candidates is saved in the data folder's ``sweeps.db``
(:class:`experiments.sweep_store.SweepStore`) and the job's status in the run
store's journal, so a sweep cut short by a crash or a shutdown is listed
after a restart as ``interrupted`` (or ``cancelled``) and resumes where it
stopped: automatically at start-up (``Settings.resume_sweeps``) or by
``POST /sweeps/{id}/resume``, without recomputing a saved point. The outcome
(best gains, ITAE, the last round's heat map as PNG) is kept in memory next
to the job and rebuilt from the saved points when needed after a restart.
:func:`~app.lab.sweeps.run_sweep` is shared with the console's tuning folder.
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Path, Request, Response
from pydantic import BaseModel, Field, ValidationError

from app.api.auth import Caller, authorize_session, get_caller
from app.api.dependencies import act, client_key, refuse_if_frozen
from app.api.errors import FiniteJSONRoute, SafeJSONResponse
from app.api.models import ErrorBody, JobStatus, SessionView
from app.lab.budget import Deadline
from app.lab.jobs import Job
from app.lab.session import LiveSession
from app.lab.sweeps import (
    AUTO_RESUME,
    KEEP_OUTCOMES,
    RESUMABLE,
    SWEEP_DB,
    SweepOutcome,
    SweepRequest,
    chunk_size,
    heatmap_png,
    run_sweep,
)
from experiments.executors import Chunk
from experiments.store_errors import StoreError
from experiments.sweep_store import SweepStore
from experiments.tuning import tune_axis
from sim.batch import AxisTuningProblem

log = logging.getLogger("mmlab.sweeps")



# ----- REST -------------------------------------------------------------------------
class SweepAccepted(BaseModel):
    sweep_id: str
    status: str
    status_url: str


class SweepBest(BaseModel):
    """Lowest ITAE over every round (null gains when every candidate diverged)."""

    axis: str
    controller: str
    noise_counts: int
    kp: float | None
    kd: float | None
    itae: float | None = Field(description="rad*s, or m*s for base_linear")
    at_edge: list[str] = Field(description="Gains that ended on the range's upper edge: widen it")
    rounds_done: int
    wall_s: float
    computed: int = Field(description="Candidates simulated by the last run of the sweep")
    reused: int = Field(description="Candidates read back from the sweep store (saved before an interruption)")


class SweepView(JobStatus):
    """A sweep's progress (0 to 1) and, once done, its best gains and heat map."""

    request: SweepRequest
    best: SweepBest | None
    heatmap_url: str | None
    points_stored: int | None = Field(
        description="Candidates saved in the sweep store so far (not recomputed on resume); null if unreadable")
    points_total: int = Field(description="Candidates of all rounds (rounds x points x points)")
    resume_url: str | None = Field(description="POST here to resume an interrupted, cancelled or failed sweep")


@dataclass
class _Record:
    request: SweepRequest
    outcome: SweepOutcome | None = None
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)


_registry_lock = threading.Lock()


def _records_of(state: Any) -> OrderedDict[str, _Record]:
    """An app's sweeps by job id (created on first use); ``state`` is ``app.state``."""
    with _registry_lock:
        records = getattr(state, "sweep_records", None)
        if records is None:
            records = state.sweep_records = OrderedDict()
        return records


def _records(request: Request) -> OrderedDict[str, _Record]:
    return _records_of(request.app.state)


def _sweep(request: Request, sweep_id: str) -> tuple[Job, _Record]:
    job = request.app.state.jobs.get(sweep_id)
    record = _records(request).get(sweep_id)
    if job is None or record is None:
        raise HTTPException(404, f"no sweep {sweep_id!r} (unknown, or dropped from the job list)")
    return job, record


def _db_path(state: Any) -> FilePath:
    return state.settings.data_dir / SWEEP_DB


def _open_store(state: Any) -> SweepStore:
    return SweepStore(_db_path(state), busy_timeout=state.settings.store_timeout)


def _total(request: SweepRequest) -> int:
    return request.rounds * request.points * request.points


def _stored(state: Any, request: SweepRequest) -> int | None:
    """Points of this request's spec in the sweep store (None if the store cannot be read)."""
    try:
        with _open_store(state) as store:
            sweep_id = store.find_sweep(request.spec().model_dump(mode="json"))
            return 0 if sweep_id is None else store.count(sweep_id)
    except StoreError as exc:
        log.warning("%s", exc)
        return None


class _StoredOnly:
    """Executor that computes nothing: rebuilding a finished sweep must find every point in the store."""

    name = "stored-only"

    def run(self, problem: AxisTuningProblem, chunks: Sequence[Chunk]) -> Iterator[tuple[int, Any, float]]:
        if chunks:
            raise LookupError(f"{sum(c[0].size for c in chunks)} points are missing from the sweep store")
        yield from ()

    def close(self) -> None:
        pass


def _outcome(state: Any, job: Job, record: _Record) -> SweepOutcome | None:
    """The outcome of a done sweep; after a restart, rebuilt once from the saved points (nothing recomputed)."""
    if job.status != "done":
        return None
    with record.lock:
        if record.outcome is None:
            spec = record.request.spec()
            try:
                with _open_store(state) as store:
                    result = tune_axis(spec, _StoredOnly(), store, chunk_size=chunk_size(spec))
            except LookupError as exc:
                raise HTTPException(409, f"sweep {job.id}: {exc}; resume it to compute them again") from None
            record.outcome = SweepOutcome(result, heatmap_png(result))
        return record.outcome


def _submit(state: Any, record: _Record, job_id: str | None = None, client: str = "") -> Job:
    """Queue the sweep of ``record`` for ``client`` (``job_id``: resume that sweep under its id); it ends
    ``cancelled: over budget`` past ``Settings.job_cpu_s`` CPU s (its saved points resume)."""
    spec = record.request.spec()
    cpu_s = state.settings.job_cpu_s

    def work(job: Job) -> None:
        deadline = Deadline(cpu_s)

        def progress(fraction: float) -> None:
            job.progress = fraction
            deadline.check(fraction)

        with _open_store(state) as store:
            record.outcome = run_sweep(spec, progress, job.cancel, store)
        # Nothing in job.result: GET /jobs/{id} shows only scenario results; GET /sweeps/{id} shows this one.

    job = state.jobs.submit(f"sweep {spec.axis} {spec.controller}", work, kind="sweep",
                            params=record.request.model_dump(mode="json"), job_id=job_id, client=client)
    records = _records_of(state)
    with _registry_lock:
        records.pop(job.id, None)
        records[job.id] = record
        while len(records) > KEEP_OUTCOMES:
            records.popitem(last=False)
    return job


def restore_sweep(state: Any, job: Job, resume: bool) -> bool:
    """Register a sweep job read back from the journal (``job.params``: its request); resume it when ``resume``
    and it was cut short (:data:`AUTO_RESUME`). True if it was queued again. ``state`` is ``app.state``."""
    try:
        request = SweepRequest.model_validate(job.params or {})
    except ValidationError:
        log.warning("sweep %s: its stored request is no longer valid; not restored", job.id)
        return False
    record = _Record(request)
    stored = _stored(state, request)
    if stored is not None:
        job.progress = min(1.0, stored / _total(request)) if job.status != "done" else 1.0
    if job.status == "interrupted":
        saved = f"{stored} of {_total(request)} candidates" if stored is not None else "the candidates"
        job.error = f"interrupted: the server stopped while the sweep ran; {saved} saved before are not recomputed on resume"
    state.jobs.adopt(job)
    records = _records_of(state)
    with _registry_lock:
        records[job.id] = record
    if resume and job.status in AUTO_RESUME:
        try:
            _submit(state, record, job.id)
        except Exception as exc:  # the queue is full: it stays resumable by hand
            log.warning("sweep %s not resumed: %s", job.id, exc)
            return False
        log.info("sweep %s resumed (%s candidates already saved)", job.id, stored)
        return True
    return False


ERRORS: dict[int | str, dict[str, Any]] = {code: {"model": ErrorBody} for code in (401, 403, 404, 409, 422, 503, 507)}
SweepId = Annotated[str, Path(max_length=64, description="Sweep id (from POST /sweeps)")]

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS, tags=["sweeps"])


def _accepted(job: Job) -> Response:
    accepted = SweepAccepted(sweep_id=job.id, status=job.status, status_url=f"/sweeps/{job.id}")
    return SafeJSONResponse(accepted.model_dump(), status_code=202, headers={"Location": accepted.status_url})


@router.post("/sweeps", status_code=202, response_model=SweepAccepted)
def start_sweep(request: Request, body: SweepRequest, caller: Annotated[Caller, Depends(get_caller)]) -> Response:
    """Queue an ITAE grid sweep of one axis; poll ``status_url``."""
    return _accepted(_submit(request.app.state, _Record(body), client=client_key(request, caller)))


@router.post("/sweeps/{sweep_id}/resume", status_code=202, response_model=SweepAccepted)
def resume_sweep(request: Request, sweep_id: SweepId, caller: Annotated[Caller, Depends(get_caller)]) -> Response:
    """Queue an interrupted, cancelled or failed sweep again under its id; saved points are not recomputed."""
    job, record = _sweep(request, sweep_id)
    if job.status not in RESUMABLE:
        raise HTTPException(409, f"sweep {sweep_id} is {job.status}; only an interrupted, cancelled or failed sweep resumes")
    try:
        resumed = _submit(request.app.state, record, job.id, client=client_key(request, caller))
    except ValueError as exc:  # resumed by another request meanwhile
        raise HTTPException(409, f"sweep {sweep_id}: {exc}") from None
    return _accepted(resumed)


@router.get("/sweeps/{sweep_id}", response_model=SweepView)
def get_sweep(request: Request, sweep_id: SweepId) -> SweepView:
    """Status and progress; best gains, ITAE and ``heatmap_url`` once done; ``resume_url`` when it can resume."""
    state = request.app.state
    job, record = _sweep(request, sweep_id)
    outcome = _outcome(state, job, record)
    return SweepView(id=job.id, status=job.status, progress=job.progress, created=job.created, started=job.started,
                     finished=job.finished, error=job.error, request=record.request,
                     best=SweepBest(**outcome.best()) if outcome else None,
                     heatmap_url=f"/sweeps/{job.id}/heatmap.png" if outcome else None,
                     points_stored=_stored(state, record.request), points_total=_total(record.request),
                     resume_url=f"/sweeps/{job.id}/resume" if job.status in RESUMABLE else None)


@router.get("/sweeps/{sweep_id}/heatmap.png", response_class=Response,
            responses={200: {"content": {"image/png": {}}, "description": "The last round's ITAE heat map"}})
def get_sweep_heatmap(request: Request, sweep_id: SweepId) -> Response:
    job, record = _sweep(request, sweep_id)
    outcome = _outcome(request.app.state, job, record)
    if outcome is None:
        raise HTTPException(409, f"sweep {sweep_id} is {job.status}; the heat map comes when it is done")
    return Response(outcome.png, media_type="image/png")


@router.post("/sessions/{session_id}/gains/from-sweep/{sweep_id}", response_model=SessionView, tags=["sessions"])
def apply_sweep_gains(request: Request, session_id: Annotated[str, Path(max_length=64)], sweep_id: SweepId,
                      caller: Annotated[Caller, Depends(get_caller)]) -> SessionView:
    """Set the swept axis's gains of a session to the sweep's best (session secret or instructor)."""
    session: LiveSession | None = request.app.state.manager.get(session_id)
    if session is None:
        raise HTTPException(404, f"no session {session_id!r} (closed, or freed after being idle)")
    authorize_session(session, caller)
    refuse_if_frozen(request, caller)
    job, record = _sweep(request, sweep_id)
    outcome = _outcome(request.app.state, job, record)
    if outcome is None:
        raise HTTPException(409, f"sweep {sweep_id} is {job.status}; apply its gains once it is done")
    if not outcome.found:
        raise HTTPException(409, f"sweep {sweep_id} found no stable gains: every candidate diverged")
    best = outcome.best()
    return act(request, session, lambda: session.set_gains({best["axis"]: {"kp": best["kp"], "kd": best["kd"]}}), conflict=True)

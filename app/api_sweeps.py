"""ITAE grid sweeps over REST: queue one axis's (Kp, Kd) tuning, follow it, apply its best gains.

A sweep is :func:`experiments.tuning.tune_axis` run in this process (no
worker processes) as a job of the server's queue, in short chunks so the
live sessions' tick thread gets the GIL between them. Its outcome (best
gains, ITAE, the last round's heat map as PNG) is kept in memory next to the
job, for as long as the queue keeps the job. :func:`run_sweep` is shared with
the console's tuning folder.
"""

from __future__ import annotations

import math
import tempfile
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, HTTPException, Path, Request, Response
from pydantic import BaseModel, ConfigDict, Field

from app.api_errors import FiniteJSONRoute, SafeJSONResponse
from app.api_models import ErrorBody, SessionView
from app.auth import Caller, authorize_session, get_caller
from app.jobs import Job, JobCancelledError
from app.session import LiveSession
from experiments.executors import InlineExecutor
from experiments.tuning import NOISE_COUNTS, Gain, TuningResult, TuningSpec, tune_axis

MAX_SWEEP_POINTS = 100
"""Largest grid side (points x points per round) the server runs."""
MAX_SWEEP_ROUNDS = 5
MAX_SWEEP_DURATION_S = 60.0
SIMULATED_S_PER_CHUNK = 640.0
"""Simulated seconds per chunk (about 30 ms of compute at 1 kHz): the GIL is free between chunks."""
KEEP_OUTCOMES = 200

TuningAxis = TuningSpec.model_fields["axis"].annotation


class SweepRequest(BaseModel):
    """One axis's ITAE grid: ``points`` x ``points`` gains over the ranges, narrowed ``rounds - 1`` times."""

    model_config = ConfigDict(extra="forbid")

    axis: TuningAxis  # type: ignore[valid-type]
    controller: Literal["pd", "ctp"] = "pd"
    noise: bool = Field(default=False, description=f"Encoder noise of {NOISE_COUNTS} counts (thesis 3.4)")
    kp_min: Gain = 0.0
    kp_max: Gain = 10_000.0
    kd_min: Gain = 0.0
    kd_max: Gain = 10_000.0
    points: Annotated[int, Field(ge=2, le=MAX_SWEEP_POINTS)] = 20
    rounds: Annotated[int, Field(ge=1, le=MAX_SWEEP_ROUNDS)] = 2
    duration: Annotated[float, Field(gt=0.0, le=MAX_SWEEP_DURATION_S, allow_inf_nan=False)] = Field(
        default=20.0, description="Simulated seconds per candidate (1 kHz)")

    def spec(self) -> TuningSpec:
        """The tuning spec; raises ``ValidationError`` naming the field (e.g. an empty range)."""
        return TuningSpec(axis=self.axis, controller=self.controller, kp_min=self.kp_min, kp_max=self.kp_max,
                          kd_min=self.kd_min, kd_max=self.kd_max, kp_points=self.points, kd_points=self.points,
                          rounds=self.rounds, duration=self.duration, noise_counts=NOISE_COUNTS if self.noise else 0)


@dataclass
class SweepOutcome:
    """Best point over every round and the last round's heat map."""

    result: TuningResult
    png: bytes

    @property
    def found(self) -> bool:
        """Whether some candidate did not diverge."""
        return math.isfinite(self.result.best_itae)

    def best(self) -> dict[str, Any]:
        r = self.result
        return {"axis": r.spec.axis, "controller": r.spec.controller, "noise_counts": r.spec.noise_counts,
                "kp": r.best_kp if self.found else None, "kd": r.best_kd if self.found else None,
                "itae": r.best_itae if self.found else None, "at_edge": r.at_edge if self.found else [],
                "rounds_done": len(r.rounds), "wall_s": r.wall_s}


def chunk_size(spec: TuningSpec) -> int:
    """Candidates per chunk: about ``SIMULATED_S_PER_CHUNK`` simulated seconds, 4 to 256."""
    return max(4, min(256, round(SIMULATED_S_PER_CHUNK / spec.duration * 1000.0 / spec.rate_hz)))


def heatmap_png(result: TuningResult) -> bytes:
    """PNG of the last round's ITAE surface with the best point marked."""
    from experiments.heatmaps import itae_heatmap

    s, last = result.spec, result.rounds[-1]
    label = "PD" if s.controller == "pd" else "CTP"
    noise = f", noise {s.noise_counts} counts" if s.noise_counts else ""
    best = (result.best_kp, result.best_kd, result.best_itae) if math.isfinite(result.best_itae) else None
    with tempfile.TemporaryDirectory(prefix="mmlab-heatmap-") as tmp:
        path = itae_heatmap(last.kp, last.kd, last.itae, FilePath(tmp) / "heatmap.png", best=best,
                            title=f"ITAE, {label}, {s.axis}{noise}: round {last.index + 1} of {len(result.rounds)}",
                            units="m*s" if s.axis == "base_linear" else "rad*s")
        return path.read_bytes()


def run_sweep(spec: TuningSpec, progress: Callable[[float], None] | None = None,
              cancel: threading.Event | None = None) -> SweepOutcome:
    """Tune in this thread, ``progress(fraction)`` after every chunk; ``cancel`` raises ``JobCancelledError``."""
    total = spec.rounds * spec.kp_points * spec.kd_points
    done = 0

    def on_points(n: int) -> None:
        nonlocal done
        if cancel is not None and cancel.is_set():
            raise JobCancelledError("cancelled")
        done += n
        if progress is not None:
            progress(min(1.0, done / total))

    result = tune_axis(spec, InlineExecutor(), chunk_size=chunk_size(spec), on_points=on_points)
    outcome = SweepOutcome(result, heatmap_png(result))
    if progress is not None:
        progress(1.0)
    return outcome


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


class SweepView(BaseModel):
    """A sweep's progress (0 to 1) and, once done, its best gains and heat map."""

    id: str
    status: str
    progress: float
    created: float
    started: float | None
    finished: float | None
    error: str | None
    request: SweepRequest
    best: SweepBest | None
    heatmap_url: str | None


@dataclass
class _Record:
    request: SweepRequest
    outcome: SweepOutcome | None = None


_registry_lock = threading.Lock()


def _records(request: Request) -> OrderedDict[str, _Record]:
    """This app's sweeps by job id (created on first use)."""
    state = request.app.state
    with _registry_lock:
        records = getattr(state, "sweep_records", None)
        if records is None:
            records = state.sweep_records = OrderedDict()
        return records


def _sweep(request: Request, sweep_id: str) -> tuple[Job, _Record]:
    job = request.app.state.jobs.get(sweep_id)
    record = _records(request).get(sweep_id)
    if job is None or record is None:
        raise HTTPException(404, f"no sweep {sweep_id!r} (unknown, or dropped from the job list)")
    return job, record


ERRORS: dict[int | str, dict[str, Any]] = {code: {"model": ErrorBody} for code in (401, 403, 404, 409, 422, 503)}
SweepId = Annotated[str, Path(max_length=64, description="Sweep id (from POST /sweeps)")]

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS, tags=["sweeps"])


@router.post("/sweeps", status_code=202, response_model=SweepAccepted)
def start_sweep(request: Request, body: SweepRequest) -> Response:
    """Queue an ITAE grid sweep of one axis; poll ``status_url``."""
    spec = body.spec()
    record = _Record(body)

    def work(job: Job) -> None:
        def progress(fraction: float) -> None:
            job.progress = fraction

        record.outcome = run_sweep(spec, progress, job.cancel)
        # Nothing in job.result: GET /jobs/{id} shows only scenario results; GET /sweeps/{id} shows this one.

    job = request.app.state.jobs.submit(f"sweep {spec.axis} {spec.controller}", work)
    records = _records(request)
    with _registry_lock:
        records[job.id] = record
        while len(records) > KEEP_OUTCOMES:
            records.popitem(last=False)
    accepted = SweepAccepted(sweep_id=job.id, status=job.status, status_url=f"/sweeps/{job.id}")
    return SafeJSONResponse(accepted.model_dump(), status_code=202, headers={"Location": accepted.status_url})


@router.get("/sweeps/{sweep_id}", response_model=SweepView)
def get_sweep(request: Request, sweep_id: SweepId) -> SweepView:
    """Status and progress; best gains, ITAE and ``heatmap_url`` once done."""
    job, record = _sweep(request, sweep_id)
    outcome = record.outcome if job.status == "done" else None
    return SweepView(id=job.id, status=job.status, progress=job.progress, created=job.created, started=job.started,
                     finished=job.finished, error=job.error, request=record.request,
                     best=SweepBest(**outcome.best()) if outcome else None,
                     heatmap_url=f"/sweeps/{job.id}/heatmap.png" if outcome else None)


@router.get("/sweeps/{sweep_id}/heatmap.png", response_class=Response,
            responses={200: {"content": {"image/png": {}}, "description": "The last round's ITAE heat map"}})
def get_sweep_heatmap(request: Request, sweep_id: SweepId) -> Response:
    job, record = _sweep(request, sweep_id)
    if job.status != "done" or record.outcome is None:
        raise HTTPException(409, f"sweep {sweep_id} is {job.status}; the heat map comes when it is done")
    return Response(record.outcome.png, media_type="image/png")


@router.post("/sessions/{session_id}/gains/from-sweep/{sweep_id}", response_model=SessionView, tags=["sessions"])
def apply_sweep_gains(request: Request, session_id: Annotated[str, Path(max_length=64)], sweep_id: SweepId,
                      caller: Annotated[Caller, Depends(get_caller)]) -> SessionView:
    """Set the swept axis's gains of a session to the sweep's best (session secret or instructor)."""
    from app import api

    session: LiveSession | None = request.app.state.manager.get(session_id)
    if session is None:
        raise HTTPException(404, f"no session {session_id!r} (closed, or freed after being idle)")
    authorize_session(session, caller)
    job, record = _sweep(request, sweep_id)
    if job.status != "done" or record.outcome is None:
        raise HTTPException(409, f"sweep {sweep_id} is {job.status}; apply its gains once it is done")
    if not record.outcome.found:
        raise HTTPException(409, f"sweep {sweep_id} found no stable gains: every candidate diverged")
    best = record.outcome.best()
    return api._act(request, session, lambda: session.set_gains({best["axis"]: {"kp": best["kp"], "kd": best["kd"]}}))

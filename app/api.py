"""REST API (OpenAPI at /docs): live sessions, headless scenario runs, stored runs.

Every session action calls the same :class:`~app.session.LiveSession` the
browser console shows, so a change made here appears live in that tab (the
console refreshes on ``session.version``). Nothing here computes physics.
Session locks are taken with a timeout (``Settings.lock_timeout``) and long
advances are cut into short slices, so no request holds a session (or the
tick thread) for long.

The quick session actions (snapshot, gains, disturbances, run/pause, ...; all
well under a millisecond) of a simulated session run on the event loop when
the session's lock is free, which it is but for the ~1 ms of each tick; when
it is busy, and always for a session on the robots (whose actions wait on
them), they run in a worker thread instead, so the loop never blocks. Credentials and
the session lookup are checked on the loop too: no thread hop per request.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Annotated, Any, TypeVar

from fastapi import APIRouter, Body, Depends, HTTPException, Path, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import PlainTextResponse

from app.api_errors import FiniteJSONRoute, SafeJSONResponse
from app.api_models import (
    AdvanceRequest,
    ControllerChange,
    DisturbanceApplied,
    ErrorBody,
    Health,
    JobAccepted,
    JobView,
    RunSummaryOut,
    ScenarioInfo,
    ScenarioRunResult,
    SessionCreate,
    SessionCreated,
    SessionSummary,
    SessionView,
    SpeedChange,
    Stability,
    ValidationTestInfo,
)
from app.api_sweeps import router as sweeps_router
from app.auth import Caller, authorize_session, get_caller, require_instructor
from app.jobs import Job, run_headless
from app.session import MAX_RUN_S, LiveSession, SessionError, SessionManager
from app.store import RunStore, StoreError
from sim.axes import BODIES
from sim.scenario import DisturbanceSpec, Gains, ReferenceSpec, Scenario, SensorSpec, scenario_json_schema

ADVANCE_SLICE_S = 0.5
"""Simulated seconds per locked slice of POST /advance."""
LIVE_MAX_STEPS_PER_S = 10_000
"""Integrator steps per simulated second a live session may take (rate_hz x substeps): the one tick
thread runs every session in real time, so one heavy session must not stall the others."""

ERRORS: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorBody} for code in (401, 403, 404, 409, 422, 503)
}

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS)

CallerDep = Annotated[Caller, Depends(get_caller)]

SessionId = Annotated[str, Path(max_length=64, description="Session id (from POST /sessions)")]


# ----- plumbing -------------------------------------------------------------
def _manager(request: Request) -> SessionManager:
    return request.app.state.manager


def _store(request: Request) -> RunStore:
    return request.app.state.store


def console_port(state: Any) -> int | None:
    """The console's port now (a console process started again may have had to take another one)."""
    port = getattr(state.console, "port", None)
    return port if isinstance(port, int) else state.viser_port


def _console_url(request: Request) -> str | None:
    port = console_port(request.app.state)
    if port is None:
        return None
    host = request.url.hostname or request.app.state.settings.host
    return f"http://{host}:{port}"


@contextmanager
def _locked(request: Request, session: LiveSession) -> Iterator[None]:
    """Hold the session's lock, waiting at most ``lock_timeout`` s (503 otherwise)."""
    if not session.lock.acquire(timeout=request.app.state.settings.lock_timeout):
        raise HTTPException(503, f"session {session.id} is busy; try again", headers={"Retry-After": "1"})
    try:
        yield
    finally:
        session.lock.release()


async def _session(request: Request, session_id: SessionId, caller: CallerDep) -> LiveSession:
    """The session named in the path, if the caller may act on it (on the event loop: a dict lookup, no waiting)."""
    session = _manager(request).get(session_id)
    if session is None:
        raise HTTPException(404, f"no session {session_id!r} (closed, or freed after being idle)")
    authorize_session(session, caller)
    return session


SessionDep = Annotated[LiveSession, Depends(_session)]
InstructorDep = Annotated[Caller, Depends(require_instructor)]


def _check_live(scenario: Scenario | None) -> None:
    """Refuse (422) a configuration a live session cannot run in real time."""
    if scenario is None:
        return
    timing = scenario.timing
    if timing.control == "continuous" and timing.integrator == "ros2":
        raise SessionError("timing.integrator: a live session cannot use the adaptive 'ros2' integrator (its cost per "
                           "simulated second is unbounded); use 'radau', or POST /scenarios/run")
    steps = timing.rate_hz * timing.substeps
    if steps > LIVE_MAX_STEPS_PER_S:
        raise SessionError(f"timing.substeps: rate_hz x substeps = {steps:g} integrator steps per simulated second, more "
                           f"than a live session runs in real time ({LIVE_MAX_STEPS_PER_S}); lower them, or POST /scenarios/run")


def _summary(session: LiveSession) -> dict[str, Any]:
    return {"id": session.id, "owner": session.owner, "status": session.status, "t": float(session.sim.t),
            "duration": session.scenario.timing.duration, "model": session.scenario.model,
            "controller": session.scenario.controller.kind, "test": session.test_name, "speed": session.speed,
            "created": session.created, "last_active": session.last_active, "version": session.version,
            "message": session.message}


T = TypeVar("T")


async def _under_lock(request: Request, session: LiveSession, call: Callable[[], T]) -> T:
    """``call()`` holding the session's lock: on the event loop if the session's actions never
    block and its lock is free, else from a worker thread that waits for the lock at most
    ``lock_timeout`` s (503 then). A session on the robots always takes the worker thread."""
    if not getattr(session, "actions_block", True) and session.lock.acquire(blocking=False):
        try:
            return call()
        finally:
            session.lock.release()

    def wait_then_call() -> T:
        with _locked(request, session):
            return call()

    return await run_in_threadpool(wait_then_call)


def _view_held(session: LiveSession) -> SessionView:
    """The session's view; the caller holds its lock."""
    return SessionView(**_summary(session), snapshot=session.snapshot(), scenario=session.scenario,
                       results=list(session.results))


def _view(request: Request, session: LiveSession) -> SessionView:
    """The session's view, from a worker thread."""
    with _locked(request, session):
        return _view_held(session)


def _acted(session: LiveSession, action: Callable[[], Any], conflict: bool) -> Callable[[], SessionView]:
    """``action`` then the view, in one hold of the lock; SessionError -> 409 if ``conflict`` else 422."""
    def act() -> SessionView:
        try:
            action()
        except SessionError as exc:
            if conflict:
                raise HTTPException(409, str(exc)) from None
            raise
        return _view_held(session)

    return act


def _act(request: Request, session: LiveSession, action: Callable[[], Any], conflict: bool = False) -> SessionView:
    """:func:`_acted` from a worker thread."""
    with _locked(request, session):
        return _acted(session, action, conflict)()


async def _act_async(request: Request, session: LiveSession, action: Callable[[], Any], conflict: bool = False) -> SessionView:
    """:func:`_acted` on the event loop when the lock is free (see :func:`_under_lock`)."""
    return await _under_lock(request, session, _acted(session, action, conflict))


# ----- sessions ---------------------------------------------------------------
@router.post("/sessions", response_model=SessionCreated, status_code=201, tags=["sessions"])
def create_session(request: Request, caller: CallerDep, body: SessionCreate | None = None) -> SessionCreated:
    """Open a live session (503 when the lab is full). Keep the secret: every action needs it."""
    body = body or SessionCreate()
    scenario = body.scenario
    _check_live(scenario)
    if body.test is not None:
        from experiments.validation import get_test

        try:
            scenario = get_test(body.test).scenario()
        except KeyError as exc:
            raise SessionError(f"test: {exc.args[0]}") from None
    session = _manager(request).create(scenario, owner="instructor" if caller.instructor else "api")
    if body.test is not None:
        session.load(session.scenario, test_name=body.test)
    return SessionCreated(id=session.id, secret=session.secret, console_url=_console_url(request),
                          session=_view(request, session))


@router.get("/sessions", response_model=list[SessionSummary], tags=["sessions"])
def list_sessions(request: Request, caller: CallerDep) -> list[dict[str, Any]]:
    """Instructor: every session. Student: the sessions whose secrets they send."""
    if caller.anonymous:
        raise HTTPException(401, "send your session's X-Session-Secret (or the instructor token) to list sessions")
    return [_summary(s) for s in _manager(request).list() if caller.opens(s)]


@router.get("/sessions/{session_id}", response_model=SessionView, tags=["sessions"])
async def get_session(request: Request, session: SessionDep) -> SessionView:
    """Live snapshot and current configuration."""
    return await _under_lock(request, session, lambda: _view_held(session))


@router.delete("/sessions/{session_id}", tags=["sessions"])
def delete_session(request: Request, session: SessionDep) -> dict[str, str]:
    """Close the session (its browser tab shows it as expired)."""
    with _locked(request, session):
        _manager(request).delete(session.id)
        session.pause()
    return {"deleted": session.id}


@router.put("/sessions/{session_id}/scenario", response_model=SessionView, tags=["sessions"])
def load_scenario(request: Request, body: Scenario, session: SessionDep) -> SessionView:
    """Replace the whole configuration and reset (a live run lasts at most 300 s).

    In a worker thread: a model not used before is built here (tens of ms), not on the event loop."""
    _check_live(body)
    return _act(request, session, lambda: session.load(body))


@router.put("/sessions/{session_id}/controller", response_model=SessionView, tags=["sessions"])
async def set_controller(request: Request, body: ControllerChange, session: SessionDep) -> SessionView:
    """Switch controller kind from the next control period on."""
    return await _act_async(request, session, lambda: session.set_controller(body.kind))


@router.put("/sessions/{session_id}/gains", response_model=SessionView, tags=["sessions"])
async def set_gains(request: Request, body: Annotated[dict[str, Gains], Body(min_length=1, examples=[{"waist": {"kp": 100, "kd": 10}}])],
                    session: SessionDep) -> SessionView:
    """Change the gains of some axes: ``{axis: {kp, kd}}`` (0 to 1e7)."""
    return await _act_async(request, session, lambda: session.set_gains(body))


@router.put("/sessions/{session_id}/reference/{axis}", response_model=SessionView, tags=["sessions"])
async def set_reference(request: Request, axis: Annotated[str, Path(max_length=40)], body: ReferenceSpec,
                        session: SessionDep) -> SessionView:
    """Replace one axis's reference (its times are run times, s)."""
    if axis not in session.axes:
        raise SessionError(f"axis: unknown axis {axis!r} for model '{session.scenario.model}'; choose from {', '.join(session.axes)}")
    return await _act_async(request, session, lambda: session.set_reference(axis, body))


@router.put("/sessions/{session_id}/sensor", response_model=SessionView, tags=["sessions"])
async def set_sensor(request: Request, body: SensorSpec, session: SessionDep) -> SessionView:
    """Ideal sensors, or encoders with ``noise_counts`` of error."""
    return await _act_async(request, session, lambda: session.set_sensor(body))


@router.put("/sessions/{session_id}/speed", response_model=SessionView, tags=["sessions"])
async def set_speed(request: Request, body: SpeedChange, session: SessionDep) -> SessionView:
    """Simulated seconds per wall second (0.25 to 4)."""
    return await _act_async(request, session, lambda: session.set_speed(body.speed))


@router.post("/sessions/{session_id}/disturbances", response_model=DisturbanceApplied, tags=["sessions"])
async def apply_disturbance(request: Request, body: DisturbanceSpec, session: SessionDep,
                            start_in: Annotated[float, Query(ge=0.0, le=60.0, allow_inf_nan=False,
                                                             description="Delay before the pulse starts (s)")] = 0.0
                            ) -> DisturbanceApplied:
    """Apply a pulse now (or ``start_in`` s from now); its width is ``t1 - t0`` (s)."""
    model = session.scenario.model
    if body.kind == "axis" and body.axis not in session.axes:
        raise SessionError(f"axis: unknown axis {body.axis!r} for model '{model}'; choose from {', '.join(session.axes)}")
    if body.kind == "body" and body.body not in BODIES[model]:
        raise SessionError(f"body: unknown body {body.body!r} for model '{model}'; choose from {', '.join(BODIES[model])}")
    if body.t1 - body.t0 > MAX_RUN_S:
        raise SessionError(f"t1: the pulse would last {body.t1 - body.t0:g} s (t1 - t0), longer than a live run ({MAX_RUN_S:g} s)")
    def place() -> DisturbanceApplied:
        placed = session.apply_disturbance(body, start_in)
        return DisturbanceApplied(placed=placed.model_dump(), session=_view_held(session))

    return await _under_lock(request, session, place)


@router.post("/sessions/{session_id}/run", response_model=SessionView, tags=["sessions"])
async def run_session(request: Request, session: SessionDep) -> SessionView:
    """Start or resume at the session's speed (409 once finished: reset first)."""
    return await _act_async(request, session, session.run, conflict=True)


@router.post("/sessions/{session_id}/pause", response_model=SessionView, tags=["sessions"])
async def pause_session(request: Request, session: SessionDep) -> SessionView:
    return await _act_async(request, session, session.pause, conflict=True)


@router.post("/sessions/{session_id}/reset", response_model=SessionView, tags=["sessions"])
async def reset_session(request: Request, session: SessionDep) -> SessionView:
    """Back to the initial state of the current configuration."""
    return await _act_async(request, session, session.reset, conflict=True)


@router.post("/sessions/{session_id}/tests/{name}", response_model=SessionView, tags=["sessions"])
def start_test(request: Request, name: Annotated[str, Path(max_length=100)], session: SessionDep) -> SessionView:
    """Load a validation test (GET /validation-tests) and run it live."""
    from experiments.validation import get_test

    try:
        get_test(name)
    except KeyError as exc:
        raise SessionError(f"name: {exc.args[0]}") from None
    return _act(request, session, lambda: session.start_test(name))


@router.post("/sessions/{session_id}/advance", response_model=SessionView, tags=["sessions"])
def advance_session(request: Request, body: AdvanceRequest, session: SessionDep) -> SessionView:
    """Run ``seconds`` of simulated time now (for scripts); stops at the end of the run."""
    remaining = body.seconds
    while remaining > 1e-12:
        step = min(ADVANCE_SLICE_S, remaining)
        with _locked(request, session):
            if session.status in ("finished", "diverged"):
                if remaining < body.seconds:
                    break
                raise HTTPException(409, f"the run has {session.status}; reset the session first")
            try:
                session.advance_now(step)
            except SessionError as exc:
                raise HTTPException(409, str(exc)) from None
        remaining -= step
        time.sleep(0)
    return _view(request, session)


@router.get("/sessions/{session_id}/stability", response_model=Stability, tags=["sessions"])
async def session_stability(request: Request, session: SessionDep) -> dict[str, Any]:
    """Whether the discrete loop holds the current gains (linearised check, a warning not a proof)."""
    return await _under_lock(request, session, session.stability)


# ----- headless scenarios -------------------------------------------------------
def _scenario_job(store: RunStore, scenario: Scenario) -> Callable[[Job], dict[str, Any]]:
    def work(job: Job) -> dict[str, Any]:
        def progress(fraction: float) -> None:
            job.progress = fraction

        trace = run_headless(scenario, progress, job.cancel)
        run_id = store.add(trace, None, [])
        return {"run_id": run_id, "status": trace.status, "t_fail": trace.t_fail, "metrics": trace.metrics(),
                "result_url": f"/runs/{run_id}"}

    return work


@router.post("/scenarios/run", response_model=ScenarioRunResult, tags=["scenarios"],
             responses={202: {"model": JobAccepted, "description": "Queued as a job"}})
def run_scenario_endpoint(request: Request, scenario: Scenario, background: Annotated[
        bool, Query(description="Always queue as a job")] = False) -> Response | ScenarioRunResult:
    """Run a Scenario headless. Short runs (duration x rate up to ``sync_max_samples``) answer
    with metrics and run id; longer ones (or slower than ``sync_timeout`` s) answer 202 with a job."""
    settings = request.app.state.settings
    job = request.app.state.jobs.submit(scenario.name, _scenario_job(_store(request), scenario))
    if not background and scenario.timing.n_steps <= settings.sync_max_samples and job.done.wait(settings.sync_timeout):
        if job.status == "done" and job.result is not None:
            return ScenarioRunResult(**job.result)
        if isinstance(job.exception, StoreError):
            raise job.exception  # 503 (locked) or 507 (full), see app.api_errors
        raise HTTPException(422, f"the run failed: {job.error}")
    accepted = JobAccepted(job_id=job.id, status=job.status, status_url=f"/jobs/{job.id}")
    return SafeJSONResponse(accepted.model_dump(), status_code=202, headers={"Location": accepted.status_url})


@router.get("/jobs/{job_id}", response_model=JobView, tags=["scenarios"])
def get_job(request: Request, job_id: Annotated[str, Path(max_length=64)]) -> JobView:
    """Progress of a queued run; ``result_url`` once done."""
    job = request.app.state.jobs.get(job_id)
    if job is None:
        raise HTTPException(404, f"no job {job_id!r}")
    view = job.view()
    result = view.pop("result")
    return JobView(**view, result=result, result_url=result["result_url"] if result else None)


@router.get("/scenarios", response_model=list[ScenarioInfo], tags=["scenarios"])
def list_scenarios() -> list[dict[str, str]]:
    """The shipped scenarios."""
    from experiments.library import load_named, scenario_names

    return [{"name": n, "description": load_named(n).description} for n in scenario_names()]


@router.get("/scenarios/{name}", response_model=Scenario, tags=["scenarios"])
def get_scenario(name: Annotated[str, Path(max_length=100)]) -> Scenario:
    """A shipped scenario, to edit and POST to /scenarios/run."""
    from experiments.library import load_named

    try:
        return load_named(name)
    except KeyError as exc:
        raise HTTPException(404, exc.args[0]) from None


# ----- stored runs ---------------------------------------------------------------
@router.get("/runs", response_model=list[RunSummaryOut], tags=["runs"])
def list_runs(request: Request, session_id: Annotated[str | None, Query(max_length=64)] = None,
              limit: Annotated[int, Query(ge=1, le=1000)] = 200) -> list[dict[str, Any]]:
    """Stored runs, newest first (optionally one session's)."""
    return [r.as_dict() for r in _store(request).list(session_id, limit)]


def _run_or_404(request: Request, run_id: str) -> Any:
    run = _store(request).get(run_id)
    if run is None:
        raise HTTPException(404, f"no run {run_id!r}")
    return run


@router.get("/runs/{run_id}", response_model=RunSummaryOut, tags=["runs"])
def get_run(request: Request, run_id: Annotated[str, Path(max_length=64)]) -> dict[str, Any]:
    """One run's status and metrics (ITAE, IAE, ISE, settling time, overshoot per axis)."""
    return _run_or_404(request, run_id).as_dict()


@router.get("/runs/{run_id}/csv", response_class=PlainTextResponse, tags=["runs"],
            responses={200: {"content": {"text/csv": {}}, "description": "One row per sample, SI units"}})
def get_run_csv(request: Request, run_id: Annotated[str, Path(max_length=64)]) -> PlainTextResponse:
    """The full trace as CSV."""
    trace = _store(request).trace(run_id)
    if trace is None:
        raise HTTPException(404, f"no run {run_id!r}")
    return PlainTextResponse(trace.to_csv(), media_type="text/csv",
                             headers={"Content-Disposition": f'attachment; filename="run-{run_id}.csv"'})


@router.delete("/runs/{run_id}", tags=["runs"])
def delete_run(request: Request, run_id: Annotated[str, Path(max_length=64)],
               caller: InstructorDep) -> dict[str, str]:
    """Remove a stored run (instructor only)."""
    if not _store(request).delete(run_id):
        raise HTTPException(404, f"no run {run_id!r}")
    return {"deleted": run_id}


# ----- reference --------------------------------------------------------------------
@router.get("/schema/scenario", tags=["reference"])
def scenario_schema() -> dict[str, Any]:
    """JSON schema of a Scenario (the body of POST /scenarios/run)."""
    return scenario_json_schema()


@router.get("/validation-tests", response_model=list[ValidationTestInfo], tags=["reference"])
def validation_tests() -> list[dict[str, str]]:
    """The thesis's nine model verification tests (names for POST /sessions/{id}/tests/{name})."""
    from experiments.validation import VALIDATION_TESTS

    return [{"name": t.name, "title": t.title} for t in VALIDATION_TESTS]


@functools.lru_cache(maxsize=1)
def _package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mmlab")
    except PackageNotFoundError:
        return "unknown"


@router.get("/health", response_model=Health, tags=["reference"])
def health(request: Request) -> Health:
    """Liveness, load and the console's real port."""
    state = request.app.state
    return Health(status="ok", version=_package_version(), sessions=len(state.manager.list()), max_sessions=state.manager.max_sessions,
                  jobs_pending=state.jobs.pending(), console=state.console is not None and bool(getattr(state.console, "alive", True)),
                  viser_port=console_port(state),
                  console_url=_console_url(request))
router.include_router(sweeps_router)  # /sweeps: ITAE grid tuning

"""REST routes of live sessions: create, list, change, run, advance, close.

Every session action calls the same :class:`~app.lab.session.LiveSession` the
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

import time
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, HTTPException, Path, Query, Request

from app.api.dependencies import (
    ADVANCE_FIRST_SLICE_S,
    ADVANCE_SLICE_S,
    ADVANCE_SLICE_WALL_S,
    ERRORS,
    CallerDep,
    ChangeSessionDep,
    SessionDep,
    act,
    act_async,
    blocking,
    check_live,
    client_key,
    console_url,
    locked,
    refuse_if_frozen,
    session_manager,
    summary,
    under_lock,
    view,
    view_held,
)
from app.api.errors import FiniteJSONRoute
from app.api.models import (
    AdvanceRequest,
    AxisName,
    BaseModelChange,
    ControllerChange,
    DisturbanceApplied,
    SessionCreate,
    SessionCreated,
    SessionSummary,
    SessionView,
    SpeedChange,
    Stability,
    TestName,
)
from app.lab.budget import check_up_front
from app.lab.protocol import MAX_RUN_S, SessionError
from app.lab.robot_session import RobotSession
from robot.model.axes import AXES, BODIES
from sim.scenario import DisturbanceSpec, Gains, ReferenceSpec, Scenario, SensorSpec

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS)
MIN_PULSE_S = 1e-6
"""Shortest live pulse (s): its width survives being shifted to the run's clock (up to an hour)."""
RobotAxis = Literal[AXES["mobile_manipulator"]]  # type: ignore[valid-type]
"""An axis of the whole robot (``AXES["mobile_manipulator"]``); a session of a smaller model has fewer (409)."""


# ----- sessions ---------------------------------------------------------------
@router.post("/sessions", response_model=SessionCreated, status_code=201, tags=["sessions"])
async def create_session(request: Request, caller: CallerDep, body: SessionCreate | None = None) -> SessionCreated:
    """Open a live session (503 when the lab, or this client's share of it, is full). Keep the secret: every
    action needs it. A session never changed is freed after ``fresh_timeout`` s."""
    body = body or SessionCreate()
    scenario = body.scenario
    check_live(scenario)
    if body.test is not None:
        from experiments.validation import get_test

        try:
            scenario = get_test(body.test).scenario()
        except KeyError as exc:
            raise SessionError(f"test: {exc.args[0]}") from None
    manager = session_manager(request)
    client = client_key(request, caller)

    def build() -> SessionCreated:  # a model not built before takes tens of ms: in the work pool
        session = manager.create(scenario, owner="instructor" if caller.instructor else "api", client=client,
                                 instructor=caller.instructor)
        if body.test is not None:
            session.load(session.scenario, test_name=body.test)
        return SessionCreated(id=session.id, secret=session.secret, console_url=console_url(request),
                              session=view(request, session))

    return await blocking(request, build)


@router.get("/sessions", response_model=list[SessionSummary], tags=["sessions"])
def list_sessions(request: Request, caller: CallerDep) -> list[dict[str, Any]]:
    """Instructor: every session. Student: the sessions whose secrets they send."""
    if caller.anonymous:
        raise HTTPException(401, "send your session's X-Session-Secret (or the instructor token) to list sessions")
    return [summary(s) for s in session_manager(request).list() if caller.opens(s)]


@router.get("/sessions/{session_id}", response_model=SessionView, tags=["sessions"])
async def get_session(request: Request, session: SessionDep) -> SessionView:
    """Live snapshot and current configuration."""
    return await under_lock(request, session, lambda: view_held(session))


@router.delete("/sessions/{session_id}", tags=["sessions"])
def delete_session(request: Request, session: SessionDep) -> dict[str, str]:
    """Close the session (its browser tab shows it as expired)."""
    with locked(request, session):
        session_manager(request).delete(session.id)
        session.pause()
    return {"deleted": session.id}


@router.put("/sessions/{session_id}/scenario", response_model=SessionView, tags=["sessions"])
async def load_scenario(request: Request, body: Scenario, session: ChangeSessionDep) -> SessionView:
    """Replace the whole configuration and reset (a live run lasts at most 300 s).

    In the work pool: a model not used before is built here (tens of ms), not on the event loop."""
    check_live(body)
    return await blocking(request, lambda: act(request, session, lambda: session.load(body)))


@router.put("/sessions/{session_id}/controller", response_model=SessionView, tags=["sessions"])
async def set_controller(request: Request, body: ControllerChange, session: ChangeSessionDep) -> SessionView:
    """Switch controller kind from the next control period on; kind 'custom' takes a ``law``, checked here
    (422 naming its line, column and problem) and compiled in the work pool (about a second, once per law).
    409 when the session's model does not take the kind (``ctp_wholebody_saturation`` off the mobile manipulator)."""
    if body.law is not None:
        from sim.custom_law import LawError, check_law

        if body.kind != "custom":
            raise HTTPException(422, f"law: a law is for kind 'custom', not '{body.kind}'")
        try:
            check_law(body.law, len(session.scenario.axes()))
        except LawError as exc:
            raise HTTPException(422, f"law: {exc}") from None
        return await blocking(request, lambda: act(request, session, lambda: session.set_controller(body.kind, body.law),
                                                   conflict=True, misfit=True))
    if body.kind == "custom":
        raise HTTPException(422, "law: kind 'custom' needs a law (assignments ending in tau = ...)")
    return await act_async(request, session, lambda: session.set_controller(body.kind), conflict=True, misfit=True)


@router.put("/sessions/{session_id}/gains", response_model=SessionView, tags=["sessions"])
async def set_gains(request: Request, body: Annotated[dict[RobotAxis, Gains], Body(  # type: ignore[valid-type]
                        min_length=1, examples=[{"waist": {"kp": 100, "kd": 10}}])],
                    session: ChangeSessionDep) -> SessionView:
    """Change the gains of some axes: ``{axis: {kp, kd}}`` (0 to 1e7). 409 when they do not fit the session: an
    axis its model does not have, or gains its loop cannot hold."""
    return await act_async(request, session, lambda: session.set_gains(body), conflict=True)


@router.put("/sessions/{session_id}/reference/{axis}", response_model=SessionView, tags=["sessions"])
async def set_reference(request: Request, axis: Annotated[AxisName, Path()], body: ReferenceSpec,
                        session: ChangeSessionDep) -> SessionView:
    """Replace one axis's reference (its times are run times, s). 409 when it does not fit the session: an axis
    its model does not have, or a target outside the joint's range in the session's parameters."""
    if axis not in session.axes:
        raise HTTPException(409, f"axis: unknown axis {axis!r} for model '{session.scenario.model}'; choose from "
                                 f"{', '.join(session.axes)}")
    return await act_async(request, session, lambda: session.set_reference(axis, body), conflict=True)


@router.put("/sessions/{session_id}/sensor", response_model=SessionView, tags=["sessions"])
async def set_sensor(request: Request, body: SensorSpec, session: ChangeSessionDep) -> SessionView:
    """Ideal sensors, or encoders with ``noise_counts`` of error."""
    return await act_async(request, session, lambda: session.set_sensor(body))


@router.put("/sessions/{session_id}/base-model", response_model=SessionView, tags=["sessions"])
async def set_base_model(request: Request, body: BaseModelChange, session: ChangeSessionDep) -> SessionView:
    """Base dynamics of the next run (``no_slip`` or ``slip``): at once before a run, else from the next reset.
    409 for ``slip`` on a session of the arm alone."""
    return await act_async(request, session, lambda: session.set_base_model(body.base_model), conflict=True, misfit=True)


@router.put("/sessions/{session_id}/speed", response_model=SessionView, tags=["sessions"])
async def set_speed(request: Request, body: SpeedChange, session: ChangeSessionDep) -> SessionView:
    """Simulated seconds per wall second (0.25 to 4)."""
    return await act_async(request, session, lambda: session.set_speed(body.speed))


@router.post("/sessions/{session_id}/disturbances", response_model=DisturbanceApplied, tags=["sessions"])
async def apply_disturbance(request: Request, body: DisturbanceSpec, session: ChangeSessionDep,
                            start_in: Annotated[float, Query(ge=0.0, le=60.0, allow_inf_nan=False,
                                                             description="Delay before the pulse starts (s)")] = 0.0
                            ) -> DisturbanceApplied:
    """Apply a pulse now (or ``start_in`` s from now); its width is ``t1 - t0`` (s). 409 for an axis or body the
    session's model does not have."""
    model = session.scenario.model
    if body.kind == "axis" and body.axis not in session.axes:
        raise HTTPException(409, f"axis: unknown axis {body.axis!r} for model '{model}'; choose from {', '.join(session.axes)}")
    if body.kind == "body" and body.body not in BODIES[model]:
        raise HTTPException(409, f"body: unknown body {body.body!r} for model '{model}'; choose from {', '.join(BODIES[model])}")
    if body.t1 - body.t0 > MAX_RUN_S:
        raise SessionError(f"t1: the pulse would last {body.t1 - body.t0:g} s (t1 - t0), longer than a live run ({MAX_RUN_S:g} s)")
    if body.t1 - body.t0 < MIN_PULSE_S:
        raise SessionError(f"t1: the pulse would last {body.t1 - body.t0:g} s (t1 - t0), shorter than {MIN_PULSE_S:g} s "
                           "(placed on the run's clock it would vanish)")
    def place() -> DisturbanceApplied:
        placed = session.apply_disturbance(body, start_in)
        return DisturbanceApplied(placed=placed.model_dump(), session=view_held(session))

    return await under_lock(request, session, place)


@router.post("/sessions/{session_id}/run", response_model=SessionView, tags=["sessions"])
async def run_session(request: Request, session: ChangeSessionDep) -> SessionView:
    """Start or resume at the session's speed (409 once finished: reset first)."""
    return await act_async(request, session, session.run, conflict=True)


@router.post("/sessions/{session_id}/pause", response_model=SessionView, tags=["sessions"])
async def pause_session(request: Request, session: SessionDep, caller: CallerDep) -> SessionView:
    """Pause; on the robots stop the run (allowed while the class is frozen: it halts the robots)."""
    if not isinstance(session, RobotSession):
        refuse_if_frozen(request, caller)
    return await act_async(request, session, session.pause, conflict=True)


@router.post("/sessions/{session_id}/reset", response_model=SessionView, tags=["sessions"])
async def reset_session(request: Request, session: ChangeSessionDep) -> SessionView:
    """Back to the initial state of the current configuration."""
    return await act_async(request, session, session.reset, conflict=True)


@router.post("/sessions/{session_id}/tests/{name}", response_model=SessionView, tags=["sessions"])
async def start_test(request: Request, name: Annotated[TestName, Path()], session: ChangeSessionDep) -> SessionView:
    """Load a validation test (GET /validation-tests) and run it live."""
    from experiments.validation import get_test

    try:
        get_test(name)
    except KeyError as exc:
        raise SessionError(f"name: {exc.args[0]}") from None
    return await blocking(request, lambda: act(request, session, lambda: session.start_test(name)))


@router.post("/sessions/{session_id}/advance", response_model=SessionView, tags=["sessions"])
async def advance_session(request: Request, body: AdvanceRequest, session: ChangeSessionDep) -> SessionView:
    """Run ``seconds`` of simulated time now (for scripts); stops at the end of the run. In the work pool
    (503 when it is full); refused (422) when even its lower-bound CPU estimate is over ``request_cpu_s``."""
    settings = request.app.state.settings
    check_up_front(session.scenario, settings.request_cpu_s, "one request (MMLAB_REQUEST_CPU_S)", simulated_s=body.seconds)
    stopping = request.app.state.stopping

    def run() -> SessionView:
        remaining = body.seconds
        slice_s = ADVANCE_FIRST_SLICE_S
        while remaining > 1e-12:
            if stopping.is_set():
                raise HTTPException(503, "the server is shutting down", headers={"Retry-After": "10"})
            step = min(slice_s, remaining)
            with locked(request, session):
                if session.status in ("finished", "diverged"):
                    if remaining < body.seconds:
                        break
                    raise HTTPException(409, f"the run has {session.status}; reset the session first")
                started = time.perf_counter()
                try:
                    session.advance_now(step)
                except SessionError as exc:
                    raise HTTPException(409, str(exc)) from None
                spent = time.perf_counter() - started
            remaining -= step
            # the kernel holds the GIL for a whole slice: slices of ~ADVANCE_SLICE_WALL_S keep the event loop answering
            slice_s = min(ADVANCE_SLICE_S, max(ADVANCE_FIRST_SLICE_S, step * ADVANCE_SLICE_WALL_S / max(spent, 1e-6)))
            time.sleep(0)
        return view(request, session)

    return await blocking(request, run)


@router.get("/sessions/{session_id}/stability", response_model=Stability, tags=["sessions"])
async def session_stability(request: Request, session: SessionDep) -> dict[str, Any]:
    """Whether the discrete loop holds the current gains (linearised check, a warning not a proof)."""
    return await under_lock(request, session, session.stability)

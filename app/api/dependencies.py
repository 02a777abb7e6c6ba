"""What every router shares: the lab's objects from the app state, the session named in the path
(credentials checked), the session lock with its timeout, and an action's answer as the session's view.

Session locks are taken with a timeout (``Settings.lock_timeout``), so no request holds a session
(or the tick thread) for long. The quick session actions of a simulated session run on the event
loop when the session's lock is free; when it is busy, and always for a session on the robots
(whose actions wait on them), they run in a worker thread instead, so the loop never blocks.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Annotated, Any, TypeVar

from fastapi import Depends, HTTPException, Path, Request
from fastapi.concurrency import run_in_threadpool
from pydantic import ValidationError

from app.api.auth import Caller, authorize_session, get_caller, require_instructor
from app.api.client_address import client_address
from app.api.models import (
    ErrorBody,
    SessionView,
)
from app.lab.labs import LabBook
from app.lab.protocol import SessionError
from app.lab.session import LiveSession
from app.lab.session_manager import SessionManager
from app.lab.store import RunStore
from sim.scenario import Scenario, describe_validation_error

ADVANCE_SLICE_S = 0.5
"""Most simulated seconds per locked slice of POST /advance."""
ADVANCE_FIRST_SLICE_S = 0.002
"""Simulated seconds of its first slice (and the fewest of any); the next ones are sized to take about
``ADVANCE_SLICE_WALL_S`` of wall time each."""
ADVANCE_SLICE_WALL_S = 0.002
"""Wall time aimed at per slice (s): the compiled kernel holds the GIL for a whole slice, so the event loop
(``/health``, every quick request) waits at most about this long for it."""
LIVE_MAX_STEPS_PER_S = 10_000
"""Integrator steps per simulated second a live session may take (rate_hz x substeps): the one tick
thread runs every session in real time, so one heavy session must not stall the others."""

ERRORS: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorBody} for code in (401, 403, 404, 409, 422, 423, 503)
}
FROZEN_MESSAGE = ("frozen: the class is frozen by the instructor; this session's controls come back when the "
                  "instructor unfreezes the class (reading it stays allowed)")

CallerDep = Annotated[Caller, Depends(get_caller)]

T = TypeVar("T")

SessionId = Annotated[str, Path(max_length=64, description="Session id (from POST /sessions)")]


# ----- plumbing -------------------------------------------------------------
def session_manager(request: Request) -> SessionManager:
    return request.app.state.manager


def run_store(request: Request) -> RunStore:
    return request.app.state.store


def lab_book(request: Request) -> LabBook:
    """The server's labs, finished steps and class settings (in the run store's file), opened at start-up
    (:func:`app.server.open_lab_book`; made here only for an app whose lifespan did not run)."""
    state = request.app.state
    book = getattr(state, "labs", None)
    if book is None:
        book = state.labs = LabBook(run_store(request).path)
    return book


def refuse_if_frozen(request: Request, caller: Caller) -> None:
    """423 while the instructor has frozen the class, unless the caller is the instructor. Reads the flag the
    lab book keeps in memory: no file is opened, so live control goes on when the disk is full."""
    if caller.instructor:
        return
    book = getattr(request.app.state, "labs", None)
    if book is not None and book.frozen:
        raise HTTPException(423, FROZEN_MESSAGE)


def client_key(request: Request, caller: Caller) -> str:
    """Whom fair shares are counted for: the instructor as one client, anyone else by address (forwarded
    headers read only from a trusted proxy: :mod:`app.api.client_address`)."""
    if caller.instructor:
        return "instructor"
    return f"addr:{client_address(request, request.app.state.settings.trusted_proxies)}"


async def blocking(request: Request, call: Callable[[], T]) -> T:
    """``call()`` in the server's bounded pool for blocking work (503 with Retry-After when it is full),
    apart from the threads that serve the quick reads."""
    return await request.app.state.work.run(call)


def console_port(state: Any) -> int | None:
    """The console's port now (a console process started again may have had to take another one)."""
    port = getattr(state.console, "port", None)
    return port if isinstance(port, int) else state.viser_port


def console_url(request: Request) -> str | None:
    port = console_port(request.app.state)
    if port is None:
        return None
    host = request.url.hostname or request.app.state.settings.host
    return f"http://{host}:{port}"


@contextmanager
def locked(request: Request, session: LiveSession) -> Iterator[None]:
    """Hold the session's lock, waiting at most ``lock_timeout`` s (503 otherwise)."""
    if not session.lock.acquire(timeout=request.app.state.settings.lock_timeout):
        raise HTTPException(503, f"session {session.id} is busy; try again", headers={"Retry-After": "1"})
    try:
        yield
    finally:
        session.lock.release()


async def current_session(request: Request, session_id: SessionId, caller: CallerDep) -> LiveSession:
    """The session named in the path, if the caller may act on it (on the event loop: a dict lookup, no waiting)."""
    session = session_manager(request).get(session_id)
    if session is None:
        raise HTTPException(404, f"no session {session_id!r} (closed, or freed after being idle)")
    authorize_session(session, caller)
    return session


async def changeable_session(request: Request, session: Annotated[LiveSession, Depends(current_session)],
                             caller: CallerDep) -> LiveSession:
    """:func:`current_session` for a request that changes it: 423 while the class is frozen (not for the instructor)."""
    refuse_if_frozen(request, caller)
    return session


SessionDep = Annotated[LiveSession, Depends(current_session)]
ChangeSessionDep = Annotated[LiveSession, Depends(changeable_session)]
"""The session of a request that changes it (controller, gains, references, runs...): frozen with the class."""
InstructorDep = Annotated[Caller, Depends(require_instructor)]


def check_live(scenario: Scenario | None) -> None:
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


def summary(session: LiveSession) -> dict[str, Any]:
    return {"id": session.id, "owner": session.owner, "status": session.status, "t": session.t,
            "duration": session.scenario.timing.duration, "model": session.scenario.model,
            "controller": session.scenario.controller.kind, "test": session.test_name, "speed": session.speed,
            "created": session.created, "last_active": session.last_active, "version": session.version,
            "message": session.message}


async def under_lock(request: Request, session: LiveSession, call: Callable[[], T]) -> T:
    """``call()`` holding the session's lock: on the event loop if the session's actions never
    block and its lock is free, else from a worker thread that waits for the lock at most
    ``lock_timeout`` s (503 then). A session on the robots always takes the worker thread."""
    if not getattr(session, "actions_block", True) and session.lock.acquire(blocking=False):
        try:
            return call()
        finally:
            session.lock.release()

    def wait_then_call() -> T:
        with locked(request, session):
            return call()

    return await run_in_threadpool(wait_then_call)


def view_held(session: LiveSession) -> SessionView:
    """The session's view; the caller holds its lock."""
    return SessionView(**summary(session), snapshot=session.snapshot(), scenario=session.scenario,
                       results=list(session.results))


def view(request: Request, session: LiveSession) -> SessionView:
    """The session's view, from a worker thread."""
    with locked(request, session):
        return view_held(session)


def acted(session: LiveSession, action: Callable[[], Any], conflict: bool, misfit: bool = False) -> Callable[[], SessionView]:
    """``action`` then the view, in one hold of the lock; SessionError -> 409 if ``conflict`` else 422; with
    ``misfit`` the session's configuration refusing the change (a ValidationError) is 409 too: the request was
    valid, the session's model or options do not take it."""
    def act() -> SessionView:
        try:
            action()
        except SessionError as exc:
            if conflict:
                raise HTTPException(409, str(exc)) from None
            raise
        except ValidationError as exc:
            if misfit:
                raise HTTPException(409, describe_validation_error(exc)) from None
            raise
        return view_held(session)

    return act


def act(request: Request, session: LiveSession, action: Callable[[], Any], conflict: bool = False,
        misfit: bool = False) -> SessionView:
    """:func:`acted` from a worker thread."""
    with locked(request, session):
        return acted(session, action, conflict, misfit)()


async def act_async(request: Request, session: LiveSession, action: Callable[[], Any], conflict: bool = False,
                    misfit: bool = False) -> SessionView:
    """:func:`acted` on the event loop when the lock is free (see :func:`under_lock`)."""
    return await under_lock(request, session, acted(session, action, conflict, misfit))

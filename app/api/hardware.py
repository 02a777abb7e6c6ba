"""REST routes of the robots (``mmlab serve --hardware ...``): a session takes the robots, then drives them.

* ``POST /sessions/{id}/hardware`` puts that session on the robots (its
  secret; taking them from another holder needs the instructor token);
  from then on its ``run`` / ``pause`` / ``reset``, gains (hardware units),
  controller and references drive the robots and its finished runs are
  stored like simulated ones. ``DELETE /sessions/{id}/hardware`` gives them
  back (the session returns to its simulator); ``GET`` shows the robots'
  status; ``POST /sessions/{id}/hardware/estop`` stops them at once.
* ``/hardware`` (status), ``/hardware/claim|release|run|stop|estop``: the same
  for a session named by ``?session_id=`` or, without it, for the instructor.

Without robots every route answers 404.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Request

from app.api.auth import Caller, authorize_session
from app.api.dependencies import ERRORS, CallerDep, SessionDep, locked, refuse_if_frozen, view
from app.api.errors import FiniteJSONRoute
from app.api.models import SessionView
from app.lab.protocol import SessionError
from app.lab.robot_session import RobotAccess, RobotSession
from sim.scenario import Scenario

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS, tags=["hardware"])

HolderQuery = Annotated[str | None, Query(max_length=64, description="Session that holds the robots")]


def _hub(request: Request, upkeep: bool = True) -> RobotAccess:
    """The server's coordinator of the robots (made on first use around ``app.state.hardware`` if needed);
    ``upkeep``: first hand back the robots of a session closed a moment ago (never before an e-stop)."""
    state = request.app.state
    hub = getattr(state, "hardware_sessions", None)
    if hub is None:
        if getattr(state, "hardware", None) is None:
            raise HTTPException(404, "this server runs without robots (start it with 'mmlab serve --hardware ...')")
        hub = state.hardware_sessions = RobotAccess(state.hardware, state.manager)
    if upkeep:
        hub.check()
    return hub


def _call(action: Callable[[], Any]) -> Any:
    """Run ``action``; a busy lock or a refused request -> 409, a vanished session -> 404."""
    from robot.hardware.safety import HardwareBusyError

    try:
        return action()
    except KeyError as exc:
        raise HTTPException(404, f"no session {exc.args[0]!r} (closed, or freed after being idle)") from None
    except (HardwareBusyError, SessionError, RuntimeError, ValueError) as exc:
        raise HTTPException(409, str(exc)) from None


def _on_robots(request: Request, session: Any) -> RobotSession:
    """The session as it drives the robots (409 if it does not hold them)."""
    current = request.app.state.manager.get(session.id)
    if not isinstance(current, RobotSession) or not current.holds:
        raise HTTPException(409, f"session {session.id} does not hold the robots: POST /sessions/{session.id}/hardware first")
    return current


def _named_session(request: Request, caller: Caller, session_id: str | None) -> Any:
    """The session of ``?session_id=`` if the caller opens it; None for the instructor without one."""
    if session_id is None:
        if caller.instructor:
            return None
        raise HTTPException(401 if caller.anonymous else 422, "give ?session_id= of your session (or the instructor token)")
    session = request.app.state.manager.get(session_id)
    if session is None:
        raise HTTPException(404, f"no session {session_id!r}")
    authorize_session(session, caller)
    return session


# ----- a session on the robots ------------------------------------------------------------------
@router.get("/sessions/{session_id}/hardware")
def session_hardware(request: Request, session: SessionDep) -> dict[str, Any]:
    """The robots' status and whether this session holds them."""
    status = _hub(request).status()
    return {**status, "holds": status["session"] == session.id}


@router.post("/sessions/{session_id}/hardware", response_model=SessionView)
def take_hardware(request: Request, session: SessionDep, caller: CallerDep) -> SessionView:
    """Put the session on the robots (gains become hardware units); from another holder: instructor token."""
    refuse_if_frozen(request, caller)
    hw = _call(lambda: _hub(request).take(session.id, instructor=caller.instructor))
    return view(request, hw)


@router.delete("/sessions/{session_id}/hardware", response_model=SessionView)
def release_hardware(request: Request, session: SessionDep, caller: CallerDep) -> SessionView:
    """Give the robots back (a run is stopped and stored first); the session returns to its simulator."""
    refuse_if_frozen(request, caller)
    live = _call(lambda: _hub(request).release(session.id))
    if live is None:
        raise HTTPException(404, f"no session {session.id!r}")
    return view(request, live)


@router.post("/sessions/{session_id}/hardware/estop", response_model=SessionView)
def session_estop(request: Request, session: SessionDep) -> SessionView:
    """Emergency stop: base stopped and arm frozen at once, whoever holds the robots."""
    _hub(request, upkeep=False).estop()
    return view(request, request.app.state.manager.get(session.id) or session)


# ----- the robots ---------------------------------------------------------------------------------
@router.get("/hardware")
def hardware_status(request: Request) -> dict[str, Any]:
    """Who holds the robots (``session``: the session on them), the run's status, fault, loop rate, last metrics."""
    return _hub(request).status()


@router.post("/hardware/claim")
def hardware_claim(request: Request, caller: CallerDep, session_id: HolderQuery = None) -> dict[str, Any]:
    """Take the robots (for ``session_id``, or the instructor); from another holder: instructor token."""
    hub = _hub(request)
    session = _named_session(request, caller, session_id)
    refuse_if_frozen(request, caller)
    if session is None:
        _call(lambda: hub.claim_for("instructor", instructor=True))
    else:
        _call(lambda: hub.take(session.id, instructor=caller.instructor))
    return hub.status()


@router.post("/hardware/release")
def hardware_release(request: Request, caller: CallerDep, session_id: HolderQuery = None) -> dict[str, Any]:
    """Give the robots back (a run of yours is stopped first)."""
    hub = _hub(request)
    session = _named_session(request, caller, session_id)
    refuse_if_frozen(request, caller)
    if session is None:
        _call(lambda: hub.service.stop("instructor") if hub.service.lock.holder == "instructor" else None)
        hub.service.lock.release("instructor")
    else:
        _call(lambda: hub.release(session.id))
    return hub.status()


@router.post("/hardware/run")
def hardware_run(request: Request, scenario: Scenario, caller: CallerDep, session_id: HolderQuery = None) -> dict[str, Any]:
    """Run a Scenario on the robots (the holder only; gains in hardware units, see sim.plants.robot_gains)."""
    hub = _hub(request)
    session = _named_session(request, caller, session_id)
    refuse_if_frozen(request, caller)
    if session is None:
        _call(lambda: hub.service.run("instructor", scenario))
    else:
        hw = _on_robots(request, session)

        def start() -> None:
            if hw.status != "ready":
                hw.reset()
            hw.load(scenario)
            hw.run()

        with locked(request, hw):
            _call(start)
    return hub.status()


@router.post("/hardware/stop")
def hardware_stop(request: Request, caller: CallerDep, session_id: HolderQuery = None) -> dict[str, Any]:
    """End the current run: base stopped, arm frozen."""
    hub = _hub(request)
    session = _named_session(request, caller, session_id)
    if session is None:
        _call(lambda: hub.service.stop("instructor"))
    else:
        hw = _on_robots(request, session)
        with locked(request, hw):
            hw.pause()
    return hub.status()


@router.post("/hardware/estop")
def hardware_estop(request: Request, caller: CallerDep) -> dict[str, Any]:
    """Emergency stop: any caller with credentials (a session secret or the instructor token)."""
    if caller.anonymous:
        raise HTTPException(401, "send a session secret or the instructor token")
    hub = _hub(request, upkeep=False)
    hub.estop()
    return hub.status()

"""REST routes of guided labs: list and read them, add or replace one (instructor), put a step's
setup on a session, check a session's latest run against a step (a passed step is recorded with the
session), and the steps a session finished."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, HTTPException, Path, Request
from pydantic import ValidationError

from app.api.dependencies import ERRORS, ChangeSessionDep, InstructorDep, SessionDep, act, lab_book
from app.api.errors import FiniteJSONRoute
from app.api.models import DisplayName, SessionView
from app.lab.labs import Lab, LabBody, LabError, LabStep, apply_setup, judge, parse_lab
from sim.scenario import describe_validation_error

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS)
LabName = Annotated[str, Path(max_length=120, description="the lab's name, its title or the title's lead (Lab 3)")]
NewLabName = Annotated[str, Path(pattern=r"^[a-z0-9][a-z0-9_-]{0,63}$", description="the lab's name: lower-case letters, "
                                                                                     "digits, - and _")]
StepIndex = Annotated[int, Path(ge=1, le=50, description="step number, from 1")]


def _lab(request: Request, name: str) -> Lab:
    lab = lab_book(request).find(name)
    if lab is None:
        raise HTTPException(404, f"lab: no lab {name!r} (give its name, its title or 'Lab N'); GET /labs lists them")
    return lab


def _step(lab: Lab, index: int) -> LabStep:
    if index > len(lab.steps):
        raise HTTPException(404, f"step: lab {lab.name!r} has {len(lab.steps)} steps, not {index}")
    return lab.steps[index - 1]


@router.get("/labs", tags=["labs"])
def list_labs(request: Request) -> list[dict[str, Any]]:
    """Every lab: name, title, summary and number of steps."""
    return [{"name": lab.name, "title": lab.title, "summary": lab.summary, "steps": len(lab.steps)}
            for lab in lab_book(request).labs().values()]


@router.get("/labs/{name}", tags=["labs"])
def get_lab(request: Request, name: LabName) -> dict[str, Any]:
    """One lab in full (the same fields a lab file has)."""
    return _lab(request, name).model_dump(mode="json")


@router.put("/labs/{name}", tags=["labs"])
def put_lab(request: Request, name: NewLabName, caller: InstructorDep,
            body: Annotated[LabBody, Body(examples=[{"title": "My lab", "steps": [
                {"title": "Run PD", "text": "Press Run.", "check": {"kind": "finished", "controller": "pd"}}]}])]
            ) -> dict[str, Any]:
    """Add or replace a lab (instructor only); the body is a lab file's content as JSON, its name the path's.
    A field that does not validate gets 422 naming it (``steps.0.check.axis: ...``)."""
    if body.name is not None and body.name != name:
        raise HTTPException(422, f"name: the body names {body.name!r}, the path {name!r}")
    try:
        lab = parse_lab({**body.model_dump(exclude={"name"}, exclude_unset=True), "name": name})
    except LabError as exc:
        raise HTTPException(422, str(exc)) from None
    replaced = lab_book(request).put(lab)
    return {"name": lab.name, "steps": len(lab.steps), "replaced": replaced}


@router.post("/sessions/{session_id}/labs/{name}/steps/{index}/setup", response_model=SessionView, tags=["labs"])
def setup_step(request: Request, name: LabName, index: StepIndex, session: ChangeSessionDep) -> SessionView:
    """Put a step's setup on the session (a check loaded and started, or controller, gains, references, sensor).
    409 naming the field when the setup does not fit the session (its model's axes, its joint ranges)."""
    lab = _lab(request, name)
    step = _step(lab, index)
    try:
        return act(request, session, lambda: apply_setup(session, step.setup, (lab.name, index)), conflict=True)
    except ValidationError as exc:
        raise HTTPException(409, f"the step's setup does not fit this session: {describe_validation_error(exc)}") from None


@router.post("/sessions/{session_id}/labs/{name}/steps/{index}/check", tags=["labs"])
def check_step(request: Request, name: LabName, index: StepIndex, session: ChangeSessionDep) -> dict[str, Any]:
    """Check the session's latest run against the step: only a run started after the step's setup was put on
    the session (``.../setup``), with that setup still in force, counts; a pass is recorded with the session."""
    lab = _lab(request, name)
    _step(lab, index)
    result = session.results[-1] if session.results else None
    passed, why = judge(lab, index, result)
    if passed:
        lab_book(request).record_step(session.id, lab.name, index, result.get("run_id") if result else None, why)
    return {"lab": lab.name, "step": index, "passed": passed, "why": why, "recorded": passed}


@router.get("/sessions/{session_id}/labs", tags=["labs"])
def finished_steps(request: Request, session: SessionDep) -> list[dict[str, Any]]:
    """The lab steps this session finished, oldest first."""
    return lab_book(request).finished_steps(session.id)


@router.put("/sessions/{session_id}/name", tags=["labs"])
def set_name(request: Request, session: SessionDep,
             body: Annotated[DisplayName, Body(examples=[{"name": "Ada L."}])]) -> dict[str, str]:
    """The student's display name for this session (the instructor's class view and export show it; allowed
    while the class is frozen: it changes no control). 1 to 60 printable characters."""
    try:
        return {"session": session.id, "name": lab_book(request).set_name(session.id, body.name)}
    except LabError as exc:
        raise HTTPException(422, str(exc)) from None

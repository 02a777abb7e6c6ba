"""The instructor's class view: every live session at a glance, a lab or check pushed to all, controls
frozen or unfrozen, the class's results as CSV (all behind the instructor token), and the page that
shows them (``GET /class/view``, plain HTML from frontend_assets; it asks for the token)."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Request
from fastapi import Path as PathParam
from fastapi.responses import HTMLResponse, PlainTextResponse
from pydantic import BaseModel, ConfigDict, Field, StrictBool

from app.api.dependencies import ERRORS, InstructorDep, lab_book, session_manager
from app.api.errors import FiniteJSONRoute
from app.api.models import DisplayName, TestName
from app.lab.labs import LabError, set_class_state
from app.lab.protocol import SessionError
from app.lab.run_record import OPEN_LOOP_NOTE, has_reference

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS)
PAGE = Path(__file__).resolve().parents[2] / "frontend_assets" / "class.html"


class Push(BaseModel):
    """Exactly one of ``lab`` or ``test``."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"oneOf": [
        {"required": ["lab"], "properties": {"lab": {"type": "string"}, "test": {"type": "null"}}},
        {"required": ["test"], "properties": {"test": {"type": "string"}, "lab": {"type": "null"}}}]})
    lab: str | None = Field(default=None, min_length=1, max_length=120, description="open this lab (name, title or 'Lab N') in every tab")
    test: TestName = Field(default=None, description="load and run this validation test in every session")  # type: ignore[assignment]


class Freeze(BaseModel):
    model_config = ConfigDict(extra="forbid")
    frozen: StrictBool


def _latest(result: dict[str, Any] | None) -> dict[str, Any] | None:
    if result is None:
        return None
    test = result.get("test")
    closed = has_reference(result["controller"])
    return {"name": result["name"], "status": result["status"], "controller": result["controller"],
            "passed": None if not test else bool(test["passed"]), "run_id": result.get("run_id"),
            "itae": {a: m.get("itae") if closed else None for a, m in result.get("metrics", {}).items()},
            **({"law": result["law"]} if result.get("law") is not None else {})}


@router.get("/class", tags=["class"])
def class_overview(request: Request, caller: InstructorDep) -> dict[str, Any]:
    """Every live session: state, run time, check loaded, lab step reached, latest result."""
    book = lab_book(request)
    names = book.names()
    rows = []
    for s in session_manager(request).list():
        snap = s.snapshot()
        steps = book.finished_steps(s.id)
        reached = None if not steps else {"lab": steps[-1]["lab"], "step": steps[-1]["step"], "finished": len(steps)}
        rows.append({"id": s.id, "student": names.get(s.id, ""), "owner": s.owner, "status": snap["status"], "t": snap["t"],
                     "duration": snap["duration"], "model": snap["model"], "controller": snap["controller"],
                     "test": snap["test"], "lab": reached, "runs": len(s.results),
                     "latest": _latest(s.results[-1] if s.results else None)})
    return {**book.class_state(), "sessions": rows}


@router.post("/class/push", tags=["class"])
def push(request: Request, body: Push, caller: InstructorDep) -> dict[str, Any]:
    """Open a lab in every tab, or load and run a validation test in every session."""
    if (body.lab is None) == (body.test is None):
        raise HTTPException(422, "lab: give exactly one of lab or test")
    done, refused = [], {}
    if body.lab is not None:
        found = lab_book(request).find(body.lab)
        if found is None:
            raise HTTPException(404, f"lab: no lab {body.lab!r}; GET /labs lists them")
        set_class_state(lab_book(request), lab=found.name)
        return {"lab": found.name, "sessions": [s.id for s in session_manager(request).list()]}
    from experiments.validation import get_test

    try:
        get_test(body.test or "")
    except KeyError as exc:
        raise HTTPException(422, f"test: {exc.args[0]}") from None
    for s in session_manager(request).list():
        try:
            with s.lock:
                s.start_test(body.test)
            done.append(s.id)
        except SessionError as exc:
            refused[s.id] = str(exc)
    return {"test": body.test, "sessions": done, "refused": refused}


@router.post("/class/freeze", tags=["class"])
def freeze(request: Request, body: Freeze, caller: InstructorDep) -> dict[str, Any]:
    """Lock (or unlock) every tab's controls: a frozen tab shows the robot live and refuses changes."""
    return set_class_state(lab_book(request), frozen=body.frozen)


UNITS = {"itae": "rad·s² (m·s² base linear)", "settling_time": "s"}
EXPORT_RUNS = 5000
"""Most stored runs one export reads (the newest)."""
CSV_HEADER = ["session", "student", "owner", "run", "name", "status", "controller", "lab", "step", "check_passed",
              "run_id", "axis", f"itae [{UNITS['itae']}]", f"settling_time [{UNITS['settling_time']}]", "note"]


def _event(events: list[dict[str, Any]], kind: str) -> dict[str, Any]:
    return next((e for e in reversed(events) if e.get("kind") == kind), {})


@router.get("/class/results.csv", response_class=PlainTextResponse, tags=["class"],
            responses={200: {"content": {"text/csv": {}}, "description": "One row per stored run and axis"}})
def class_results(request: Request, caller: InstructorDep) -> PlainTextResponse:
    """Every stored run of the class (closed sessions too; the newest 5000), one row per run and axis: the
    student's display name, the lab and step the run was of, the check's verdict, and ITAE and settling time
    (empty for an open-loop run, which has no reference: the ``note`` says so), units in the header."""
    store = session_manager(request).store
    if store is None:
        raise HTTPException(503, "store: this server keeps no runs")
    names = lab_book(request).names()
    owners = {s.id: s.owner for s in session_manager(request).list()}
    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(CSV_HEADER)
    counts: dict[str, int] = {}
    for run, events in store.with_events(EXPORT_RUNS):
        sid = run.session_id or ""
        counts[sid] = counts.get(sid, 0) + 1
        check, step = _event(events, "check"), _event(events, "lab_step")
        passed = "" if "passed" not in check else ("pass" if check["passed"] else "fail")
        closed = has_reference(run.controller)
        for axis, m in run.metrics.get("axes", {}).items():
            settle = m.get("settling_time") if closed else None
            out.writerow([sid, names.get(sid, ""), owners.get(sid, ""), counts[sid], run.name, run.status,
                          run.controller, step.get("lab", ""), step.get("step", ""), passed, run.id, axis,
                          repr(float(m["itae"])) if closed else "", "" if settle is None else repr(float(settle)),
                          "" if closed else OPEN_LOOP_NOTE])
    return PlainTextResponse(buf.getvalue(), media_type="text/csv",
                             headers={"Content-Disposition": 'attachment; filename="class-results.csv"'})


@router.put("/class/names/{session_id}", tags=["class"])
def rename(request: Request, session_id: Annotated[str, PathParam(max_length=64)], body: DisplayName,
           caller: InstructorDep) -> dict[str, str]:
    """Set or correct a student's display name (instructor; a closed session's too)."""
    try:
        return {"session": session_id, "name": lab_book(request).set_name(session_id, body.name)}
    except LabError as exc:
        raise HTTPException(422, str(exc)) from None


@router.get("/class/view", response_class=HTMLResponse, include_in_schema=False)
def class_page() -> HTMLResponse:
    """The class view (its data needs the instructor token, which the page asks for)."""
    return HTMLResponse(PAGE.read_text())

"""The instructor's class view: every live session at a glance, a lab or check pushed to all, controls
frozen or unfrozen, the class's results as CSV (all behind the instructor token), and the page that
shows them (``GET /class/view``, plain HTML from frontend_assets; it asks for the token)."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import HTMLResponse, PlainTextResponse
from pydantic import BaseModel, ConfigDict, Field, StrictBool

from app.api.dependencies import ERRORS, InstructorDep, session_manager
from app.api.errors import FiniteJSONRoute
from app.api.labs import lab_book
from app.api.models import TestName
from app.lab.labs import Name as LabName
from app.lab.labs import set_class_state
from app.lab.protocol import SessionError

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS)
PAGE = Path(__file__).resolve().parents[2] / "frontend_assets" / "class.html"


class Push(BaseModel):
    """Exactly one of ``lab`` or ``test``."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"oneOf": [{"required": ["lab"]}, {"required": ["test"]}]})
    lab: LabName = Field(default=None, description="open this lab in every tab")  # type: ignore[assignment]
    test: TestName = Field(default=None, description="load and run this validation test in every session")  # type: ignore[assignment]


class Freeze(BaseModel):
    model_config = ConfigDict(extra="forbid")
    frozen: StrictBool


def _latest(result: dict[str, Any] | None) -> dict[str, Any] | None:
    if result is None:
        return None
    test = result.get("test")
    return {"name": result["name"], "status": result["status"], "controller": result["controller"],
            "passed": None if not test else bool(test["passed"]), "run_id": result.get("run_id"),
            "itae": {a: m.get("itae") for a, m in result.get("metrics", {}).items()}}


@router.get("/class", tags=["class"])
def class_overview(request: Request, caller: InstructorDep) -> dict[str, Any]:
    """Every live session: state, run time, check loaded, lab step reached, latest result."""
    book = lab_book(request)
    rows = []
    for s in session_manager(request).list():
        snap = s.snapshot()
        steps = book.finished_steps(s.id)
        reached = None if not steps else {"lab": steps[-1]["lab"], "step": steps[-1]["step"], "finished": len(steps)}
        rows.append({"id": s.id, "owner": s.owner, "status": snap["status"], "t": snap["t"],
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
        if lab_book(request).get(body.lab) is None:
            raise HTTPException(404, f"lab: no lab {body.lab!r}; GET /labs lists them")
        set_class_state(lab_book(request), lab=body.lab)
        return {"lab": body.lab, "sessions": [s.id for s in session_manager(request).list()]}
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


@router.get("/class/results.csv", response_class=PlainTextResponse, tags=["class"],
            responses={200: {"content": {"text/csv": {}}, "description": "One row per session, run and axis"}})
def class_results(request: Request, caller: InstructorDep) -> PlainTextResponse:
    """Every live session's runs, one row per run and axis, units in the header."""
    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(["session", "owner", "run", "name", "status", "controller", "check_passed", "run_id", "axis",
                  f"itae [{UNITS['itae']}]", f"settling_time [{UNITS['settling_time']}]"])
    for s in session_manager(request).list():
        for i, r in enumerate(list(s.results), 1):
            test = r.get("test")
            passed = "" if not test else ("pass" if test["passed"] else "fail")
            for axis, m in r.get("metrics", {}).items():
                settle = m.get("settling_time")
                out.writerow([s.id, s.owner, i, r["name"], r["status"], r["controller"], passed, r.get("run_id") or "",
                              axis, repr(float(m["itae"])), "" if settle is None else repr(float(settle))])
    return PlainTextResponse(buf.getvalue(), media_type="text/csv",
                             headers={"Content-Disposition": 'attachment; filename="class-results.csv"'})


@router.get("/class/view", response_class=HTMLResponse, include_in_schema=False)
def class_page() -> HTMLResponse:
    """The class view (its data needs the instructor token, which the page asks for)."""
    return HTMLResponse(PAGE.read_text())

"""REST routes of stored runs: list, summary, CSV, delete."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path, Query, Request
from fastapi.responses import PlainTextResponse

from app.api.dependencies import (
    ERRORS,
    InstructorDep,
    run_store,
)
from app.api.errors import FiniteJSONRoute
from app.api.models import (
    RunSummaryOut,
)

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS)


# ----- stored runs ---------------------------------------------------------------
@router.get("/runs", response_model=list[RunSummaryOut], tags=["runs"])
def list_runs(request: Request, session_id: Annotated[str | None, Query(max_length=64)] = None,
              limit: Annotated[int, Query(ge=1, le=1000)] = 200) -> list[dict[str, Any]]:
    """Stored runs, newest first (optionally one session's)."""
    return [r.as_dict() for r in run_store(request).list(session_id, limit)]


def _run_or_404(request: Request, run_id: str) -> Any:
    run = run_store(request).get(run_id)
    if run is None:
        raise HTTPException(404, f"no run {run_id!r}")
    return run


@router.get("/runs/{run_id}", response_model=RunSummaryOut, tags=["runs"])
def get_run(request: Request, run_id: Annotated[str, Path(max_length=64)]) -> dict[str, Any]:
    """One run's status and metrics (ITAE, IAE, ISE, settling time, overshoot per axis), and when the run
    was a validation check, its verdict (``check``: name, passed, numbers, checks)."""
    run = _run_or_404(request, run_id).as_dict()
    events = run_store(request).events(run_id) or []
    verdicts = [{k: v for k, v in e.items() if k not in ("t", "kind")} for e in events if e.get("kind") == "check"]
    return {**run, "check": verdicts[-1] if verdicts else None}


@router.get("/runs/{run_id}/csv", response_class=PlainTextResponse, tags=["runs"],
            responses={200: {"content": {"text/csv": {}}, "description": "One row per sample, SI units"}})
def get_run_csv(request: Request, run_id: Annotated[str, Path(max_length=64)]) -> PlainTextResponse:
    """The full trace as CSV."""
    trace = run_store(request).trace(run_id)
    if trace is None:
        raise HTTPException(404, f"no run {run_id!r}")
    return PlainTextResponse(trace.to_csv(), media_type="text/csv",
                             headers={"Content-Disposition": f'attachment; filename="run-{run_id}.csv"'})


@router.delete("/runs/{run_id}", tags=["runs"])
def delete_run(request: Request, run_id: Annotated[str, Path(max_length=64)],
               caller: InstructorDep) -> dict[str, str]:
    """Remove a stored run (instructor only)."""
    if not run_store(request).delete(run_id):
        raise HTTPException(404, f"no run {run_id!r}")
    return {"deleted": run_id}

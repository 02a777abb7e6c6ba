"""REST routes of stored runs: list, summary, CSV and JSON downloads (streamed), delete.

A download reads the stored trace block by block straight from the store (:mod:`app.lab.downloads`), each
block in a worker thread: the first bytes leave at once and memory stays that of one block, whatever the
run's length; at most ``Settings.max_downloads`` stream at once (503 with Retry-After beyond). The blocks of
every download are formatted by one thread at a time (``app.state.download_thread``): formatting is Python
work that holds the GIL, and several such threads at once kept the event loop (``/health``) waiting.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable, Iterator
from typing import Annotated, Any

import anyio
from fastapi import APIRouter, HTTPException, Path, Query, Request
from fastapi.responses import StreamingResponse

from app.api.dependencies import (
    ERRORS,
    InstructorDep,
    run_store,
)
from app.api.errors import FiniteJSONRoute
from app.api.models import (
    RunSummaryOut,
)
from app.lab.downloads import csv_chunks, json_chunks
from app.lab.store import StoredTrace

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


async def _download(request: Request, run_id: str, chunks: Callable[[StoredTrace], Iterator[bytes]],
                    media_type: str, filename: str) -> StreamingResponse:
    gate = request.app.state.downloads
    gate.enter()
    try:
        trace = await anyio.to_thread.run_sync(run_store(request).open_trace, run_id)
    except BaseException:
        gate.leave()
        raise
    if trace is None:
        gate.leave()
        raise HTTPException(404, f"no run {run_id!r}")
    parts = chunks(trace)

    formatter = request.app.state.download_thread

    async def body() -> AsyncIterator[bytes]:
        try:
            while (chunk := await anyio.to_thread.run_sync(next, parts, None, limiter=formatter)) is not None:
                yield chunk
        finally:
            parts.close()
            trace.close()
            gate.leave()

    return StreamingResponse(body(), media_type=media_type,
                             headers={"Content-Disposition": f'attachment; filename="{filename}"'})


@router.get("/runs/{run_id}/csv", response_class=StreamingResponse, tags=["runs"],
            responses={200: {"content": {"text/csv": {}}, "description": "One row per sample, SI units"}})
async def get_run_csv(request: Request, run_id: Annotated[str, Path(max_length=64)]) -> StreamingResponse:
    """The full trace as CSV (streamed)."""
    return await _download(request, run_id, csv_chunks, "text/csv", f"run-{run_id}.csv")


@router.get("/runs/{run_id}/trace", response_class=StreamingResponse, tags=["runs"],
            responses={200: {"content": {"application/json": {}},
                             "description": "id, name, status, scenario, columns and rows (one per sample, SI units)"}})
async def get_run_trace(request: Request, run_id: Annotated[str, Path(max_length=64)]) -> StreamingResponse:
    """The full trace as JSON (streamed): ``columns`` names each value of the ``rows``."""
    return await _download(request, run_id, lambda trace: json_chunks(trace, run_id), "application/json",
                           f"run-{run_id}.json")


@router.delete("/runs/{run_id}", tags=["runs"])
def delete_run(request: Request, run_id: Annotated[str, Path(max_length=64)],
               caller: InstructorDep) -> dict[str, str]:
    """Remove a stored run (instructor only)."""
    if not run_store(request).delete(run_id):
        raise HTTPException(404, f"no run {run_id!r}")
    return {"deleted": run_id}

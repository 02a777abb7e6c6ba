"""Identification over REST: queue an identification of a session's stored runs (or uploaded CSVs) as a job,
follow it, read its report and download the params overlay YAML.

The logs are read and checked before the job is queued, so a bad request (an unknown run, another session's
run, a missing column, too few samples, NaNs) is answered at once with a 4xx naming what is wrong. The job
runs in the server's fair queue (one client's jobs delay its own) and its result, the report, is journaled
with it. Nothing here computes physics: :mod:`experiments.identification` does.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path, Request, Response
from pydantic import Field

from app.api.auth import authorize_session
from app.api.dependencies import ERRORS, CallerDep, blocking, client_key, run_store
from app.api.errors import FiniteJSONRoute, SafeJSONResponse
from app.api.models import JobAccepted, JobStatus
from app.lab.identification import (
    KIND,
    IdentifyInputError,
    IdentifyRequest,
    gather_logs,
    identify_job,
    overlay_yaml,
)
from app.lab.jobs import Job

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS, tags=["identification"])
IdentifyId = Annotated[str, Path(max_length=64, description="Identification id (from POST /identify)")]


class IdentificationView(JobStatus):
    """An identification's status and, once done, its report."""

    result: dict[str, Any] | None = Field(description=(
        "Once done: identification (parameters with value, std_error, identifiable, truth, relative_error, "
        "note; overlay; arm/base condition numbers), report_md (the table as markdown), condition_number, "
        "not_identifiable (names), params_url"))


@router.post("/identify", status_code=202, response_model=JobAccepted,
             responses={404: {"description": "An unknown run"}, 403: {"description": "A run of another session"}})
async def start_identification(request: Request, body: IdentifyRequest, caller: CallerDep) -> Response:
    """Identify the robot's parameters from stored runs of a session (its secret, or the instructor token)
    and/or uploaded CSV logs; poll ``status_url``; the params overlay YAML is at ``/identify/{id}/params.yaml``."""
    owner: str | None = None
    if body.session_id is not None:
        session = request.app.state.manager.get(body.session_id)
        if session is None:
            raise HTTPException(404, f"session_id: no session {body.session_id!r} (closed, or freed after being idle)")
        authorize_session(session, caller)
        owner = None if caller.instructor else session.id
    try:
        gathered = await blocking(request, lambda: gather_logs(body, run_store(request), owner))
    except IdentifyInputError as exc:
        raise HTTPException(exc.status, str(exc)) from None
    names = ", ".join(body.runs + [c.name for c in body.csv])
    job = request.app.state.jobs.submit(f"identify {names}"[:120], identify_job(body, gathered), kind=KIND,
                                        params={"session_id": body.session_id, "runs": body.runs,
                                                "csv": [c.name for c in body.csv]},
                                        client=client_key(request, caller))
    accepted = JobAccepted(job_id=job.id, status=job.status, status_url=f"/identify/{job.id}", secret=job.secret)
    return SafeJSONResponse(accepted.model_dump(), status_code=202, headers={"Location": accepted.status_url})


def _job(request: Request, job_id: str) -> Job:
    job = request.app.state.jobs.get(job_id)
    if job is None or job.kind != KIND:
        raise HTTPException(404, f"no identification {job_id!r} (unknown, or dropped from the job list)")
    return job


@router.get("/identify/{job_id}", response_model=IdentificationView)
def get_identification(request: Request, job_id: IdentifyId) -> IdentificationView:
    """Status; once done the report: each parameter with its standard error (or "not identifiable"), the
    condition number, notes."""
    view = _job(request, job_id).view()
    del view["name"]
    return IdentificationView(**view)


@router.get("/identify/{job_id}/params.yaml", response_class=Response,
            responses={200: {"content": {"application/yaml": {}},
                             "description": "Params overlay: a scenario's params or controller.model_params"}})
def get_identified_params(request: Request, job_id: IdentifyId) -> Response:
    job = _job(request, job_id)
    if job.status != "done" or job.result is None:
        raise HTTPException(409, f"identification {job_id} is {job.status}; its parameters come when it is done")
    return Response(overlay_yaml(job.result), media_type="application/yaml",
                    headers={"Content-Disposition": f'attachment; filename="params-{job_id}.yaml"'})

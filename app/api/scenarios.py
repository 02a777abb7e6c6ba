"""REST routes of headless scenario runs and their jobs, and the shipped scenarios."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path, Query, Request, Response

from app.api.dependencies import (
    ERRORS,
    run_store,
)
from app.api.errors import FiniteJSONRoute, SafeJSONResponse
from app.api.models import (
    JobAccepted,
    JobView,
    ScenarioInfo,
    ScenarioRunResult,
)
from app.lab.jobs import Job, run_headless
from app.lab.store import RunStore, StoreError
from sim.scenario import Scenario

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS)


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
    job = request.app.state.jobs.submit(scenario.name, _scenario_job(run_store(request), scenario))
    if not background and scenario.timing.n_steps <= settings.sync_max_samples and job.done.wait(settings.sync_timeout):
        if job.status == "done" and job.result is not None:
            return ScenarioRunResult(**job.result)
        if isinstance(job.exception, StoreError):
            raise job.exception  # 503 (locked) or 507 (full), see app.api.errors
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

"""REST routes of headless scenario runs and their jobs, and the shipped scenarios.

Every run is a job of the fair queue (:class:`~app.lab.jobs.JobQueue`, keyed by the client's address;
the instructor counts as one client) with a CPU budget (``Settings.job_cpu_s``): a run whose lower-bound
estimate is over it is refused up front (422), one that passes it while running ends ``cancelled: over
budget`` with its run so far stored. A short run's request waits for it on the event loop (no thread
held); ``DELETE /jobs/{id}`` cancels with the job's secret or the instructor token.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import Annotated, Any

from fastapi import APIRouter, Header, HTTPException, Path, Query, Request, Response

from app.api.auth import same_secret
from app.api.dependencies import (
    ERRORS,
    CallerDep,
    client_key,
    run_store,
)
from app.api.errors import FiniteJSONRoute, SafeJSONResponse
from app.api.models import (
    JobAccepted,
    JobView,
    ScenarioInfo,
    ScenarioRunResult,
)
from app.lab.budget import Deadline, check_up_front
from app.lab.jobs import Job, RunOverBudgetError, run_headless_stored
from app.lab.store import RunStore
from experiments.store_errors import StoreError, disk_full
from sim.scenario import Scenario

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS)

JOB_SECRET_HEADER = "X-Job-Secret"


# ----- headless scenarios -------------------------------------------------------
def _outcome(result: dict[str, Any]) -> dict[str, Any]:
    return {**result, "result_url": f"/runs/{result['run_id']}"}


def _scenario_job(store: RunStore, scenario: Scenario, cpu_s: float) -> Callable[[Job], dict[str, Any]]:
    def work(job: Job) -> dict[str, Any]:
        def progress(fraction: float) -> None:
            job.progress = fraction

        try:
            return _outcome(run_headless_stored(store, scenario, progress, job.cancel, Deadline(cpu_s)))
        except RunOverBudgetError as exc:
            exc.result = _outcome(exc.result or {})  # the run so far is kept
            exc.args = (f"{exc}; the run so far is stored: {exc.result['result_url']}",)
            raise

    return work


async def wait_done(job: Job, timeout: float) -> bool:
    """Wait on the event loop (no thread held) up to ``timeout`` s for ``job`` to end."""
    end = time.monotonic() + timeout
    pause = 0.002
    while not job.done.is_set():
        left = end - time.monotonic()
        if left <= 0:
            return False
        await asyncio.sleep(min(pause, left))
        pause = min(2 * pause, 0.05)
    return True


@router.post("/scenarios/run", response_model=ScenarioRunResult, tags=["scenarios"],
             responses={202: {"model": JobAccepted, "description": "Queued as a job"}})
async def run_scenario_endpoint(request: Request, scenario: Scenario, caller: CallerDep, background: Annotated[
        bool, Query(description="Always queue as a job")] = False) -> Response | ScenarioRunResult:
    """Run a Scenario headless. Short runs (duration x rate up to ``sync_max_samples``) answer
    with metrics and run id; longer ones (or slower than ``sync_timeout`` s) answer 202 with a job
    (its ``secret`` cancels it: ``DELETE /jobs/{id}``). A run clearly over the CPU budget is refused (422)."""
    settings = request.app.state.settings
    check_up_front(scenario, settings.job_cpu_s, "one job (MMLAB_JOB_CPU_S)")
    job = request.app.state.jobs.submit(scenario.name, _scenario_job(run_store(request), scenario, settings.job_cpu_s),
                                        client=client_key(request, caller))
    if not background and scenario.timing.n_steps <= settings.sync_max_samples and await wait_done(job, settings.sync_timeout):
        if job.status == "done" and job.result is not None:
            return ScenarioRunResult(**job.result)
        if isinstance(job.exception, StoreError) or (job.exception is not None and disk_full(job.exception)):
            raise job.exception  # 503 (locked) or 507 (full), see app.api.errors
        raise HTTPException(422, f"the run ended {job.status}: {job.error}")
    accepted = JobAccepted(job_id=job.id, status=job.status, status_url=f"/jobs/{job.id}", secret=job.secret)
    return SafeJSONResponse(accepted.model_dump(), status_code=202, headers={"Location": accepted.status_url})


def _job_or_404(request: Request, job_id: str) -> Job:
    job = request.app.state.jobs.get(job_id)
    if job is None:
        raise HTTPException(404, f"no job {job_id!r}")
    return job


def _view(job: Job) -> JobView:
    view = job.view()
    result = view.pop("result")
    url = result.get("result_url") if result else None
    # other kinds of job (an identification) show their result at their result_url
    return JobView(**view, result=result if job.kind == "scenario" else None, result_url=url)


@router.get("/jobs/{job_id}", response_model=JobView, tags=["scenarios"])
async def get_job(request: Request, job_id: Annotated[str, Path(max_length=64)]) -> JobView:
    """Progress of a queued run; ``result_url`` once done (or once cancelled over budget: the run so far)."""
    return _view(_job_or_404(request, job_id))


@router.delete("/jobs/{job_id}", response_model=JobView, tags=["scenarios"])
async def cancel_job(request: Request, job_id: Annotated[str, Path(max_length=64)], caller: CallerDep,
                     secret: Annotated[str | None, Header(alias=JOB_SECRET_HEADER, max_length=200,
                                                          description="The job's secret (from its 202)")] = None
                     ) -> JobView:
    """Cancel a queued or running job (its secret in ``X-Job-Secret``, or the instructor token): a queued job
    ends at once, a running one at its next chunk (``cancelled``); 409 if it has already ended."""
    job = _job_or_404(request, job_id)
    if not caller.instructor and not (secret and same_secret(secret, job.secret)):
        if secret is None and caller.anonymous:
            raise HTTPException(401, f"send the job's secret in the {JOB_SECRET_HEADER} header (or the instructor token)")
        raise HTTPException(403, "this secret does not cancel that job")
    if job.status not in ("queued", "running"):
        raise HTTPException(409, f"job {job_id} has already ended ({job.status})")
    request.app.state.jobs.cancel(job_id, "cancelled: by " + ("the instructor" if caller.instructor else "its owner"))
    return _view(job)


@router.get("/scenarios", response_model=list[ScenarioInfo], tags=["scenarios"])
def list_scenarios() -> list[dict[str, str]]:
    """The shipped scenarios."""
    from experiments.shipped_scenarios import load_named, scenario_names

    return [{"name": n, "description": load_named(n).description} for n in scenario_names()]


@router.get("/scenarios/{name}", response_model=Scenario, tags=["scenarios"])
def get_scenario(name: Annotated[str, Path(max_length=100)]) -> Scenario:
    """A shipped scenario, to edit and POST to /scenarios/run."""
    from experiments.shipped_scenarios import load_named

    try:
        return load_named(name)
    except KeyError as exc:
        raise HTTPException(404, exc.args[0]) from None

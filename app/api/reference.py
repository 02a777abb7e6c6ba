"""REST routes that describe the lab: the Scenario schema, the validation tests, health."""

from __future__ import annotations

import functools
from typing import Any

from fastapi import APIRouter, Request

from app.api.dependencies import (
    ERRORS,
    console_port,
    console_url,
)
from app.api.errors import FiniteJSONRoute
from app.api.models import (
    Health,
    ValidationTestInfo,
)
from sim.scenario import scenario_json_schema

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS)


# ----- reference --------------------------------------------------------------------
@router.get("/schema/scenario", tags=["reference"])
def scenario_schema() -> dict[str, Any]:
    """JSON schema of a Scenario (the body of POST /scenarios/run)."""
    return scenario_json_schema()


@router.get("/validation-tests", response_model=list[ValidationTestInfo], tags=["reference"])
def validation_tests() -> list[dict[str, str]]:
    """The thesis's nine model verification tests and the slipping base's (v10), names for
    POST /sessions/{id}/tests/{name}."""
    from experiments.validation import ALL_TESTS

    return [{"name": t.name, "title": t.title} for t in ALL_TESTS]


@functools.lru_cache(maxsize=1)
def _package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mmlab")
    except PackageNotFoundError:
        return "unknown"


@router.get("/health", response_model=Health, tags=["reference"])
async def health(request: Request) -> Health:
    """Liveness, load and the console's real port (on the event loop: never behind a thread pool)."""
    state = request.app.state
    return Health(status="ok", version=_package_version(), sessions=len(state.manager.list()), max_sessions=state.manager.max_sessions,
                  jobs_pending=state.jobs.pending(), console=state.console is not None and bool(getattr(state.console, "alive", True)),
                  viser_port=console_port(state),
                  console_url=console_url(request))

"""The REST API's router (OpenAPI at /docs): every resource's routes, in the order the docs list them.

Every session action calls the same :class:`~app.lab.session.LiveSession` the browser console
shows, so a change made here appears live in that tab (the console refreshes on
``session.version``). Nothing here computes physics.
"""

from __future__ import annotations

from fastapi import APIRouter

from app.api import classroom, identify, labs, reference, runs, scenarios, sessions, sweeps
from app.api.dependencies import ERRORS
from app.api.errors import FiniteJSONRoute

router = APIRouter(route_class=FiniteJSONRoute, responses=ERRORS)
for part in (sessions, scenarios, runs, reference, sweeps, identify, labs, classroom):
    router.include_router(part.router)

__all__ = ["router"]

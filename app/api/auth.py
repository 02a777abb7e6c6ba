"""Who may do what over REST.

Two kinds of credentials, both sent as headers and never logged or echoed:

- the instructor token, ``Authorization: Bearer <token>``: acts on every
  session, lists all sessions, deletes runs (and later drives the hardware);
- a session's secret, ``X-Session-Secret: <secret>`` (returned once when the
  session is created): acts on that session only. Several secrets may be
  sent comma-separated to list several of one's own sessions.

No credentials -> 401; credentials that do not grant the action -> 403.
Secrets and tokens are compared with :func:`secrets.compare_digest`.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from app.lab.session import LiveSession

SECRET_HEADER = "X-Session-Secret"

_bearer = HTTPBearer(auto_error=False, description="Instructor token")
_secret = APIKeyHeader(name=SECRET_HEADER, auto_error=False, description="The session's secret (from POST /sessions)")


def same_secret(a: str, b: str) -> bool:
    """Constant-time comparison of two credentials."""
    return secrets.compare_digest(a.encode("utf-8"), b.encode("utf-8"))


_same = same_secret


@dataclass(frozen=True)
class Caller:
    """The credentials a request carries (already checked for the instructor)."""

    instructor: bool
    secrets: tuple[str, ...]

    def __repr__(self) -> str:  # never show credentials
        return f"Caller(instructor={self.instructor}, secrets={len(self.secrets)})"

    @property
    def anonymous(self) -> bool:
        return not self.instructor and not self.secrets

    def opens(self, session: LiveSession) -> bool:
        """Whether this caller may act on ``session``."""
        return self.instructor or any(_same(s, session.secret) for s in self.secrets)


async def get_caller(request: Request, bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
                     secret: Annotated[str | None, Depends(_secret)]) -> Caller:
    """FastAPI dependency: read and check the request's credentials (on the event loop: it never blocks)."""
    instructor = False
    if bearer is not None:
        token: str = request.app.state.instructor_token
        if not _same(bearer.credentials, token):
            raise HTTPException(403, "the instructor token is not valid")
        instructor = True
    parts = tuple(p.strip() for p in (secret or "").split(",") if p.strip())
    return Caller(instructor, parts)


async def require_instructor(caller: Annotated[Caller, Depends(get_caller)]) -> Caller:
    """FastAPI dependency: instructor-only actions."""
    if caller.instructor:
        return caller
    status = 401 if caller.anonymous else 403
    raise HTTPException(status, "this action is for the instructor: send 'Authorization: Bearer <instructor token>'")


def authorize_session(session: LiveSession, caller: Caller) -> None:
    """Raise 401/403 unless ``caller`` may act on ``session``."""
    if caller.opens(session):
        return
    if caller.anonymous:
        raise HTTPException(401, f"session {session.id} needs its secret in the {SECRET_HEADER} header (or the instructor token)")
    raise HTTPException(403, f"this secret does not open session {session.id}: a student may act only on their own session")

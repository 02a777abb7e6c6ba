"""The server's settings: one pydantic-settings class, every field read from ``MMLAB_<NAME>``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, SecretStr, ValidationError, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.api.client_address import parse_networks
from app.lab.store import RunStore

ENV_PREFIX = "MMLAB_"

Port = Annotated[int, Field(ge=0, le=65535)]


class Settings(BaseSettings):
    """Server settings; each field ``name`` is read from the environment variable ``MMLAB_<NAME>``
    (constructor arguments win over the environment)."""

    model_config = SettingsConfigDict(env_prefix=ENV_PREFIX, extra="forbid")

    host: str = "127.0.0.1"
    """Interface for both the REST API and the console (viser has no authentication: keep it local)."""
    port: Port = 8000
    """REST API port."""
    viser_port: Port = 8080
    """Console port (0 = any free port; a busy port is replaced by the next free one)."""
    data_dir: Path = Path("data")
    """Folder of the run store (``runs.db``, SQLite WAL)."""
    instructor_token: SecretStr | None = None
    """``Authorization: Bearer`` token for instructor actions; generated and printed once when unset."""
    max_sessions: Annotated[int, Field(ge=1, le=500)] = 31
    """Live sessions at once: a class of 30 browser tabs and the instructor's place, which a 2-core machine
    keeps within 100 ms of real time with the console publishing (``bench/sessions_load.py --sessions 30``)."""
    idle_timeout: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 1800.0
    """Seconds without a change after which a session is freed."""
    tick_hz: Annotated[float, Field(gt=0.0, le=1000.0)] = 100.0
    """Rate of the session tick thread (Hz)."""
    lock_timeout: Annotated[float, Field(gt=0.0, le=60.0)] = 2.0
    """Longest a request waits for a busy session (s) before 503."""
    sync_max_samples: Annotated[int, Field(ge=0)] = 60_000
    """POST /scenarios/run answers synchronously up to this many samples (duration x rate)."""
    sync_timeout: Annotated[float, Field(gt=0.0, le=600.0)] = 20.0
    """... and if the run ends within this many seconds; otherwise 202 with a job."""
    job_workers: Annotated[int, Field(ge=1, le=16)] = 2
    """Threads running headless scenarios and sweeps; one client runs on at most all but one of them."""
    max_jobs: Annotated[int, Field(ge=1, le=1000)] = 16
    """Jobs queued or running at once (503 beyond)."""
    max_jobs_per_client: Annotated[int, Field(ge=1, le=1000)] = 4
    """Jobs one client (its address; the instructor counts as one) may have queued or running (503 beyond)."""
    job_cpu_s: Annotated[float, Field(gt=0.0, le=86_400.0, allow_inf_nan=False)] = 600.0
    """CPU seconds one job may take: refused up front when its lower-bound estimate is over, else it ends
    ``cancelled: over budget`` (its run so far kept) once spent, or early once its progress projects twice that."""
    request_cpu_s: Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)] = 10.0
    """CPU seconds one request may ask for (POST /sessions/{id}/advance): refused up front when over."""
    work_workers: Annotated[int, Field(ge=1, le=64)] = 1
    """Threads of the pool that runs blocking requests (advance, building sessions, loading scenarios); one
    leaves the other core of a 2-core machine to the live sessions and the API."""
    work_queue: Annotated[int, Field(ge=0, le=1000)] = 8
    """Blocking requests waiting for that pool beyond its threads; more get 503 with Retry-After."""
    max_downloads: Annotated[int, Field(ge=1, le=100)] = 4
    """Trace downloads (CSV, JSON) streaming at once; more get 503 with Retry-After."""
    max_body_kb: Annotated[int, Field(ge=1, le=100_000)] = 1024
    """Largest request body (KiB); a larger one gets 413."""
    sessions_cpu: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = 0.7
    """Share of one core the live sessions' tick thread may spend computing; split fairly between the running
    sessions, a session over its share runs slower than real time (its lag says by how much)."""
    max_sessions_per_client: Annotated[int, Field(ge=1, le=500)] = 4
    """Live sessions one client (its address) may open over REST; the instructor has no cap."""
    instructor_slots: Annotated[int, Field(ge=0, le=100)] = 1
    """Places of ``max_sessions`` only the instructor may take."""
    fresh_timeout: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 120.0
    """Seconds after which a session never changed since it was opened is freed."""
    shutdown_timeout: Annotated[float, Field(gt=0.0, le=60.0, allow_inf_nan=False)] = 3.0
    """Seconds SIGTERM waits for open requests before the server stops (running jobs end ``interrupted``)."""
    console: bool = True
    """Start the viser console (False: REST only)."""
    console_process: bool = True
    """Run the console in a process of its own, so that drawing the tabs never holds up the REST API
    (False: in the server's process; a server on the robots always keeps it there)."""
    store_timeout: Annotated[float, Field(gt=0.0, le=60.0, allow_inf_nan=False)] = 2.0
    """Longest a read or write waits for a store another connection has locked (s) before 503."""
    store_max_mb: Annotated[float | None, Field(gt=0.0, allow_inf_nan=False)] = None
    """Size limit of runs.db (MB; unset: the disk's); saving beyond it fails as on a full disk (507)."""
    resume_sweeps: bool = True
    """Resume at start-up the sweeps a crash or a shutdown cut short (else: POST /sweeps/{id}/resume)."""
    request_read_timeout: Annotated[float, Field(gt=0.0, le=600.0, allow_inf_nan=False)] = 10.0
    """Seconds a request may take to arrive whole (headers and body), and a new connection to send its first
    byte; slower ones get 408 and are closed (slowloris)."""
    max_reading: Annotated[int, Field(ge=1, le=10_000)] = 1000
    """Connections that may be part-way through sending a request at once; one more closes the one reading the
    longest (408). A request that arrives in one piece is never counted."""
    keep_alive_timeout: Annotated[float, Field(gt=0.0, le=600.0, allow_inf_nan=False)] = 5.0
    """Seconds an idle kept-alive connection stays open between requests."""
    trusted_proxies: str = ""
    """Comma-separated addresses or networks of the reverse proxies in front of the server (e.g.
    ``127.0.0.1`` for nginx on the same machine). Only a connection from one of them may name the client
    in ``X-Forwarded-For``, ``Forwarded`` or ``X-Real-IP``; empty (the default): those headers are ignored
    and every client is its connection's address (otherwise anyone could pose as many clients)."""
    switch_interval: Annotated[float, Field(gt=0.0, le=0.1)] = 0.001
    """Python's thread switch interval while serving (s): short, so the tick thread never waits long for the GIL."""

    @field_validator("trusted_proxies")
    @classmethod
    def _networks(cls, value: str) -> str:
        parse_networks(value)
        return value

    @classmethod
    def from_env(cls, **overrides: Any) -> Settings:
        """Defaults, then ``MMLAB_*`` variables, then ``overrides`` (None values ignored); a bad value raises
        one ``ValueError`` naming its variable."""
        try:
            return cls(**{k: v for k, v in overrides.items() if v is not None})
        except ValidationError as exc:
            problems = "; ".join(f"{ENV_PREFIX}{'.'.join(map(str, e['loc'])).upper()}: {e['msg']}" for e in exc.errors())
            raise ValueError(f"bad settings: {problems}") from None

    @property
    def db_path(self) -> Path:
        return self.data_dir / "runs.db"

    def open_store(self) -> RunStore:
        """The run store these settings describe (raises :class:`StoreError`)."""
        max_bytes = None if self.store_max_mb is None else int(self.store_max_mb * 1e6)
        return RunStore(self.db_path, busy_timeout=self.store_timeout, max_bytes=max_bytes)

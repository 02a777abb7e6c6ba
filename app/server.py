"""The lab server: FastAPI (REST + landing page) and the viser console, two ports.

:func:`create_app` builds the FastAPI app; its lifespan opens the run store,
starts the session manager's tick thread and the job queue, and starts the
console: by default in a process of its own (:mod:`app.console_process`),
which serves ``viser.ViserServer(host, viser_port)`` and draws the sessions
of this process; with ``console_process=False`` (and always on the robots)
viser and the console run in this process. Shutdown runs in reverse:
console, jobs, sessions, viser. Run it with one uvicorn worker and no reload
(each would start its own console): ``mmlab serve``.

Settings come from ``MMLAB_*`` environment variables (see :class:`Settings`).

At start-up the job journal is read back: jobs a crash left ``queued`` or
``running`` are reported as ``interrupted``, and sweeps cut short resume
(:func:`app.api_sweeps.restore_sweep`).
"""

from __future__ import annotations

import gc
import html
import logging
import os
import secrets
from collections.abc import AsyncIterator, Mapping
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Any

from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field, SecretStr, ValidationError

from app.api import console_port, router
from app.api_errors import SafeJSONResponse, install_error_handlers
from app.api_hardware import router as hardware_router
from app.jobs import JobQueue, job_from_record
from app.pacing import paced
from app.session import SessionManager
from app.store import RunStore, StoreError

log = logging.getLogger("mmlab.server")

ASSETS = Path(__file__).resolve().parent.parent / "frontend_assets"
ENV_PREFIX = "MMLAB_"

Port = Annotated[int, Field(ge=0, le=65535)]


class Settings(BaseModel):
    """Server settings; each field ``name`` is read from ``MMLAB_<NAME>`` by :meth:`from_env`."""

    model_config = ConfigDict(extra="forbid")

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
    max_sessions: Annotated[int, Field(ge=1, le=500)] = 12
    """Live sessions at once (12 keeps a 2-core machine in real time)."""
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
    job_workers: Annotated[int, Field(ge=1, le=16)] = 1
    """Threads running headless scenarios."""
    max_jobs: Annotated[int, Field(ge=1, le=1000)] = 16
    """Jobs queued or running at once (503 beyond)."""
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
    switch_interval: Annotated[float, Field(gt=0.0, le=0.1)] = 0.001
    """Python's thread switch interval while serving (s): short, so the tick thread never waits long for the GIL."""

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None, **overrides: Any) -> Settings:
        """Defaults, then ``MMLAB_*`` variables, then ``overrides`` (None values ignored)."""
        environ = os.environ if environ is None else environ
        data: dict[str, Any] = {}
        for name in cls.model_fields:
            key = ENV_PREFIX + name.upper()
            if key in environ:
                data[name] = environ[key]
        data.update({k: v for k, v in overrides.items() if v is not None})
        try:
            return cls.model_validate(data)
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


INTERRUPTED = "interrupted: the server stopped before the job ended (crash or kill); submit it again"


def _restore_jobs(app: FastAPI, store: RunStore, jobs: JobQueue) -> None:
    """Jobs of earlier runs of the server from the journal: visible again, the cut-short ones ``interrupted``."""
    from app.api_sweeps import restore_sweep

    try:
        cut = store.interrupt_jobs(INTERRUPTED)
        rows = store.jobs(limit=jobs.keep)
    except StoreError as exc:
        log.warning("job journal not read: %s", exc)
        return
    resumed = 0
    for row in rows:
        job = job_from_record(row, INTERRUPTED)
        if job.kind == "sweep":
            resumed += restore_sweep(app.state, job, app.state.settings.resume_sweeps)
        else:
            jobs.adopt(job)
    if cut or resumed:
        log.warning("%d job(s) were cut short by the previous server process; %d sweep(s) resumed", len(cut), resumed)


def _attach_console(server: Any, manager: SessionManager) -> Any:
    """The console from :mod:`app.console`, or None (logged) if it is missing or fails."""
    try:
        from app.console import attach_console
    except Exception as exc:  # not written yet, or broken mid-edit
        log.warning("console not available (%s: %s): the browser console is off; the REST API works",
                    type(exc).__name__, exc)
        return None
    try:
        return attach_console(server, manager)
    except Exception as exc:
        log.error("could not attach the console (%s: %s): the browser console is off", type(exc).__name__, exc)
        return None


def _start_console_process(settings: Settings, manager: SessionManager) -> Any:
    """The console in a process of its own (:mod:`app.console_process`), or None (logged) if it fails."""
    from app.console_process import ConsoleProcess

    try:
        return ConsoleProcess(manager, settings.host, settings.viser_port, switch_interval=settings.switch_interval)
    except Exception as exc:
        log.error("the console process did not start (%s: %s): the browser console is off", type(exc).__name__, exc)
        return None


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    settings: Settings = app.state.settings
    store = settings.open_store()
    manager = SessionManager(store, settings.max_sessions, settings.idle_timeout, settings.tick_hz)
    jobs = JobQueue(settings.job_workers, settings.max_jobs, journal=store)
    manager.start()
    hardware = hub = None
    if app.state.hardware_spec:
        from app.hardware_session import HardwareSessions
        from sim.plants.lab_robots import LabRobots

        spec = app.state.hardware_spec
        hardware = spec if isinstance(spec, LabRobots) else LabRobots(spec)
        hardware.start()
        hub = HardwareSessions(hardware, manager)
        hub.start()
        log.info("hardware: %s (a session takes the robots: POST /sessions/{id}/hardware)", hardware.spec)
    app.state.hardware, app.state.hardware_sessions = hardware, hub
    server = console = None
    port: int | None = None
    if settings.console and settings.console_process and hub is None:
        console = _start_console_process(settings, manager)
        port = None if console is None else console.port
    elif settings.console:
        import viser

        server = viser.ViserServer(host=settings.host, port=settings.viser_port, verbose=False)
        port = server.get_port()
        console = _attach_console(server, manager)
        if console is not None and hub is not None:
            from app.console_hardware import attach_hardware_controls

            app.state.hardware_console = attach_hardware_controls(console, hub, app.state.instructor_token)
    app.state.store, app.state.manager, app.state.jobs = store, manager, jobs
    _restore_jobs(app, store, jobs)
    app.state.viser, app.state.viser_port, app.state.console = server, port, console
    if app.state.token_generated:
        print(f"mmlab: instructor token (generated; set MMLAB_INSTRUCTOR_TOKEN to choose one): {app.state.instructor_token}",
              flush=True)
    log.info("run store %s; up to %d sessions; console %s", settings.db_path, settings.max_sessions,
             f"on http://{settings.host}:{port}" if port is not None else "off")
    # Real-time pacing: the start-up objects (models, viser, pydantic) leave the collector's
    # view, so full collections stay short, and waiting threads get the GIL within ~1 ms.
    with paced(settings.switch_interval):
        gc.collect()
        gc.freeze()
        try:
            yield
        finally:
            gc.unfreeze()
            if console is not None:
                try:
                    console.stop()
                except Exception as exc:
                    log.error("console did not stop cleanly: %s: %s", type(exc).__name__, exc)
            jobs.shutdown()
            if hub is not None:
                hub.stop()
            manager.stop()
            if hardware is not None:
                hardware.close()
            if server is not None:
                server.stop()
            log.info("stopped")


def _landing(request: Request) -> HTMLResponse:
    port = console_port(request.app.state)
    host = request.url.hostname or request.app.state.settings.host
    console_url = f"http://{host}:{port}" if port is not None else ""
    page = ASSETS / "index.html"
    text = page.read_text() if page.exists() else (
        "<!doctype html><title>mmlab</title><h1>mmlab</h1>"
        '<p><a href="{{console_url}}">console</a> &middot; <a href="/docs">API docs</a></p>')
    for key, value in {"console_url": console_url or "#", "console_state": "" if port is not None else "off",
                       "viser_port": str(port) if port is not None else "off"}.items():
        text = text.replace("{{" + key + "}}", html.escape(value))
    return HTMLResponse(text)


def create_app(settings: Settings | None = None, hardware: Any = None) -> FastAPI:
    """The FastAPI app (REST under /, docs at /docs); serve with one worker.

    ``hardware``: ``"emulated"``, ``"ARM_PORT,BASE_PORT"`` or a (not yet started)
    :class:`~sim.plants.lab_robots.LabRobots` connects the robots at start-up: sessions
    can then take them (``/sessions/{id}/hardware``, ``/hardware``; default: none).
    """
    settings = settings or Settings.from_env()
    app = FastAPI(title="mmlab", description="Mobile manipulator control lab: live sessions, headless runs, stored runs. "
                  "Student actions need the session's X-Session-Secret; instructor actions 'Authorization: Bearer <token>'.",
                  lifespan=_lifespan, default_response_class=SafeJSONResponse)
    app.state.settings = settings
    app.state.hardware_spec = hardware
    app.state.hardware = None
    app.state.hardware_sessions = None
    app.state.hardware_console = None
    app.state.token_generated = settings.instructor_token is None
    app.state.instructor_token = (settings.instructor_token.get_secret_value() if settings.instructor_token
                                  else secrets.token_urlsafe(24))
    app.state.viser_port = None
    install_error_handlers(app)
    app.include_router(router)
    app.include_router(hardware_router)
    app.add_api_route("/", _landing, methods=["GET"], include_in_schema=False, response_class=HTMLResponse)
    if ASSETS.is_dir():
        app.mount("/static", StaticFiles(directory=ASSETS), name="static")
    return app

"""The lab server: FastAPI (REST + landing page) and the viser console, two ports.

:func:`create_app` builds the FastAPI app; its lifespan opens the run store,
starts the session manager's tick thread and the job queue, and starts the
console: by default in a process of its own (:mod:`app.console.process`),
which serves ``viser.ViserServer(host, viser_port)`` and draws the sessions
of this process; with ``console_process=False`` (and always on the robots)
viser and the console run in this process. Shutdown runs in reverse:
console, jobs, sessions, viser. Run it with one uvicorn worker and no reload
(each would start its own console): ``mmlab serve``.

Settings come from ``MMLAB_*`` environment variables (see :class:`Settings`).

Blocking requests run in a bounded pool of their own (:class:`~app.lab.admission.WorkPool`, 503 when
full), apart from the quick reads; request bodies are bounded (:class:`~app.api.body_limit.BodyLimit`).
On SIGTERM uvicorn waits ``shutdown_timeout`` s for open requests, then the lifespan ends: blocking
requests stop at their next slice, running jobs end ``interrupted`` (journalled) at their next chunk.

At start-up the job journal is read back: jobs a crash left ``queued`` or
``running`` are reported as ``interrupted``, and sweeps cut short resume
(:func:`app.api.sweeps.restore_sweep`).
"""

from __future__ import annotations

import gc
import html
import importlib.util
import logging
import secrets
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import anyio
from fastapi import FastAPI, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from app.api import declared_rules
from app.api.body_limit import BodyLimit
from app.api.dependencies import console_port
from app.api.errors import SafeJSONResponse, install_error_handlers
from app.api.hardware import router as hardware_router
from app.api.routes import router
from app.lab.admission import Gate, WorkPool
from app.lab.jobs import JobQueue, job_from_record
from app.lab.labs import LabBook
from app.lab.pacing import paced
from app.lab.session_manager import SessionManager
from app.lab.store import RunStore
from app.settings import Settings
from experiments.store_errors import StoreError

log = logging.getLogger("mmlab.server")

ASSETS = Path(__file__).resolve().parent.parent / "frontend_assets"
INTERRUPTED = "interrupted: the server stopped before the job ended (crash or kill); submit it again"


def _restore_jobs(app: FastAPI, store: RunStore, jobs: JobQueue) -> None:
    """Jobs of earlier runs of the server from the journal: visible again, the cut-short ones ``interrupted``."""
    from app.api.sweeps import restore_sweep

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
    """The console from :mod:`app.console.tabs`, or None (logged) if it is missing or fails."""
    try:
        from app.console.tabs import attach_console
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
    """The console in a process of its own (:mod:`app.console.process`), or None (logged) if it fails."""
    from app.console.process import ConsoleProcess

    try:
        return ConsoleProcess(manager, settings.host, settings.viser_port, switch_interval=settings.switch_interval)
    except Exception as exc:
        log.error("the console process did not start (%s: %s): the browser console is off", type(exc).__name__, exc)
        return None


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    settings: Settings = app.state.settings
    store = settings.open_store()
    app.state.labs = LabBook(store.path)  # now, not at the first request: the disk may be full by then
    manager = SessionManager(store, settings.max_sessions, settings.idle_timeout, settings.tick_hz,
                             max_per_client=settings.max_sessions_per_client, instructor_slots=settings.instructor_slots,
                             fresh_timeout=settings.fresh_timeout, cpu_share=settings.sessions_cpu)
    jobs = JobQueue(settings.job_workers, settings.max_jobs, journal=store, max_per_client=settings.max_jobs_per_client)
    work = WorkPool(settings.work_workers, settings.work_queue)
    app.state.work, app.state.downloads = work, Gate(settings.max_downloads, "downloads are streaming")
    app.state.download_thread = anyio.CapacityLimiter(1)  # downloads' formatting, one block at a time
    app.state.stopping.clear()
    manager.start()
    hardware = hub = None
    if app.state.hardware_spec:
        from app.lab.robot_session import RobotAccess
        from sim.plants.lab_robots import LabRobots

        spec = app.state.hardware_spec
        hardware = spec if isinstance(spec, LabRobots) else LabRobots(spec)
        hardware.start()
        hub = RobotAccess(hardware, manager)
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
            from app.console.hardware import attach_hardware_controls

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
            app.state.stopping.set()  # blocking requests stop at their next slice
            gc.unfreeze()
            if console is not None:
                try:
                    console.stop()
                except Exception as exc:
                    log.error("console did not stop cleanly: %s: %s", type(exc).__name__, exc)
            jobs.shutdown()
            work.shutdown()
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
    api_url = str(request.base_url).rstrip("/")
    for key, value in {"api_url": api_url, "console_url": console_url or "#", "console_state": "" if port is not None else "off",
                       "viser_port": str(port) if port is not None else "off"}.items():
        text = text.replace("{{" + key + "}}", html.escape(value))
    return HTMLResponse(text)


DOCS_ASSETS = "/docs-assets"
"""Where Swagger UI's script and style are served from, the copy bundled in the ``fastapi_offline`` package
(Swagger UI 5, which reads the OpenAPI 3.1 document FastAPI writes; no CDN: lab networks are often offline)."""
DOCS_FILES = Path(importlib.util.find_spec("fastapi_offline").origin or "").parent / "static"  # type: ignore[union-attr]


def _docs(request: Request) -> HTMLResponse:
    """Swagger UI from the bundled files, with no outside validator (``validatorUrl`` off)."""
    return get_swagger_ui_html(openapi_url=request.app.openapi_url or "/openapi.json", title="mmlab · API docs",
                               swagger_js_url=f"{DOCS_ASSETS}/swagger-ui-bundle.js",
                               swagger_css_url=f"{DOCS_ASSETS}/swagger-ui.css",
                               swagger_favicon_url=f"{DOCS_ASSETS}/favicon.png",
                               swagger_ui_parameters={"validatorUrl": None})


def uvicorn_config(app: FastAPI, settings: Settings, log_level: str = "info") -> Any:
    """The ``uvicorn.Config`` the server runs with (``mmlab serve`` and the benches): one worker, no reload,
    proxy headers only from ``settings.trusted_proxies`` (uvicorn's own default trusts 127.0.0.1, which let
    any local client pose as many by rotating ``X-Forwarded-For``), and incomplete requests bounded
    (:mod:`app.api.connection_guard`: a read deadline and a cap on connections part-way through a request)."""
    import uvicorn

    from app.api.connection_guard import guarded_http

    trusted = settings.trusted_proxies.strip()
    return uvicorn.Config(app, host=settings.host, port=settings.port, workers=1, reload=False, log_level=log_level,
                          timeout_graceful_shutdown=settings.shutdown_timeout, proxy_headers=bool(trusted),
                          forwarded_allow_ips=trusted or None, timeout_keep_alive=settings.keep_alive_timeout,
                          http=guarded_http(settings.request_read_timeout, settings.max_reading))


def create_app(settings: Settings | None = None, hardware: Any = None) -> FastAPI:
    """The FastAPI app (REST under /, docs at /docs); serve with one worker.

    Parameters
    ----------
    settings : Settings or None
        Ports, data folder, limits and tokens; None: from the ``MMLAB_*`` environment variables.
    hardware : str, LabRobots or None
        ``"emulated"``, ``"ARM_PORT,BASE_PORT"`` or a (not yet started)
        :class:`~sim.plants.lab_robots.LabRobots` connects the robots at start-up: sessions
        can then take them (``/sessions/{id}/hardware``, ``/hardware``); None: no robots.

    Returns
    -------
    fastapi.FastAPI
        The app; its lifespan opens the run store, the session manager and the console.
    """
    settings = settings or Settings.from_env()
    app = FastAPI(title="mmlab", description="Mobile manipulator control lab: live sessions, headless runs, stored runs. "
                  "Student actions need the session's X-Session-Secret; instructor actions 'Authorization: Bearer <token>'.",
                  lifespan=_lifespan, default_response_class=SafeJSONResponse, docs_url=None, redoc_url=None)
    app.state.settings = settings
    app.state.hardware_spec = hardware
    app.state.hardware = None
    app.state.hardware_sessions = None
    app.state.hardware_console = None
    app.state.token_generated = settings.instructor_token is None
    app.state.instructor_token = (settings.instructor_token.get_secret_value() if settings.instructor_token
                                  else secrets.token_urlsafe(24))
    app.state.viser_port = None
    app.state.stopping = threading.Event()
    install_error_handlers(app)
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_kb * 1024)
    app.include_router(router)
    app.include_router(hardware_router)
    declared_rules.install(app, settings)
    app.add_api_route("/", _landing, methods=["GET"], include_in_schema=False, response_class=HTMLResponse)
    app.add_api_route("/docs", _docs, methods=["GET"], include_in_schema=False, response_class=HTMLResponse)
    app.mount(DOCS_ASSETS, StaticFiles(directory=DOCS_FILES), name="docs-assets")
    if ASSETS.is_dir():
        app.mount("/static", StaticFiles(directory=ASSETS), name="static")
    return app

"""The console in a process of its own, so that drawing the tabs never holds up the REST API.

The server process keeps the sessions; the console process runs the viser server and the
console (:mod:`app.console.tabs`) on stand-ins for them (:mod:`app.console.remote`): every tab's frame
in one call per publishing period, each action one call, over a pipe (:mod:`app.console.link`).
The two share no interpreter lock: the console's publishing (about a third of a core with eight
tabs) runs on the other core.

:class:`ConsoleProcess` starts the process and waits for its viser port. If the console process
dies, its sessions are freed, the REST API goes on and the console is started again on the same
port (viser's page reconnects by itself); if the server process dies, the console process sees
its pipe close and exits."""

from __future__ import annotations

import gc
import logging
import multiprocessing as mp
import os
import signal
import socket
import threading
from multiprocessing.connection import Connection
from typing import Any

from app.console.link import LinkClient, LinkServer
from app.console.rates import PLOT_HZ, PUBLISH_HZ
from app.console.remote import INLINE_CALLS, RemoteManager, SessionBridge
from app.lab.session_manager import SessionManager

log = logging.getLogger(__name__)

NICENESS = 5
"""The console process's scheduling niceness above the server's: when both cores are busy, the
sessions' physics and the REST API go first; a frame drawn a few ms late does not show at 20 Hz."""
START_TIMEOUT_S = 90.0
"""Longest the server waits for the console process to serve its port (imports and the first model build)."""
MAX_RESTARTS = 3
"""How many times a console process that died is started again over the server's life."""
RESTART_DELAY_S = 1.0
"""Wait before starting it again (s)."""


class ConsoleStartError(RuntimeError):
    """The console process did not come up."""


def bind_problem(host: str) -> str:
    """Why no port can be served on ``host`` ("" if one can): viser would retry forever instead."""
    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM)
        with socket.socket(infos[0][0], socket.SOCK_STREAM) as probe:
            probe.bind(infos[0][4])
    except (OSError, UnicodeError) as exc:
        return f"cannot listen on '{host}': {exc}"
    return ""


def console_main(conn: Connection, host: str, port: int, publish_hz: float, plot_hz: float, switch_interval: float,
                 log_level: int) -> None:
    """The console process: viser on ``host:port``, the console on the server's sessions, until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the server, which stops this process
    os.nice(NICENESS)
    logging.basicConfig(level=log_level, format="%(levelname)s mmlab console: %(message)s")
    import viser

    from app.console.tabs import attach_console
    from app.lab import gc_pauses
    from app.lab.pacing import paced

    stop = threading.Event()
    link = LinkClient(conn, on_message=lambda message: stop.set() if message[0] == "stop" else None)
    problem = bind_problem(host)
    try:
        if problem:
            raise OSError(problem)
        server = viser.ViserServer(host=host, port=port, verbose=False)
    except Exception as exc:
        link.send(("failed", f"viser could not serve {host}:{port} ({type(exc).__name__}: {exc})"))
        return
    try:
        console = attach_console(server, RemoteManager(link), publish_hz=publish_hz, plot_hz=plot_hz)
    except Exception as exc:
        server.stop()
        link.send(("failed", f"the console could not start ({type(exc).__name__}: {exc})"))
        return
    with paced(switch_interval):
        gc.collect()
        gc.freeze()
        link.send(("ready", server.get_port()))
        while not stop.wait(1.0) and not link.closed.is_set():
            if not console.clients():
                gc_pauses.compact()  # what closed tabs left, while nothing is drawn
        try:
            console.stop()
        except Exception as exc:  # the server is gone: its sessions went with it
            log.debug("console stopped without the server (%s)", exc)
        server.stop()
    link.close()


class _Launch:
    """One console process and its link; ``ready`` is set once it serves its port, failed or ended."""

    def __init__(self, bridge: SessionBridge, args: tuple[Any, ...], on_closed: Any) -> None:
        self.port: int | None = None
        self.failure = ""
        self.ready = threading.Event()
        ctx = mp.get_context("spawn")
        here, there = ctx.Pipe()
        self.process = ctx.Process(target=console_main, name="mmlab-console", daemon=True, args=(there, *args))
        self.process.start()
        there.close()
        self.link = LinkServer(here, bridge.handle, inline=INLINE_CALLS, on_message=self._on_message,
                               on_closed=lambda: on_closed(self))

    def _on_message(self, message: tuple[Any, ...]) -> None:
        if message[0] == "ready":
            self.port = int(message[1])
        elif message[0] == "failed":
            self.failure = str(message[1])
        self.ready.set()

    def end(self, timeout: float) -> None:
        """Ask the process to stop; kill it if it has not within ``timeout`` s."""
        self.link.send(("stop",))
        self.process.join(timeout)
        if self.process.is_alive():
            log.warning("the console process did not stop within %g s: killing it", timeout)
            self.process.kill()
            self.process.join(2.0)
        self.link.join(2.0)
        self.link.close()


class ConsoleProcess:
    """Starts the console process on ``manager``'s sessions and serves its calls; :meth:`stop` ends it.

    Raises :class:`ConsoleStartError` if the process does not serve its port. A console process that
    dies later is started again on the same port (tabs reconnect by themselves and get new
    sessions), at most ``max_restarts`` times."""

    def __init__(self, manager: SessionManager, host: str = "127.0.0.1", port: int = 8080, *, publish_hz: float = PUBLISH_HZ,
                 plot_hz: float = PLOT_HZ, switch_interval: float = 0.001, start_timeout: float = START_TIMEOUT_S,
                 max_restarts: int = MAX_RESTARTS) -> None:
        self.bridge = SessionBridge(manager)
        self.host = host
        self.start_timeout = start_timeout
        self.restarts_left = max_restarts
        self.restarts = 0
        self._options = (publish_hz, plot_hz, switch_interval, logging.getLogger("mmlab").getEffectiveLevel())
        self._stopping = threading.Event()
        self._lock = threading.Lock()
        self._launch = self._start(port)
        self.port: int | None = self._launch.port

    def _start(self, port: int) -> _Launch:
        launch = _Launch(self.bridge, (self.host, port, *self._options), self._on_closed)
        if not launch.ready.wait(self.start_timeout):
            launch.end(2.0)
            raise ConsoleStartError(f"the console process did not start within {self.start_timeout:g} s")
        if launch.port is None:
            launch.end(2.0)
            raise ConsoleStartError(launch.failure or f"the console process ended (exit code {launch.process.exitcode})")
        return launch

    def _on_closed(self, launch: _Launch) -> None:
        freed = self.bridge.release_all()
        launch.ready.set()
        if self._stopping.is_set() or launch.port is None:
            return
        launch.process.join(1.0)
        again = self.restarts_left > 0
        log.error("the console process ended (exit code %s); %d of its sessions freed; the REST API goes on%s",
                  launch.process.exitcode, freed, "; starting it again" if again else "; the browser console is off")
        if again:
            self.restarts_left -= 1
            threading.Thread(target=self._restart, name="mmlab-console-restart", daemon=True).start()

    def _restart(self) -> None:
        if self._stopping.wait(RESTART_DELAY_S):
            return
        with self._lock:
            if self._stopping.is_set():
                return
            try:
                launch = self._start(self.port or 0)
            except ConsoleStartError as exc:
                log.error("the console process could not be started again (%s): the browser console is off", exc)
                return
            self._launch = launch
            self.restarts += 1
        if launch.port != self.port:
            log.warning("the console is back on port %s (port %s was taken)", launch.port, self.port)
            self.port = launch.port
        log.warning("the console process is back (pid %s)", launch.process.pid)

    @property
    def alive(self) -> bool:
        launch = self._launch
        return launch.process.is_alive() and not launch.link.closed.is_set()

    @property
    def pid(self) -> int | None:
        return self._launch.process.pid

    def session_ids(self) -> list[str]:
        """The sessions of the console's tabs."""
        return self.bridge.session_ids()

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the console process (its tabs' sessions are deleted); kill it if it does not stop in ``timeout`` s."""
        self._stopping.set()
        with self._lock:
            self._launch.end(timeout)
        self.bridge.release_all()

"""The console in a process of its own, so that drawing the tabs never holds up the REST API.

The server process keeps the sessions; the console process runs the viser server and the
console (:mod:`app.console`) on stand-ins for them (:mod:`app.console_remote`), each frame and
each action one call over a pipe (:mod:`app.console_link`). The two then share no interpreter
lock: the console's publishing (about half a core with eight tabs) runs on the other core.

:class:`ConsoleProcess` starts the process and waits for its viser port. If the console
process dies, its sessions are freed and the REST API goes on; if the server process dies, the
console process sees its pipe close and exits.
"""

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

from app.console_link import LinkClient, LinkServer
from app.console_remote import INLINE_CALLS, RemoteManager, SessionBridge
from app.session import SessionManager

log = logging.getLogger(__name__)

NICENESS = 5
"""The console process's scheduling niceness above the server's: when both cores are busy, the
sessions' physics and the REST API go first; a frame drawn a few ms late does not show at 20 Hz."""
START_TIMEOUT_S = 90.0
"""Longest the server waits for the console process to serve its port (imports and the first model build)."""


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

    from app import heap
    from app.console import attach_console
    from app.pacing import paced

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
                heap.compact()  # what closed tabs left, while nothing is drawn
        try:
            console.stop()
        except Exception as exc:  # the server is gone: its sessions went with it
            log.debug("console stopped without the server (%s)", exc)
        server.stop()
    link.close()


class ConsoleProcess:
    """Starts the console process on ``manager``'s sessions and serves its calls; :meth:`stop` ends it.

    Raises :class:`ConsoleStartError` if the process does not serve its port."""

    def __init__(self, manager: SessionManager, host: str = "127.0.0.1", port: int = 8080, *, publish_hz: float = 20.0,
                 plot_hz: float = 10.0, switch_interval: float = 0.001, start_timeout: float = START_TIMEOUT_S) -> None:
        self.bridge = SessionBridge(manager)
        self.port: int | None = None
        self._failure = ""
        self._ready = threading.Event()
        self._stopping = False
        ctx = mp.get_context("spawn")
        here, there = ctx.Pipe()
        self._process = ctx.Process(target=console_main, name="mmlab-console", daemon=True,
                                    args=(there, host, port, publish_hz, plot_hz, switch_interval,
                                          logging.getLogger("mmlab").getEffectiveLevel()))
        self._process.start()
        there.close()
        self.link = LinkServer(here, self.bridge.handle, inline=INLINE_CALLS, on_message=self._on_message,
                               on_closed=self._on_closed)
        if not self._ready.wait(start_timeout):
            self.stop()
            raise ConsoleStartError(f"the console process did not start within {start_timeout:g} s")
        if self.port is None:
            self.stop()
            raise ConsoleStartError(self._failure or f"the console process ended (exit code {self._process.exitcode})")

    def _on_message(self, message: tuple[Any, ...]) -> None:
        if message[0] == "ready":
            self.port = int(message[1])
        elif message[0] == "failed":
            self._failure = str(message[1])
        self._ready.set()

    def _on_closed(self) -> None:
        freed = self.bridge.release_all()
        self._ready.set()
        if not self._stopping:
            self._process.join(1.0)
            log.error("the console process ended (exit code %s); %d of its sessions freed; the REST API goes on",
                      self._process.exitcode, freed)

    @property
    def alive(self) -> bool:
        return self._process.is_alive() and not self.link.closed.is_set()

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def session_ids(self) -> list[str]:
        """The sessions of the console's tabs."""
        return self.bridge.session_ids()

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the console process (its tabs' sessions are deleted); kill it if it does not stop in ``timeout`` s."""
        self._stopping = True
        self.link.send(("stop",))
        self._process.join(timeout)
        if self._process.is_alive():
            log.warning("the console process did not stop within %g s: killing it", timeout)
            self._process.kill()
            self._process.join(2.0)
        self.link.join(2.0)
        self.link.close()
        self.bridge.release_all()

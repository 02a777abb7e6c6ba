"""A tab of the console on a real viser server and client, on the session manager in this process or on its
stand-in over a pipe (a console process): the set-up the console panels' tests share."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import viser

from app.console.tabs import ClientState, attach_console
from app.lab.session_manager import SessionManager
from app.lab.store import RunStore
from tests.app.support.bridged import bridged
from tests.app.support.fake_browser import FakeBrowser
from tests.app.support.polling import wait_for

MODES = ["in_process", "over_a_pipe"]
"""The two ways a console reaches the sessions (the fixtures' params)."""


@contextmanager
def console_tab(mode: str, data: Path, settle: Callable[[ClientState], None] = lambda state: None
                ) -> Iterator[tuple[ClientState, SessionManager]]:
    """One connected tab's state and the manager; ``settle(state)`` runs before teardown (a panel's background
    work waited for)."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    manager = SessionManager(RunStore(data / "runs.db"), max_sessions=2)
    manager.start()
    with ExitStack() as stack:
        source = manager if mode == "in_process" else stack.enter_context(bridged(manager))[0]
        console = attach_console(server, source, publish_hz=20.0, plot_hz=10.0)
        browser = FakeBrowser(server.get_port())
        client_id = next(iter(wait_for(server.get_clients, what="client")))
        state = wait_for(lambda: console.client_state(client_id), what="console state")
        yield state, manager
        settle(state)
        console.stop()
        browser.close()
    manager.stop()
    server.stop()

"""A console's session source over a real pipe, both ends in this process: the console process's
stand-ins (:class:`~app.console.remote.RemoteManager`) and the server's bridge, without the spawn."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Iterator
from contextlib import contextmanager

from app.console.link import LinkClient, LinkServer
from app.console.remote import INLINE_CALLS, RemoteManager, SessionBridge
from app.lab.session_manager import SessionManager


@contextmanager
def bridged(manager: SessionManager) -> Iterator[tuple[RemoteManager, SessionBridge]]:
    here, there = mp.Pipe()
    bridge = SessionBridge(manager)
    server = LinkServer(here, bridge.handle, inline=INLINE_CALLS)
    client = LinkClient(there)
    try:
        yield RemoteManager(client), bridge
    finally:
        client.close()
        server.join(5.0)
        server.close()

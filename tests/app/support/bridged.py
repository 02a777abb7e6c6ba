"""A console's session source over a real pipe, both ends in this process: the console process's
stand-ins (:class:`~app.console.remote.RemoteManager`) and the server's bridge, without the spawn."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from multiprocessing.connection import Connection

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
        _hang_up(there)  # as the console process's exit would
        client.close()
        server.join(5.0)
        server.close()


def _hang_up(conn: Connection) -> None:
    """Shut the pipe's socket down, both ways: with both ends in one process, closing a connection whose
    receiver thread is blocked in ``recv`` frees nothing (the blocked call holds the socket), so the other end
    would never read EOF; a shutdown wakes both receivers at once."""
    with contextlib.suppress(OSError), socket.socket(fileno=os.dup(conn.fileno())) as sock:
        sock.shutdown(socket.SHUT_RDWR)

"""Server-side byte transports for the emulators: a pseudo-terminal or a TCP listener.

The driver opens :attr:`ServerTransport.url` with ``serial.serial_for_url``:
the pty's slave device path, or ``socket://127.0.0.1:PORT``.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import socket
import termios
import threading
import tty
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from robot.hardware.clock import Clock

_BAUD_BY_CONSTANT: dict[int, int] = {
    getattr(termios, f"B{b}"): b for b in (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400) if hasattr(termios, f"B{b}")
}


class ServerTransport(Protocol):
    """Byte pipe on the robot's side of the link."""

    @property
    def url(self) -> str:
        """What the driver passes to ``serial.serial_for_url``."""
        ...

    def read(self, timeout: float) -> bytes:
        """Bytes received within ``timeout`` s (empty if none or no peer)."""
        ...

    def write(self, data: bytes) -> None:
        """Send bytes; silently dropped if there is no peer or no room."""
        ...

    def line_baud(self) -> int | None:
        """Baud rate the host side configured, or None where baud does not apply (TCP)."""
        ...

    def disconnect_peer(self) -> None:
        """Hang up on the current peer (TCP: close the connection)."""
        ...

    def close(self) -> None:
        """Release every resource."""
        ...


class PtyTransport:
    """Pseudo-terminal pair: the emulator owns the master, the driver opens the slave path."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self._path = os.ttyname(self._slave)
        self._closed = False

    @property
    def url(self) -> str:
        return self._path

    def read(self, timeout: float) -> bytes:
        if self._closed:
            return b""
        try:
            ready, _, _ = select.select([self._master], [], [], max(0.0, timeout))
        except (OSError, ValueError):
            return b""
        if not ready:
            return b""
        try:
            return os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:
                return b""
            raise

    def write(self, data: bytes) -> None:
        if self._closed:
            return
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._master, view)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            view = view[n:]

    def line_baud(self) -> int | None:
        if self._closed:
            return None
        try:
            attrs = termios.tcgetattr(self._master)
        except termios.error:
            return None
        return _BAUD_BY_CONSTANT.get(attrs[5])

    def disconnect_peer(self) -> None:
        """A pty cannot hang up on its peer; nothing to do."""

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class TcpTransport:
    """Listening TCP socket that serves one client at a time (a new client replaces the old)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind((host, port))
        self._listener.listen(1)
        self._listener.setblocking(False)
        self.host, self.port = self._listener.getsockname()[:2]
        self._client: socket.socket | None = None
        self._lock = threading.Lock()
        self.connections = 0

    @property
    def url(self) -> str:
        return f"socket://{self.host}:{self.port}"

    @property
    def has_peer(self) -> bool:
        """True while a client is connected."""
        return self._client is not None

    def read(self, timeout: float) -> bytes:
        socks: list[socket.socket] = [self._listener]
        if self._client is not None:
            socks.append(self._client)
        try:
            ready, _, _ = select.select(socks, [], [], max(0.0, timeout))
        except (OSError, ValueError):
            return b""
        if self._listener in ready:
            try:
                conn, _ = self._listener.accept()
            except OSError:
                conn = None
            if conn is not None:
                self._drop_client()
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                conn.settimeout(0.5)
                with self._lock:
                    self._client = conn
                self.connections += 1
        client = self._client
        if client is None or client not in ready:
            return b""
        try:
            data = client.recv(4096)
        except (BlockingIOError, InterruptedError, TimeoutError):
            return b""
        except OSError:
            data = b""
        if not data:
            self._drop_client()
        return data

    def write(self, data: bytes) -> None:
        client = self._client
        if client is None:
            return
        try:
            client.sendall(data)
        except OSError:
            self._drop_client()

    def line_baud(self) -> int | None:
        return None

    def disconnect_peer(self) -> None:
        self._drop_client()

    def _drop_client(self) -> None:
        with self._lock:
            client, self._client = self._client, None
        if client is not None:
            with contextlib.suppress(OSError):
                client.shutdown(socket.SHUT_RDWR)
            with contextlib.suppress(OSError):
                client.close()

    def close(self) -> None:
        self._drop_client()
        with contextlib.suppress(OSError):
            self._listener.close()


def make_transport(kind: str, host: str = "127.0.0.1", port: int = 0, *, clock: Clock | None = None,
                   baud: int = 9600) -> ServerTransport:
    """``"pty"``, ``"tcp"`` or ``"sim"`` (a :class:`~robot.hardware.simlink.SimLink` on ``clock``, a SimClock)."""
    if kind == "pty":
        return PtyTransport()
    if kind == "tcp":
        return TcpTransport(host, port)
    if kind == "sim":
        from robot.hardware.clock import SimClock
        from robot.hardware.simlink import SimLink

        if not isinstance(clock, SimClock):
            raise ValueError("transport 'sim' needs a SimClock (clock=...)")
        return SimLink(clock, baud=baud)
    raise ValueError(f"unknown transport {kind!r} (use 'pty', 'tcp' or 'sim')")

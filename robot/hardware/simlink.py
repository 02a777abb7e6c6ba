"""A serial line in simulated time, and the one place the drivers open their ports.

:class:`SimLink` joins a driver (the host end, :meth:`SimLink.open_host`, a
pyserial-like port) and an emulator (the robot end: the link itself is an
emulator transport) in a :class:`~robot.hardware.clock.SimClock`'s time. It
models the UART: a chunk written at time t leaves when the line is free and
arrives whole ``10 / baud`` s per byte later, in both directions, at the baud
the host set (so a Pioneer HOSTBAUD switch changes the timing, and an
emulator set to another baud garbles the traffic as on a pty). A link is
named ``sim://NAME``; :func:`open_port` opens those and hands every other
URL to ``serial.serial_for_url``; :func:`port_clock` gives the clock a
port's timing runs on (the link's, or real time).
"""

from __future__ import annotations

import itertools
import threading
from collections import deque

import serial

from robot.hardware.clock import REAL_CLOCK, Clock, SimClock

SCHEME = "sim://"

_links: dict[str, SimLink] = {}
_links_lock = threading.Lock()
_names = itertools.count(1)


class _Pipe:
    """One direction of the line: chunks with their arrival times (clock time, s)."""

    def __init__(self) -> None:
        self.chunks: deque[tuple[float, bytes]] = deque()
        self.free_at = 0.0

    def push(self, now: float, data: bytes, byte_time: float) -> None:
        start = max(now, self.free_at)
        self.free_at = start + len(data) * byte_time
        self.chunks.append((self.free_at, bytes(data)))

    def arrived(self, now: float) -> int:
        n = 0
        for t, c in self.chunks:
            if t > now:
                break
            n += len(c)
        return n

    def time_of(self, n: int) -> float | None:
        """Clock time at which ``n`` bytes will have arrived (None if fewer are on the way)."""
        total = 0
        for t, c in self.chunks:
            total += len(c)
            if total >= n:
                return t
        return None

    def take(self, now: float, n: int) -> bytes:
        out = bytearray()
        while self.chunks and len(out) < n and self.chunks[0][0] <= now:
            t, c = self.chunks.popleft()
            room = n - len(out)
            out += c[:room]
            if len(c) > room:
                self.chunks.appendleft((t, c[room:]))
        return bytes(out)

    def drop_arrived(self, now: float) -> None:
        while self.chunks and self.chunks[0][0] <= now:
            self.chunks.popleft()


class SimLink:
    """A serial line between a driver and an emulator, timed by ``clock``.

    Args:
        clock: the simulated clock both ends wait on.
        name: the URL is ``sim://NAME`` (default: a fresh number).
        baud: line speed until the host sets its own, baud.
        wire_timing: model the bytes' transmission time (False: they arrive at once).
    """

    def __init__(self, clock: SimClock, name: str | None = None, *, baud: int = 9600, wire_timing: bool = True) -> None:
        if not isinstance(clock, SimClock):
            raise TypeError("a SimLink runs on a SimClock")
        self.clock = clock
        self.baud = baud
        self.wire_timing = wire_timing
        self._to_robot = _Pipe()
        self._to_host = _Pipe()
        self._closed = False
        self.bytes_to_robot = 0
        self.bytes_to_host = 0
        with _links_lock:
            self.url = f"{SCHEME}{name or next(_names)}"
            if self.url in _links:
                raise ValueError(f"{self.url} is already in use")
            _links[self.url] = self

    def _byte_time(self) -> float:
        return 10.0 / self.baud if self.wire_timing and self.baud > 0 else 0.0

    # ----- robot end (an emulator transport) ---------------------------------------
    def read(self, timeout: float) -> bytes:
        """Bytes that reached the robot within ``timeout`` s (clock time)."""
        clock = self.clock
        pipe = self._to_robot
        with clock._mutex:
            clock._wait(lambda: self._closed or pipe.arrived(clock._t) > 0, timeout, lambda: pipe.time_of(1))
            if self._closed:
                return b""
            n = pipe.arrived(clock._t)
            return pipe.take(clock._t, n)

    def write(self, data: bytes) -> None:
        """Robot -> host."""
        self._push(self._to_host, data)
        self.bytes_to_host += len(data)

    def line_baud(self) -> int | None:
        return self.baud

    def disconnect_peer(self) -> None:
        """A serial line has no connection to hang up."""

    def close(self) -> None:
        with self.clock._mutex:
            self._closed = True
            self.clock._settle()
        with _links_lock:
            if _links.get(self.url) is self:
                del _links[self.url]

    # ----- host end ------------------------------------------------------------------------
    def open_host(self, baudrate: int, timeout: float | None) -> SimSerial:
        """The driver's end of the line (pyserial-like)."""
        if self._closed:
            raise serial.SerialException(f"{self.url} is closed")
        return SimSerial(self, baudrate, timeout)

    def _push(self, pipe: _Pipe, data: bytes) -> None:
        if not data:
            return
        clock = self.clock
        with clock._mutex:
            if self._closed:
                return
            pipe.push(clock._t, data, self._byte_time())
            clock._settle()


class SimSerial:
    """The host end of a :class:`SimLink`, with the part of pyserial's ``Serial`` the drivers use."""

    def __init__(self, link: SimLink, baudrate: int, timeout: float | None) -> None:
        self._link = link
        self.timeout = timeout
        self.write_timeout: float | None = None
        self.is_open = True
        link.baud = baudrate

    @property
    def port(self) -> str:
        return self._link.url

    @property
    def baudrate(self) -> int:
        return self._link.baud

    @baudrate.setter
    def baudrate(self, value: int) -> None:
        self._link.baud = int(value)

    @property
    def in_waiting(self) -> int:
        link = self._link
        with link.clock._mutex:
            return link._to_host.arrived(link.clock._t)

    def _check(self) -> None:
        if not self.is_open:
            raise serial.PortNotOpenError()

    def read(self, size: int = 1) -> bytes:
        """Up to ``size`` bytes: waits until they all arrived or ``timeout`` s passed (clock time)."""
        self._check()
        link, clock = self._link, self._link.clock
        pipe = link._to_host
        with clock._mutex:
            clock._wait(lambda: not self.is_open or link._closed or pipe.arrived(clock._t) >= size, self.timeout,
                        lambda: pipe.time_of(size))
            if not self.is_open:
                raise serial.SerialException(f"{link.url} was closed during a read")
            return pipe.take(clock._t, size)

    def write(self, data: bytes) -> int:
        self._check()
        self._link._push(self._link._to_robot, bytes(data))
        self._link.bytes_to_robot += len(data)
        return len(data)

    def reset_input_buffer(self) -> None:
        link = self._link
        with link.clock._mutex:
            link._to_host.drop_arrived(link.clock._t)

    def reset_output_buffer(self) -> None:
        """Bytes already written are on the wire: nothing to drop."""

    def flush(self) -> None:
        """Writes never block on a SimLink."""

    def close(self) -> None:
        clock = self._link.clock
        with clock._mutex:
            self.is_open = False
            clock._settle()


def find_link(url: str) -> SimLink | None:
    """The open SimLink named ``url``, or None."""
    with _links_lock:
        return _links.get(url)


def open_port(url: str, *, baudrate: int, timeout: float | None, write_timeout: float | None = 1.0) -> serial.SerialBase | SimSerial:
    """Open a driver's port: a ``sim://`` link, or anything ``serial.serial_for_url`` opens."""
    if url.startswith(SCHEME):
        link = find_link(url)
        if link is None:
            raise serial.SerialException(f"no simulated link {url}")
        return link.open_host(baudrate, timeout)
    return serial.serial_for_url(url, baudrate=baudrate, timeout=timeout, write_timeout=write_timeout)


def port_clock(url: str) -> Clock:
    """The clock a port's timing runs on: its SimLink's clock, else real time."""
    link = find_link(url) if url.startswith(SCHEME) else None
    return link.clock if link is not None else REAL_CLOCK

"""Common machinery of the emulators: threads, wire pacing, link faults."""

from __future__ import annotations

import contextlib
import threading
from abc import ABC, abstractmethod
from collections import deque
from types import TracebackType
from typing import Self

from robot.hardware.clock import REAL_CLOCK, Clock
from robot.hardware.emulators.transport import make_transport


def garble(data: bytes) -> bytes:
    """What a receiver set to the wrong baud rate makes of ``data``: fewer, wrong bytes."""
    return bytes(b ^ 0xA5 for b in data[::2])


class _OutQueue:
    """FIFO of packets for the writer thread, waiting in the emulator's clock."""

    def __init__(self, clock: Clock) -> None:
        self._cond = clock.condition()
        self._items: deque[bytes | None] = deque()

    def put(self, item: bytes | None) -> None:
        with self._cond:
            self._items.append(item)
            self._cond.notify()

    def get(self) -> bytes | None:
        with self._cond:
            while not self._items:
                self._cond.wait()
            return self._items.popleft()


class EmulatorBase(ABC):
    """Runs a protocol handler in a background thread behind a pty, TCP or simulated transport.

    Subclasses implement :meth:`_on_bytes` (bytes from the host) and
    :meth:`_on_tick` (periodic work), both called with ``self._lock`` held and
    the clock's time in seconds, and send with :meth:`_send`.

    Output is paced like a UART: each chunk leaves ``len * 10 / baud`` s after
    the line became free (``throttle=False`` sends at once). On a pty (or a
    ``sim`` link), if the host's configured baud differs from :attr:`baud`,
    traffic in both directions is garbled. ``clock`` times everything (default
    real time; transport ``"sim"``, a :class:`~robot.hardware.simlink.SimLink`,
    needs a :class:`~robot.hardware.clock.SimClock`).
    """

    def __init__(
        self,
        transport: str = "pty",
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        baud: int = 9600,
        throttle: bool = True,
        chunk_size: int | None = None,
        tick: float = 0.002,
        emulate_baud_mismatch: bool = True,
        clock: Clock | None = None,
    ) -> None:
        self.clock: Clock = clock or REAL_CLOCK
        self._transport = make_transport(transport, host, port, clock=self.clock, baud=baud)
        self.transport_kind = transport
        self.baud = baud
        self.throttle = throttle
        self.chunk_size = chunk_size
        self.emulate_baud_mismatch = emulate_baud_mismatch
        self._tick_period = tick
        self._lock = threading.RLock()
        self._stop_event = self.clock.event()
        self._out = _OutQueue(self.clock)
        self._threads: list[threading.Thread] = []
        self._link_dropped = False
        self._corrupt_pending = 0
        self._started = False
        self.bytes_received = 0
        self.bytes_sent = 0
        self.error: BaseException | None = None

    # -- lifecycle -----------------------------------------------------------

    @property
    def url(self) -> str:
        """The driver's port: pty slave path, ``socket://127.0.0.1:PORT`` or ``sim://NAME``."""
        return self._transport.url

    def start(self) -> Self:
        """Start the background threads (idempotent)."""
        if self._started:
            return self
        self._started = True
        name = type(self).__name__
        self._threads = [
            self.clock.thread(self._run, f"{name}-loop"),
            self.clock.thread(self._writer, f"{name}-writer"),
        ]
        for t in self._threads:
            t.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the threads, wait for them and release the transport."""
        self._stop_event.set()
        self._out.put(None)
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout)
        self._threads = []
        self._transport.close()

    @property
    def running(self) -> bool:
        """True while the background threads are alive."""
        return any(t.is_alive() for t in self._threads)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.stop()

    # -- faults --------------------------------------------------------------

    def drop_link(self) -> None:
        """Go silent: discard everything received and send nothing (a pulled cable)."""
        with self._lock:
            self._link_dropped = True

    def restore_link(self) -> None:
        """Undo :meth:`drop_link`."""
        with self._lock:
            self._link_dropped = False

    def disconnect_client(self) -> None:
        """TCP: close the current client connection. A pty has no such thing."""
        self._transport.disconnect_peer()

    def corrupt_next(self, count: int = 1) -> None:
        """Flip one byte in each of the next ``count`` packets sent."""
        with self._lock:
            self._corrupt_pending += count

    def inject(self, raw: bytes) -> None:
        """Send raw bytes as they are (garbage, truncated or hand-made packets)."""
        self._out.put(bytes(raw))

    # -- subclass interface --------------------------------------------------

    @abstractmethod
    def _on_bytes(self, data: bytes, now: float) -> None:
        """Handle bytes received from the client at time ``now`` (s)."""

    @abstractmethod
    def _on_tick(self, now: float) -> None:
        """Periodic firmware work (status packets, watchdog, physics) at time ``now`` (s)."""

    def _send(self, packet: bytes) -> None:
        """Queue a packet for the wire (respects drop/corrupt faults)."""
        if self._link_dropped:
            return
        if self._corrupt_pending > 0:
            self._corrupt_pending -= 1
            buf = bytearray(packet)
            buf[len(buf) // 2] ^= 0xFF
            packet = bytes(buf)
        if self.throttle or self._mismatched():
            self._out.put(packet)
        else:
            with contextlib.suppress(OSError):
                self._transport.write(packet)
            self.bytes_sent += len(packet)

    def _mismatched(self) -> bool:
        if not self.emulate_baud_mismatch:
            return False
        line = self._transport.line_baud()
        return line is not None and line != self.baud

    # -- threads -------------------------------------------------------------

    def _run(self) -> None:
        try:
            while not self._stop_event.is_set():
                data = self._transport.read(self._tick_period)
                now = self.clock.now()
                with self._lock:
                    if data and not self._link_dropped:
                        if self._mismatched():
                            data = garble(data)
                        self.bytes_received += len(data)
                        self._on_bytes(data, now)
                    self._on_tick(now)
        except BaseException as exc:
            self.error = exc
            raise

    def _writer(self) -> None:
        while True:
            item = self._out.get()
            if item is None or self._stop_event.is_set():
                return
            size = self.chunk_size or len(item)
            for i in range(0, len(item), size):
                chunk = item[i : i + size]
                if self.throttle and self.baud > 0 and self._stop_event.wait(len(chunk) * 10.0 / self.baud):
                    return
                with self._lock:
                    if self._link_dropped:
                        break
                    mismatched = self._mismatched()
                if mismatched:
                    chunk = garble(chunk)
                with contextlib.suppress(OSError):
                    self._transport.write(chunk)
                self.bytes_sent += len(chunk)

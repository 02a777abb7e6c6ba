"""Headless console tabs for the load benchmarks, in a process of their own.

Each tab is a websocket client speaking viser's protocol: it sends one camera
message (as a browser does on connecting) and then drains every scene and plot
update. They run in a child process so that receiving ~1 MB/s per tab does
not compete with the server for its interpreter lock, as a browser would not.
"""

from __future__ import annotations

import multiprocessing as mp
import threading
from multiprocessing.connection import Connection


class HeadlessTab(threading.Thread):
    """One tab: connects, sends a camera message, counts what it receives until ``stop`` is set."""

    def __init__(self, port: int, stop: threading.Event) -> None:
        super().__init__(name="bench-tab", daemon=True)
        self.port, self.stop, self.bytes, self.messages, self.error = port, stop, 0, 0, ""

    def run(self) -> None:
        import msgspec
        import viser
        from viser import _messages
        from websockets.sync.client import connect

        camera = _messages.ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(-1.2, -3.4, 2.0), fov=1.0, near=0.01,
                                               far=100.0, image_height=720, image_width=1280, look_at=(0.9, -0.5, 0.25),
                                               up_direction=(0.0, 0.0, 1.0))
        try:
            with connect(f"ws://127.0.0.1:{self.port}", subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
                         max_size=None, compression=None) as ws:
                ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
                while not self.stop.is_set():
                    try:
                        msg = ws.recv(timeout=0.5)
                    except TimeoutError:
                        continue
                    self.bytes += len(msg)
                    self.messages += 1
        except Exception as exc:  # reported, the bench goes on
            self.error = f"{type(exc).__name__}: {exc}"


def _tabs_main(conn: Connection, port: int, n: int) -> None:
    stop = threading.Event()
    tabs = [HeadlessTab(port, stop) for _ in range(n)]
    for tab in tabs:
        tab.start()
    conn.recv()  # "stop"
    stop.set()
    for tab in tabs:
        tab.join(5.0)
    conn.send([(t.messages, t.bytes, t.error) for t in tabs])


class TabsProcess:
    """``n`` headless tabs on the console at ``port``, in a child process; :meth:`stop` returns
    (messages, bytes, error) per tab."""

    def __init__(self, port: int, n: int) -> None:
        ctx = mp.get_context("spawn")
        self._conn, there = ctx.Pipe()
        self._process = ctx.Process(target=_tabs_main, args=(there, port, n), name="bench-tabs", daemon=True)
        self._process.start()

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def stop(self) -> list[tuple[int, int, str]]:
        self._conn.send("stop")
        received = self._conn.recv() if self._conn.poll(15.0) else []
        self._process.join(5.0)
        return received

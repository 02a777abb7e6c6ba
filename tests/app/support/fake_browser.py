"""A websocket client that opens the console like a browser tab: viser's subprotocol, one camera message,
then it drains (and counts) every update until closed."""

from __future__ import annotations

import asyncio
import contextlib
import threading

import msgspec
import viser
import websockets
from viser import _messages


class FakeBrowser:
    """A websocket client that connects like a viser tab and ignores what it is sent."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.received = 0
        self._stop: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)
        self._thread.start()
        assert self._ready.wait(10.0), "fake browser could not connect"

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        camera = _messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(3.0, 0.0, 1.0), fov=1.0, near=0.01, far=100.0,
            image_height=600, image_width=800, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0))
        async with websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=[f"viser-v{viser.__version__}"],
                                      max_size=None) as ws:
            await ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
            self._ready.set()
            while not self._stop.is_set():
                try:
                    await asyncio.wait_for(ws.recv(), timeout=0.1)
                    self.received += 1
                except TimeoutError:
                    pass
                except websockets.ConnectionClosed:
                    return

    def close(self) -> None:
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            with contextlib.suppress(RuntimeError):  # the server closed the connection and the loop ended meanwhile
                self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=5.0)

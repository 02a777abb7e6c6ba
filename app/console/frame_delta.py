"""A session's frames over the console's link, sending only what changed since the frame before.

Each publishing period the console process asks for every tab's frame (snapshot, and at the plot rate
the plot rows of the whole run). Most of it is what the console already holds: the plot rows grow by a
few rows a frame and the base's trail changes only when the base moves. :class:`FrameSender` (server
process, one per session) sends the rows added since its last frame and leaves out an unchanged trail;
:class:`FrameReceiver` (console process) puts the frame back together. The receiver names the last frame
it applied; when that is not the sender's last (a reply lost to a timeout, a new console), everything is
sent whole, so the two can never drift apart. A window that is not the last one plus new rows (thinned
when full, or a new run) is sent whole too.
"""

from __future__ import annotations

from typing import Any

import numpy as np

NONE_SEEN = -1
"""The serial of a receiver that holds nothing yet."""

WindowPart = tuple[str, Any, Any] | None
"""``None`` (no plot rows this frame), ``("all", rows, None)`` or ``("more", rows held before, new rows)``."""


class FrameSender:
    """Server side of one session's frames: what the receiver holds after the last frame sent."""

    def __init__(self) -> None:
        self.serial = NONE_SEEN
        self._window: np.ndarray | None = None
        self._trail: list[Any] | None = None

    def encode(self, seen: int, snap: dict[str, Any], window: np.ndarray | None) -> tuple[int, dict[str, Any], WindowPart]:
        """(serial, snapshot, window part) to send for a frame; ``seen`` is the receiver's last applied serial.
        ``snap`` is changed in place (its trail becomes None when the receiver has it)."""
        if seen != self.serial:  # the receiver missed a frame, or is new: it holds nothing we know of
            self._window, self._trail = None, None
        self.serial += 1
        trail = snap.get("trail")
        if trail is not None and trail == self._trail:
            snap["trail"] = None
        else:
            self._trail = trail
        if window is None:
            return self.serial, snap, None
        held = self._window
        self._window = window
        m = 0 if held is None else held.shape[0]
        if held is not None and window.shape[1:] == held.shape[1:] and window.shape[0] >= m > 0 \
                and np.array_equal(window[:m], held):
            return self.serial, snap, ("more", m, window[m:])
        return self.serial, snap, ("all", window, None)


class FrameReceiver:
    """Console side of one session's frames: the last trail and plot rows, to rebuild the next frame."""

    def __init__(self) -> None:
        self.serial = NONE_SEEN
        """The last frame applied (sent with each request)."""
        self._window: np.ndarray | None = None
        self._trail: list[Any] = []

    def decode(self, serial: int, snap: dict[str, Any], part: WindowPart) -> tuple[dict[str, Any], np.ndarray | None]:
        """The whole (snapshot, window or None) of a frame sent by :meth:`FrameSender.encode`."""
        if snap.get("trail") is None:
            snap["trail"] = self._trail
        else:
            self._trail = snap["trail"]
        window: np.ndarray | None = None
        if part is not None:
            kind, first, second = part
            if kind == "all":
                window = first
            elif self._window is not None and self._window.shape[0] == first:
                window = np.concatenate((self._window, second)) if len(second) else self._window
            else:  # cannot happen while serials match; ask for everything again rather than draw a wrong plot
                self.serial, self._window = NONE_SEEN, None
                return snap, None
            self._window = window
        self.serial = serial
        return snap, window

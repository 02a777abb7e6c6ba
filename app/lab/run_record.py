"""The record of a live run: its full-rate samples (:class:`RunRecord`), what the live views draw
of it (:class:`LiveView`, with the plots' window :class:`PlotRing`) and the thread that saves
finished runs (:class:`RunWriter`)."""

from __future__ import annotations

import logging
import queue
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from sim.metrics import itae_increment

log = logging.getLogger("mmlab.sessions")


class RunRecord:
    """Full-rate samples of the current run in fixed-size blocks (no per-chunk
    Python objects, so a long run does not load the garbage collector, and no
    array is ever copied to grow, so a tick never stalls on a long run's record)."""

    KEYS = ("t", "y", "r", "rd", "pm", "tau", "u", "uc")
    """Sample arrays kept; ``uc`` (commanded actuator torques) only where the plant gives it."""
    BLOCK_ROWS = 8192
    """Rows per block (8.2 s at 1 kHz)."""

    def __init__(self) -> None:
        self._blocks: list[dict[str, np.ndarray]] = []
        self.n = 0
        self.events: list[dict[str, Any]] = []

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        """Append a chunk; a later chunk's first row repeats the previous end and is skipped."""
        rows = {k: chunk[k][1:] if self.n else chunk[k] for k in self.KEYS if k in chunk}
        m = rows["t"].shape[0]
        done = 0
        while done < m:
            index, used = divmod(self.n, self.BLOCK_ROWS)
            if index == len(self._blocks):
                self._blocks.append({k: np.empty((self.BLOCK_ROWS, *v.shape[1:])) for k, v in rows.items()})
            take = min(m - done, self.BLOCK_ROWS - used)
            for k, v in rows.items():
                self._blocks[index][k][used : used + take] = v[done : done + take]
            done += take
            self.n += take

    def samples(self) -> dict[str, np.ndarray]:
        """The recorded samples (copies)."""
        keys = self._blocks[0].keys() if self._blocks else ("t",)
        return {k: np.concatenate([b[k] for b in self._blocks])[: self.n] for k in keys}


OPEN_LOOP_NOTE = "open loop: no reference"
"""What a run without a controller shows instead of an error, ITAE or settling time (console and class export)."""


def has_reference(controller: str) -> bool:
    """Whether a run under ``controller`` tracks a reference (open loop, ``none``, does not: no ITAE)."""
    return controller != "none"


class PlotRing:
    """The live plots' rows of the whole run, at most ``capacity`` of them in one preallocated array: when it
    is full, every other row is dropped (:meth:`append` says so; the caller then keeps rows half as often), so
    the plots always show the run from its start at a bounded cost."""

    def __init__(self, capacity: int, width: int) -> None:
        self._rows = np.zeros((max(2, capacity), width))
        self.count = 0

    def append(self, row: np.ndarray) -> bool:
        """Add a row; True when the rows were thinned to every other one first."""
        thinned = self.count == self._rows.shape[0]
        if thinned:
            kept = self._rows[::2].copy()
            self._rows[: kept.shape[0]] = kept
            self.count = kept.shape[0]
        self._rows[self.count] = row
        self.count += 1
        return thinned

    def window(self) -> np.ndarray:
        """The rows, oldest first (a copy)."""
        return self._rows[: self.count].copy()


class RunWriter:
    """Saves finished runs from its own thread, in the order they finished."""

    def __init__(self) -> None:
        self._queue: queue.Queue[Callable[[], None]] = queue.Queue()
        self._thread = threading.Thread(target=self._loop, name="mmlab-run-writer", daemon=True)
        self._thread.start()

    def submit(self, job: Callable[[], None]) -> None:
        self._queue.put(job)

    def _loop(self) -> None:
        while True:
            job = self._queue.get()
            try:
                job()
            except Exception:  # a failed save is reported by the job itself; never stop the writer
                log.exception("saving a finished run failed")

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until what was queued so far is saved (False on timeout)."""
        done = threading.Event()
        self._queue.put(done.set)
        return done.wait(timeout)


class LiveView:
    """What the live views draw of the current run: the plots' window (rows: t, positions,
    references, errors, running ITAE; decimated to ``plot_rate_hz``), the running ITAE per axis, the
    base's trail (x, y in m) and the last sample."""

    def __init__(self, axes: tuple[str, ...], plot_rows: int, plot_rate_hz: float, trail_points: int) -> None:
        self.axes = axes
        n = len(axes)
        self.plot = PlotRing(plot_rows, 1 + 4 * n)
        self.trail: deque[tuple[float, float]] = deque(maxlen=trail_points)
        self.itae = np.zeros(n)
        self.last: dict[str, np.ndarray] | None = None
        self._plot_next = 0.0
        self._plot_step = 1.0 / plot_rate_hz

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        """Take a chunk (a later chunk's first row repeats the previous end)."""
        nv = len(self.axes)
        t = chunk["t"]
        y = chunk["y"]
        err = chunk["r"] - y[:, :nv]
        self.itae += itae_increment(t, err)  # a later chunk's first row repeats the previous end
        # decimated plot window: [t, pos(nv), ref(nv), err(nv), itae(nv)] (itae at the chunk end)
        step = self._plot_step
        idx = np.flatnonzero(t >= self._plot_next - 1e-12)
        if idx.size:
            picks = [idx[0]]
            for i in idx[1:]:
                if t[i] >= t[picks[-1]] + step - 1e-12:
                    picks.append(i)
            thinned = False
            for i in picks:
                thinned |= self.plot.append(np.concatenate(([t[i]], y[i, :nv], chunk["r"][i], err[i], self.itae)))
            if thinned:  # the rows kept are half as dense now: keep new ones at that rate too
                self._plot_step = step = 2.0 * step
            self._plot_next = float(t[picks[-1]]) + step
        if "base_linear" in self.axes:
            xy = y[-1, 2 * nv : 2 * nv + 2]
            if not self.trail or np.hypot(xy[0] - self.trail[-1][0], xy[1] - self.trail[-1][1]) > 0.01:
                self.trail.append((float(xy[0]), float(xy[1])))
        self.last = {k: v[-1] for k, v in chunk.items()}

"""What the live plots send: the run's plot rows thinned to what the plot's pixels can show, in float32.

A live plot is about :data:`PLOT_PIXELS` px wide and spans the whole run (0 to its duration). Its rows
are cut into time buckets :data:`BUCKET_PX` px wide; a bucket of more than two rows is sent as two
points: at its first and its last row's time, each series takes its smallest and largest value in the
bucket, in the order they came. Every extreme of every series is kept (a spike stays on the plot), and
a point moves in time by less than one bucket (2 px). Values go as float32: at most 2**-24 of their size
off, far under a pixel.
"""

from __future__ import annotations

from typing import Any

import numpy as np

PLOT_PIXELS = 400
"""Width (px) of a live plot's drawing area: the 470 px side panel less the y axis and padding."""
BUCKET_PX = 2
"""Width (px) of one time bucket; a bucket sends at most two points."""
BUCKETS = PLOT_PIXELS // BUCKET_PX
"""Buckets across the whole run's time axis."""


def envelope(rows: np.ndarray, x_span: float, buckets: int = BUCKETS) -> np.ndarray:
    """``rows`` (n x (1 + k): time in s, ascending, then k series) thinned to at most two rows per time
    bucket of ``x_span / buckets`` s (from t = 0), keeping each series' extremes per bucket; float32."""
    if rows.ndim != 2 or rows.shape[0] == 0:
        return np.asarray(rows, dtype=np.float32)
    t = rows[:, 0]
    width = float(x_span) / max(1, int(buckets))
    if not np.isfinite(width) or width <= 0.0:
        return rows.astype(np.float32)
    bucket = np.floor(t / width)
    starts = np.flatnonzero(np.concatenate(([True], bucket[1:] != bucket[:-1])))
    ends = np.concatenate((starts[1:], [t.shape[0]]))
    sizes = ends - starts
    if int(sizes.max()) <= 2:
        return rows.astype(np.float32)
    values = rows[:, 1:]
    lows = np.minimum.reduceat(values, starts, axis=0)
    highs = np.maximum.reduceat(values, starts, axis=0)
    owner = np.repeat(np.arange(starts.shape[0]), sizes)
    index = np.arange(t.shape[0])[:, None]
    never = t.shape[0]
    first_low = np.minimum.reduceat(np.where(values == lows[owner], index, never), starts, axis=0)
    first_high = np.minimum.reduceat(np.where(values == highs[owner], index, never), starts, axis=0)
    low_first = first_low <= first_high
    out = np.empty((2 * starts.shape[0], rows.shape[1]))
    out[0::2, 0] = t[starts]
    out[1::2, 0] = t[ends - 1]
    out[0::2, 1:] = np.where(low_first, lows, highs)
    out[1::2, 1:] = np.where(low_first, highs, lows)
    keep = np.ones(out.shape[0], dtype=bool)
    keep[1::2] = sizes > 1  # a bucket of one row sends it once
    return out[keep].astype(np.float32)  # a bucket of one or two rows comes out as it went in


def set_plot_data(handle: Any, columns: tuple[np.ndarray, ...]) -> None:
    """Give a uPlot handle new data as sent (float32). viser's ``data`` setter casts every array to float64
    (twice the bytes for digits no plot shows); its own update message carries any dtype the client reads
    (Float32Array), so this queues that message when the handle has it, else falls back to the setter."""
    queue = getattr(handle, "_queue_update", None)
    props = getattr(getattr(handle, "_impl", None), "props", None)
    if queue is None or props is None or not hasattr(props, "data"):
        handle.data = columns
        return
    props.data = columns
    queue("data", columns)


class PlotEnvelope:
    """:func:`envelope` of a tab's growing plot rows, redoing only the last time bucket and the rows after it.

    The rows of a run only grow at the end (until they are thinned, or a new run starts): the buckets
    before the last row's are complete and their points do not change. Anything else is done whole."""

    def __init__(self, buckets: int = BUCKETS) -> None:
        self.buckets = buckets
        self._rows: np.ndarray | None = None
        self._span = 0.0
        self._done_rows = 0
        """Rows of the complete buckets (those before the last row's bucket)."""
        self._done = np.zeros((0, 0), dtype=np.float32)
        """Their points."""

    def update(self, rows: np.ndarray, x_span: float) -> np.ndarray:
        """The envelope of ``rows`` over ``x_span`` s (the same as ``envelope(rows, x_span)``)."""
        held, n = self._rows, self._done_rows
        grown = (held is not None and x_span == self._span and rows.ndim == 2 and rows.shape[1:] == held.shape[1:]
                 and rows.shape[0] >= held.shape[0] and np.array_equal(rows[:n], held[:n]))
        if not grown or rows.shape[0] == 0:
            n = 0
            self._done = np.zeros((0, rows.shape[1] if rows.ndim == 2 else 0), dtype=np.float32)
        self._rows, self._span = rows, x_span
        return self._from(rows, x_span, n)

    def _restart(self, rows: np.ndarray, x_span: float) -> np.ndarray:
        self._done = np.zeros((0, rows.shape[1]), dtype=np.float32)
        return self._from(rows, x_span, 0)

    def _from(self, rows: np.ndarray, x_span: float, n: int) -> np.ndarray:
        """The envelope, reusing the points of the first ``n`` rows (complete buckets)."""
        width = float(x_span) / max(1, self.buckets)
        if rows.ndim != 2 or rows.shape[0] == 0 or not np.isfinite(width) or width <= 0.0:
            self._done_rows = 0
            return envelope(rows, x_span, self.buckets)
        if 0 < n < rows.shape[0] and np.floor(rows[n, 0] / width) == np.floor(rows[n - 1, 0] / width):
            return self._restart(rows, x_span)  # the rows after the complete buckets would join the last of them
        bucket = np.floor(rows[n:, 0] / width)
        last = n + int(np.flatnonzero(bucket == bucket[-1])[0])  # first row of the last row's bucket
        if last > n:
            self._done = np.concatenate((self._done, envelope(rows[n:last], x_span, self.buckets)))
        self._done_rows = last
        return np.concatenate((self._done, envelope(rows[last:], x_span, self.buckets)))

"""A stored trace as CSV or JSON text, block by block: a download of any length in the memory of one block.

The CSV is the one :meth:`sim.trace.Trace.to_csv` writes (same header, same ``repr`` numbers); the JSON
is ``{"id", "name", "status", "scenario", "columns", "rows": [[...], ...]}`` with non-finite numbers as
``null`` (strict JSON).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator

import numpy as np

from app.lab.store import StoredTrace
from sim.trace import SIGNALS, signal_columns

BLOCK_ROWS = 4096
"""Samples formatted per chunk of a download."""


def _number(x: float) -> str:
    return repr(x) if math.isfinite(x) else "null"


def csv_chunks(trace: StoredTrace, rows: int = BLOCK_ROWS) -> Iterator[bytes]:
    """The CSV text: the header first (before any block is read), then one chunk per block of ``rows`` samples."""
    yield (",".join(_names(trace)) + "\n").encode()
    for block in trace.blocks(rows):
        _, table = signal_columns(trace.axes, trace.actuators, block)
        yield ("\n".join(",".join(map(repr, row)) for row in table.tolist()) + "\n").encode()


def _names(trace: StoredTrace) -> list[str]:
    widths = {"t": 1, "actuator": len(trace.actuators), "commanded": len(trace.actuators), "base_xy": 2}
    keys = [*SIGNALS, *(["commanded"] if trace.has_commanded else [])]
    return signal_columns(trace.axes, trace.actuators, {k: np.zeros((0, widths.get(k, len(trace.axes)))) for k in keys})[0]


def json_chunks(trace: StoredTrace, run_id: str, rows: int = BLOCK_ROWS) -> Iterator[bytes]:
    """The JSON document, its head (everything but the rows) first, then one chunk per block."""
    head = {"id": run_id, "name": trace.scenario.name, "status": trace.status,
            "scenario": json.loads(trace.scenario.model_dump_json()), "columns": _names(trace)}
    yield (json.dumps(head)[:-1] + ', "rows": [').encode()
    first = True
    for block in trace.blocks(rows):
        _, table = signal_columns(trace.axes, trace.actuators, block)
        text = "],[".join(",".join(map(_number, row)) for row in table.tolist())
        yield (("[" if first else ",[") + text + "]").encode()
        first = False
    yield b"]}"

"""A stored trace as CSV or JSON text, block by block: a download of any length in the memory of one block.

The CSV is the one :meth:`sim.trace.Trace.to_csv` writes (same ``repr`` numbers), its header with each
column's SI unit in brackets (:func:`csv_header`, as the console's download has it); the JSON
is ``{"id", "name", "status", "scenario", "columns", "rows": [[...], ...]}`` with non-finite numbers as
``null`` (strict JSON).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator

import numpy as np

from app.lab.store import StoredTrace
from robot.model.axes import AXIS_UNITS
from sim.trace import SIGNALS, signal_columns

BLOCK_ROWS = 4096
"""Samples formatted per chunk of a download."""


def _number(x: float) -> str:
    return repr(x) if math.isfinite(x) else "null"


def csv_chunks(trace: StoredTrace, rows: int = BLOCK_ROWS) -> Iterator[bytes]:
    """The CSV text: the header first (before any block is read), then one chunk per block of ``rows`` samples."""
    yield (",".join(csv_header(_names(trace), tuple(trace.axes))) + "\n").encode()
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


def csv_header(names: list[str], axes: tuple[str, ...]) -> list[str]:
    """CSV column names with their SI units in brackets (``pos_waist [rad]``, ``u_tau1 [N·m]``)."""
    def unit_of(name: str) -> str:
        if name == "t":
            return "s"
        if name in ("x", "y"):
            return "m"
        label, _, col = name.partition("_")
        if label in ("u", "ucmd"):
            return "N·m"
        base = AXIS_UNITS.get(col, "")
        if label in ("pos", "ref", "meas"):
            return base
        if label in ("vel", "refvel"):
            return f"{base}/s"
        if label == "force":
            return "N" if col == "base_linear" else "N·m"
        return ""

    return [f"{n} [{unit_of(n)}]" if unit_of(n) else n for n in names]


def csv_with_units(text: str, axes: tuple[str, ...]) -> str:
    """The trace's CSV with :func:`csv_header` as its first line."""
    head, sep, rest = text.partition("\n")
    return ",".join(csv_header(head.split(","), axes)) + sep + rest

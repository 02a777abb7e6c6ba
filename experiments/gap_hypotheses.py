"""Readings of the thesis's protocol, declared before they are run and judged on their whole class.

A *reading* is one way of reading the thesis's protocol that it leaves open
or may have slipped on (its reference, time origin, units, noise model,
printed formula...). It is declared in code, with the class of cells where
it is meaningful, before anything runs; then it is applied to *every* cell
of its class and judged by :func:`passes` on that class as a whole:

    passed  <=>  more cells within 3x of the thesis (``within_3x``) with the
                 reading than without, AND a lower median |log10(ours / thesis)|.

A reading that does not improve its class explains none of its cells, even
those it happens to bring within 3x. Each cell then ends in exactly one
status (:func:`cell_status`, in this order):

* ``reproduced``: within 3x as the protocol is written;
* ``explained``: a reading that passed brings this cell within 3x (the first
  such reading in declared order: no picking by how close it lands);
* ``thesis_inconsistent``: the thesis's own numbers contradict each other
  (a proof, e.g. :func:`settling_bound`, or the closed-form ITAE of
  :mod:`sim.analytic_itae` for every declared reading);
* ``not_reproduced``: none of the above.

Combinations of readings count only when declared as one reading. A reading
of ``kind`` "trace" is recomputed from the cell's own run, "run" runs the cell
again with the reading applied, "rescale" changes the thesis's number only
(no run; it is said so in the report).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.metrics import SETTLING_BAND
from sim.trace import Trace

BAND = 3.0
"""A ratio ours/thesis within [1/BAND, BAND] counts as agreement."""
DEGREES_PER_RADIAN = 180.0 / math.pi
STATUSES = ("reproduced", "explained", "thesis_inconsistent", "not_reproduced")
CRITERION = ("a reading passes when, over every cell of its class, it raises the count within 3x of the thesis "
             "and lowers the median |log10(ours / thesis)|; only a reading that passed explains a cell")


def in_band(ratio: float | None) -> bool:
    """True when ``ratio`` is finite and within [1/3, 3]."""
    return ratio is not None and math.isfinite(ratio) and 1.0 / BAND <= ratio <= BAND


def log_distance(ratio: float | None) -> float:
    """|log10 ratio|; inf for a missing, diverged or non-positive ratio."""
    return abs(math.log10(ratio)) if ratio is not None and math.isfinite(ratio) and ratio > 0.0 else math.inf


def passes(within_before: int, within_after: int, median_before: float, median_after: float) -> bool:
    """The criterion (fixed before any reading runs): more cells within 3x and a lower median |log10 ratio|."""
    return within_after > within_before and median_after < median_before


@dataclass(frozen=True)
class Reading:
    """A declared reading: its name, what it changes, the class of cells it applies to, how it is applied."""

    name: str
    description: str
    cls: str
    """Which cells (words, for the report)."""
    applies: Callable[[dict[str, Any]], bool]
    """Cell (its key fields: protocol, axis, controller, noise, reference) -> meaningful there."""
    kind: str = "run"
    """``trace`` (recomputed from the cell's run), ``run`` (the cell run again), ``rescale`` (no run)."""


def find_readings(declared: Sequence[Reading], names: Sequence[str] | None, field: str = "reading") -> list[Reading]:
    """The declared readings named in ``names`` (None: all); ValueError naming ``field`` for an unknown one."""
    if names is None:
        return list(declared)
    by_name = {r.name: r for r in declared}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise ValueError(f"{field}: unknown reading {unknown[0]!r} (declared: {'; '.join(by_name)})")
    return [by_name[n] for n in names]


def judge(reading: Reading, before: dict[str, float | None], after: dict[str, float | None]) -> dict[str, Any]:
    """The report's entry of ``reading`` over its class: ``before`` and ``after`` map cell id -> ratio."""
    b = [before[k] for k in after]
    a = list(after.values())
    wb, wa = sum(in_band(r) for r in b), sum(in_band(r) for r in a)
    mb = statistics.median(log_distance(r) for r in b) if b else math.inf
    ma = statistics.median(log_distance(r) for r in a) if a else math.inf
    return {"name": reading.name, "class": reading.cls, "kind": reading.kind, "description": reading.description,
            "declared": True, "cells": len(a), "within_3x_before": wb, "within_3x_after": wa,
            "median_abs_log10_before": mb if math.isfinite(mb) else None,
            "median_abs_log10_after": ma if math.isfinite(ma) else None,
            "passed": bool(a) and passes(wb, wa, mb, ma), "ratios": dict(after)}


def cell_status(cell_id: str, ratio: float | None, judged: Sequence[dict[str, Any]],
                inconsistency: str | None = None) -> tuple[str, str | None, float | None]:
    """(status, explaining reading's name or None, its ratio or None) of one cell (see module doc)."""
    if in_band(ratio):
        return "reproduced", None, None
    for j in judged:
        r = j["ratios"].get(cell_id)
        if j["passed"] and cell_id in j["ratios"] and in_band(r):
            return "explained", j["name"], r
    if inconsistency:
        return "thesis_inconsistent", None, None
    return "not_reproduced", None, None


def status_counts(statuses: Sequence[str]) -> dict[str, int]:
    """How many cells end in each status."""
    return {s: sum(1 for x in statuses if x == s) for s in STATUSES}


# ----- what the readings compute -----------------------------------------------------------------

def _trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if t.size > 1 else 0.0


def itae_of_speed(t: np.ndarray, velocity: np.ndarray) -> float:
    """The thesis's printed formula: integral of t |q_dot| dt (rad*s... in rad, as printed)."""
    return _trapezoid(t * np.abs(velocity), t)


def itae_from(t: np.ndarray, error: np.ndarray, t0: float) -> float:
    """ITAE with the clock started at ``t0``: integral over t >= t0 of (t - t0) |e| dt."""
    keep = t >= t0 - 1e-12
    tt = t[keep]
    return _trapezoid((tt - t0) * np.abs(error[keep]), tt)


def settling_bound(settling: float | None, t0: float, change: float, band: float = SETTLING_BAND) -> float | None:
    """Least ITAE of an error that decays monotonically from t0 and leaves the band at ``settling`` (s)."""
    if settling is None or settling <= t0:
        return None
    return band * abs(change) * (settling**2 - t0**2) / 2.0


def settling_inconsistency(thesis_itae: float, thesis_settling: float | None, t0: float, change: float) -> str | None:
    """The proof, in words, that a step cell's printed ITAE is below what its printed settling time implies
    (None when it is not)."""
    bound = settling_bound(thesis_settling, t0, change)
    if bound is None or thesis_itae >= bound:
        return None
    return (f"the thesis's settling time {thesis_settling:g} s means |e| >= {SETTLING_BAND:g} x {abs(change):g} "
            f"until then; an error decaying monotonically from t0 = {t0:g} s then has ITAE >= {SETTLING_BAND:g} x "
            f"({thesis_settling:g}^2 - {t0:g}^2) / 2 = {bound:.3g}, above the printed {thesis_itae:.3g}")


def trace_itae(trace: Trace, axis: str) -> float:
    """ITAE of ``axis`` from the run's start (the trace's own samples)."""
    i = trace.axis(axis)
    return _trapezoid(trace.t * np.abs(trace.error[:, i]), trace.t)


def ratio_of(ours: float, thesis: float) -> float | None:
    """ours / thesis, None when ours is not finite."""
    if not (math.isfinite(ours) and thesis > 0.0):
        return None
    return ours / thesis


def with_value(tree: dict[str, Any], path: tuple[str, ...], value: Any) -> dict[str, Any]:
    """Deep copy of ``tree`` with ``path`` set to ``value``."""
    import copy

    out = copy.deepcopy(tree)
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


def readings_table(judged: Sequence[dict[str, Any]]) -> list[str]:
    """Markdown rows of judged readings: class, within 3x and median |log10 ratio| before/after, verdict."""
    def med(x: float | None) -> str:
        return "inf" if x is None else f"{x:.2f}"

    lines = [f"Criterion (fixed before running): {CRITERION}.", "",
             "| reading | kind | class | cells | within 3x before -> after | median abs log10 before -> after | passed |",
             "|---|---|---|---|---|---|---|"]
    for j in judged:
        name = j["name"].replace("|", "\\|")  # a name's bars would split the table's cells
        lines.append(f"| {name} | {j['kind']} | {j['class']} | {j['cells']} | {j['within_3x_before']} -> "
                     f"{j['within_3x_after']} | {med(j['median_abs_log10_before'])} -> {med(j['median_abs_log10_after'])} | "
                     f"{'yes' if j['passed'] else 'no'} |")
    return lines

"""Candidate causes of a gap between our ITAE and the thesis's, each one computed, not guessed.

A cell whose ratio ours/thesis lies outside [1/3, 3] gets every applicable
hypothesis run; each gives the ratio ours/thesis with that hypothesis
applied. The closest to 1 inside the band explains the gap; when none lands
in the band the cell is "unexplained".

Hypotheses on a trace (no new run): the thesis's printed formula, which
integrates t |q_dot| instead of t |e| (3.1); the ITAE clock started at the
reference's switching time instead of the run's start; the thesis's number
in degrees (a units slip). Hypotheses that run again: the step (or the
exponential) at t = 0 instead of 1 s; the other reference (PD on the
exponential, CTP on the step); the noise on the position only (3.4 read
without its difference quotient). And the thesis against itself: an error
that decays monotonically and stays outside the 2 % band until the settling
time T_s the thesis prints has ITAE >= 0.02 |change| (T_s^2 - t0^2) / 2
(for a step, where the final-value and the tracking error are one); when
the thesis's ITAE is below that bound its cell contradicts itself, and the
hypothesis compares ours with the bound.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from sim.metrics import SETTLING_BAND
from sim.trace import Trace

BAND = 3.0
"""A ratio ours/thesis within [1/BAND, BAND] counts as agreement."""
DEGREES_PER_RADIAN = 180.0 / math.pi


def in_band(ratio: float | None) -> bool:
    """True when ``ratio`` is finite and within [1/3, 3]."""
    return ratio is not None and math.isfinite(ratio) and 1.0 / BAND <= ratio <= BAND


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


def _ratio(ours: float, thesis: float) -> float | None:
    if not (math.isfinite(ours) and thesis > 0.0):
        return None
    return ours / thesis


def trace_hypotheses(trace: Trace, axis: str, thesis_itae: float, thesis_settling: float | None,
                     t0: float, change: float, step: bool) -> list[dict[str, Any]]:
    """Hypotheses computed from the cell's own trace (see module doc). ``step``: the reference is a
    step, so the final-value settling time bounds the tracking error (for a moving reference it does not)."""
    i = trace.axis(axis)
    e = trace.error[:, i]
    out = [
        {"name": "printed formula: t |q_dot| instead of t |e|", "ratio": _ratio(itae_of_speed(trace.t, trace.velocity[:, i]), thesis_itae)},
        {"name": f"ITAE clock from the reference's switch (t0 = {t0:g} s)", "ratio": _ratio(itae_from(trace.t, e, t0), thesis_itae)},
    ]
    if axis != "base_linear":  # an angle only: the linear axis is in m
        out.append({"name": "units slip: the thesis's error in degrees",
                    "ratio": _ratio(_trapz_itae(trace, i), thesis_itae / DEGREES_PER_RADIAN)})
    bound = settling_bound(thesis_settling, t0, change) if step else None
    if bound is not None and thesis_itae < bound:
        ours = _trapz_itae(trace, i)
        out.append({"name": f"thesis inconsistent with itself: its settling time {thesis_settling:g} s implies "
                            f"ITAE >= {bound:.3g}, above its printed {thesis_itae:.3g} (ratio = ours / that bound)",
                    "ratio": _ratio(ours, bound)})
    return out


def _trapz_itae(trace: Trace, i: int) -> float:
    return _trapezoid(trace.t * np.abs(trace.error[:, i]), trace.t)


def rerun_hypotheses(scenario_dump: dict[str, Any], axis: str, controller: str, noise: bool, thesis_itae: float,
                     run_itae: Callable[[dict[str, Any]], float]) -> list[dict[str, Any]]:
    """Hypotheses that need a new run of a modified scenario (``run_itae`` runs one and returns its ITAE)."""
    out = []
    ref = scenario_dump["reference"][axis]
    moved = _with(scenario_dump, ("reference", axis, "t0"), 0.0)
    out.append({"name": "reference switching at t = 0 instead of 1 s", "ratio": _ratio(run_itae(moved), thesis_itae)})
    if controller == "pd":
        swapped = _with(scenario_dump, ("reference", axis), {**ref, "kind": "exponential", "tau": 0.1})
        out.append({"name": "PD on the exponential (tau 0.1 s) instead of the step", "ratio": _ratio(run_itae(swapped), thesis_itae)})
    else:
        swapped = _with(scenario_dump, ("reference", axis), {**ref, "kind": "step"})
        out.append({"name": "CTP on the step instead of the exponential", "ratio": _ratio(run_itae(swapped), thesis_itae)})
    if noise:
        pos = _with(scenario_dump, ("sensor", "reading"), "position_only")
        out.append({"name": "noise on the position only (no difference quotient in the velocity)",
                    "ratio": _ratio(run_itae(pos), thesis_itae)})
    return out


def _with(tree: dict[str, Any], path: tuple[str, ...], value: Any) -> dict[str, Any]:
    """Deep copy of ``tree`` with ``path`` set to ``value``."""
    import copy

    out = copy.deepcopy(tree)
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


def explain(ratio: float | None, hypotheses: list[dict[str, Any]]) -> tuple[str, float | None]:
    """(explanation sentence, explained ratio) for a cell; '' and None when its ratio is in the band."""
    if in_band(ratio):
        return "", None
    shown = "n/a (ours diverged)" if ratio is None else f"x{ratio:.3g}"
    closing = [h for h in hypotheses if in_band(h["ratio"])]
    if not closing:
        tried = "; ".join(f"{h['name']} (x{h['ratio']:.3g})" if h["ratio"] is not None else f"{h['name']} (diverged)"
                          for h in hypotheses)
        return f"unexplained: none of the hypotheses run brings the ratio within [1/3, 3] ({tried}).", None
    best = min(closing, key=lambda h: abs(math.log(h["ratio"])))
    return (f"{best['name']} brings the ratio from {shown} to x{best['ratio']:.3g}"
            + (f" (also within the band: {', '.join(h['name'] for h in closing if h is not best)})" if len(closing) > 1 else "")
            + ".", best["ratio"])

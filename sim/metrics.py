"""Performance indices of a run, per axis (thesis 3.1).

ITAE = int t |e| dt, IAE = int |e| dt, ISE = int e^2 dt (trapezoid on the
trace's samples, t from the start of the run). Three settling times, all
with a band of 2 % of the reference's total change and ``None`` when the run
ends outside it (the thesis's "N.E.") or the reference does not move:

* ``settling_time`` ("final-value settling"): after which the position stays
  within the band of the *final* reference value. For a reference that
  moves slowly into its end value this includes the reference's own travel:
  the exponential 1 - exp(-(t - 1)/0.1) itself needs 1 + 0.1 ln 50 = 1.391 s.
* ``tracking_settling_time``: after which the tracking error
  |r(t) - q(t)| stays within the band (how soon the controller follows).
* ``reference_settling_time``: when the reference itself enters the band of
  its final value (what a perfect tracker's final-value settling would be).

Overshoot: the largest excursion past the final reference, in % of that change.
"""

from __future__ import annotations

from typing import Any

import numpy as np

SETTLING_BAND = 0.02


def _trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    if t.shape[0] < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def running_itae(t: np.ndarray, error: np.ndarray) -> np.ndarray:
    """Cumulative ITAE over time, (N, n_axes) for error (N, n_axes)."""
    w = t[:, None] * np.abs(error)
    out = np.zeros_like(w)
    out[1:] = np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None], axis=0)
    return out


def itae_increment(t: np.ndarray, error: np.ndarray) -> np.ndarray:
    """ITAE added over the samples ``t`` (N,) of ``error`` (N, n_axes), trapezoid rule;
    summing the increments of consecutive chunks that share their seam rows
    gives the ITAE of the whole run."""
    if t.shape[0] < 2:
        return np.zeros(error.shape[1])
    w = t[:, None] * np.abs(error)
    return np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None], axis=0)


def settling_time(t: np.ndarray, error: np.ndarray, change: float, band: float = SETTLING_BAND) -> float | None:
    """Time after which |error| stays within ``band * |change|``; None if never."""
    if abs(change) < 1e-12:
        return None
    outside = np.flatnonzero(np.abs(error) > band * abs(change))
    if outside.size == 0:
        return float(t[0])
    last = int(outside[-1])
    if last >= t.shape[0] - 1:
        return None
    return float(t[last + 1])


def overshoot_percent(position: np.ndarray, final_reference: float, change: float) -> float | None:
    """Largest excursion beyond the final reference, in % of the change."""
    if abs(change) < 1e-12:
        return None
    beyond = (position - final_reference) * np.sign(change)
    return float(max(0.0, float(np.max(beyond))) / abs(change) * 100.0)


def axis_metrics(t: np.ndarray, position: np.ndarray, reference: np.ndarray) -> dict[str, Any]:
    """All indices of one axis from its sampled position and reference."""
    e = reference - position
    change = float(reference[-1] - reference[0])
    return {
        "itae": _trapezoid(t * np.abs(e), t),
        "iae": _trapezoid(np.abs(e), t),
        "ise": _trapezoid(e * e, t),
        "settling_time": settling_time(t, reference[-1] - position, change),
        "tracking_settling_time": settling_time(t, e, change),
        "reference_settling_time": settling_time(t, reference[-1] - reference, change),
        "overshoot_percent": overshoot_percent(position, float(reference[-1]), change),
        "final_error": float(e[-1]),
        "max_abs_error": float(np.max(np.abs(e))),
    }


def format_settling(value: float | None) -> str:
    """Settling time for tables: seconds, or N.E. when never settled."""
    return "N.E." if value is None else f"{value:.3f}"

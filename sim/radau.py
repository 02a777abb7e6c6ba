"""The 3-stage Radau IIA method (order 5, L-stable, stiffly accurate).

Used at a fixed step for continuous control, where the thesis's gains put
closed-loop poles near -5e5 1/s: L-stability damps those modes in one step
whatever their speed, and with Newton iterated to convergence the result
does not depend on the Jacobian used, so two implementations (the full
kernel and the batch tuner) agree to round-off.
"""

from __future__ import annotations

import numpy as np

_S6 = np.sqrt(6.0)
RADAU_C = np.array([(4.0 - _S6) / 10.0, (4.0 + _S6) / 10.0, 1.0])
RADAU_A = np.array([
    [(88.0 - 7.0 * _S6) / 360.0, (296.0 - 169.0 * _S6) / 1800.0, (-2.0 + 3.0 * _S6) / 225.0],
    [(296.0 + 169.0 * _S6) / 1800.0, (88.0 + 7.0 * _S6) / 360.0, (-2.0 - 3.0 * _S6) / 225.0],
    [(16.0 - _S6) / 36.0, (16.0 + _S6) / 36.0, 1.0 / 9.0],
])
NEWTON_TOL = 1e-13
"""Newton stops when the largest stage update is below NEWTON_TOL * (1 + |y|)."""
NEWTON_MAX_ITER = 40

GRADING = np.array([2.0**-10, 2.0**-10, 2.0**-9, 2.0**-8, 2.0**-7] + [2.0**-6] * 63)
"""Step fractions of a period that starts at a discontinuity (a reference step,
the start of an exponential or ramp, a pulse edge): 2^-10, 2^-10, 2^-9, 2^-8,
2^-7 of the period, then 63 steps of 2^-6 (they sum to one). The first steps,
~1 us at 1 kHz, resolve the fast transient the jump excites (time constants
down to ~30 us for the thesis's gains); a plain 1 ms step would only land on
the slow manifold after it."""


FINE_SUBSTEPS = 16
"""Equal steps per period in the FINE_PERIODS periods after a discontinuity's
period, while the slower of the fast closed-loop modes (e.g. -4.4e3 1/s for
the thesis's shoulder PD) are still decaying."""
FINE_PERIODS = 4


def graded_periods(ref_kinds: np.ndarray, ref_params: np.ndarray, dist: np.ndarray, t0: float, dt: float,
                   n_steps: int) -> np.ndarray:
    """Step pattern of each period [t0 + k dt, t0 + (k+1) dt) (int, n_steps): 2 = it
    starts at a discontinuity or at t = 0 (geometric :data:`GRADING`), 1 = one of the
    :data:`FINE_PERIODS` after it (:data:`FINE_SUBSTEPS` equal steps), 0 = plain."""
    times: list[float] = [0.0]  # the start: the initial state need not be at rest on the slow manifold
    for kind, prm in zip(ref_kinds, ref_params, strict=True):
        if kind in (1, 2):  # step, exponential
            times.append(float(prm[0]))
        elif kind == 3:  # ramp: start and end
            times += [float(prm[0]), float(prm[3])]
    for row in dist:
        times += [float(row[2]), float(row[3])]
    out = np.zeros(n_steps, dtype=np.int64)
    for t in times:
        k = int(np.floor((t - t0) / dt + 1e-9))
        for j in range(max(k + 1, 0), min(k + 1 + FINE_PERIODS, n_steps)):
            out[j] = max(out[j], 1)
        if 0 <= k < n_steps:
            out[k] = 2
    return out

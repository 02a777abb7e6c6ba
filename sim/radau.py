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

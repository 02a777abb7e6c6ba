"""What every loop does at each output sample: the status codes it returns, the divergence check and the
recording of the sample into the output arrays.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.kernel.dynamics import (
    INLINE,
)
from sim.kernel.signal_rows import S_PM, S_R, S_RD, S_TAU, S_U, S_UC

STATUS_OK, STATUS_DIVERGED, STATUS_UNDERFLOW, STATUS_STEP_CAP, STATUS_LAW = 0, 1, 2, 3, 4
"""``STATUS_STEP_CAP``: the adaptive loop took ``max_steps`` steps in this call and stopped at the last whole
output sample (its row is the new state: the caller resumes from it, the same run as one call).
``STATUS_LAW``: a custom control law gave a non-finite torque (the run stops at that sample)."""


@njit(**INLINE)
def diverged(y: np.ndarray, nv: int, p_max: float, v_max: float) -> bool:
    """A state entry is not finite, or a position beyond ``p_max`` or a velocity beyond ``v_max`` (SI)."""
    for i in range(y.shape[0]):
        if not np.isfinite(y[i]):
            return True
    for i in range(nv):  # noqa: SIM110 - a loop numba compiles (no generator in any())
        if abs(y[i]) > p_max or abs(y[nv + i]) > v_max:
            return True
    return False


@njit(**INLINE)
def record_sample(k: int, t: float, y: np.ndarray, sig: np.ndarray, T: np.ndarray, Y: np.ndarray, Rr: np.ndarray,
                  Rd: np.ndarray, PM: np.ndarray, TAU: np.ndarray, U: np.ndarray, UC: np.ndarray) -> None:
    """Sample ``k`` at time ``t`` (s): the state ``y`` and the signal matrix's reference, measurement, forces and
    torques into row ``k`` of the output arrays."""
    T[k] = t
    for i in range(y.shape[0]):
        Y[k, i] = y[i]
    for i in range(Rr.shape[1]):
        Rr[k, i] = sig[S_R, i]
        Rd[k, i] = sig[S_RD, i]
        PM[k, i] = sig[S_PM, i]
        TAU[k, i] = sig[S_TAU, i]
    for i in range(U.shape[1]):
        U[k, i] = sig[S_U, i]
        UC[k, i] = sig[S_UC, i]

"""Small dense LU factorisation with partial pivoting, in place, for the implicit integrators' Newton
matrices (:mod:`sim.kernel.continuous`, :mod:`sim.kernel.radau_loop`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.kernel.dynamics import (
    INNER,
)


@njit(**INNER)
def lu_factor(A: np.ndarray, piv: np.ndarray) -> bool:
    n = A.shape[0]
    for c in range(n):
        best = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[best, c]):
                best = r
        piv[c] = best
        if A[best, c] == 0.0:
            return False
        if best != c:
            for j in range(n):
                tmp = A[c, j]
                A[c, j] = A[best, j]
                A[best, j] = tmp
        for r in range(c + 1, n):
            A[r, c] /= A[c, c]
            f = A[r, c]
            for j in range(c + 1, n):
                A[r, j] -= f * A[c, j]
    return True


@njit(**INNER)
def lu_solve(A: np.ndarray, piv: np.ndarray, b: np.ndarray) -> None:
    n = A.shape[0]
    for c in range(n):
        p = piv[c]
        if p != c:
            tmp = b[c]
            b[c] = b[p]
            b[p] = tmp
    for r in range(n):
        s = b[r]
        for j in range(r):
            s -= A[r, j] * b[j]
        b[r] = s
    for r in range(n - 1, -1, -1):
        s = b[r]
        for j in range(r + 1, n):
            s -= A[r, j] * b[j]
        b[r] = s / A[r, r]

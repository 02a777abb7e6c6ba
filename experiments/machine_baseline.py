"""A fixed compiled workload timed beside the speed benchmarks, to tell a slow machine from slow code.

:func:`machine_baseline` runs the same arithmetic every time (a chain of 3x3 rotations built from
sines and cosines, the kind of work the simulation kernel does) on one or more threads at once; its
wall time moves with the machine's speed and load, never with the project's code. A benchmark figure
that moved while the baseline did not is the code's doing; one that moved with the baseline is the
machine's.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

ITERATIONS = 1_000_000
"""Rotations per thread (about 25 ms of one core of the 2-core machine when it is quiet)."""


@njit(cache=True, nogil=True)
def _rotation_chain(n: int, seed: float) -> float:
    """Compose ``n`` small rotations about a tilted axis; returns a number that depends on all of them."""
    r = np.eye(3)
    out = np.empty((3, 3))
    ux, uy, uz = 0.48, 0.6, 0.64
    for k in range(n):
        angle = seed + 1e-6 * k
        c, s = np.cos(angle), np.sin(angle)
        t = 1.0 - c
        j = ((c + ux * ux * t, ux * uy * t - uz * s, ux * uz * t + uy * s),
             (uy * ux * t + uz * s, c + uy * uy * t, uy * uz * t - ux * s),
             (uz * ux * t - uy * s, uz * uy * t + ux * s, c + uz * uz * t))
        for a in range(3):
            for b in range(3):
                out[a, b] = r[a, 0] * j[0][b] + r[a, 1] * j[1][b] + r[a, 2] * j[2][b]
        for a in range(3):
            for b in range(3):
                r[a, b] = out[a, b]
    return r[0, 0] + r[1, 1] + r[2, 2]


def machine_baseline(threads: int = 1, iterations: int = ITERATIONS, repeats: int = 3) -> float:
    """Wall seconds (best of ``repeats``) for ``threads`` copies of the fixed workload run at once."""
    _rotation_chain(10, 0.1)  # compile or load outside the timing
    best = math.inf
    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        for _ in range(repeats):
            start = time.perf_counter()
            list(pool.map(lambda i: _rotation_chain(iterations, 0.1 + i), range(max(1, threads))))
            best = min(best, time.perf_counter() - start)
    return best

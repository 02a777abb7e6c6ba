"""An independent expectation for runs on the robots: the PD loop with ideal servos, in closed form.

The robots' PD loop sends a velocity setpoint ``w = Kp e + Kd (r' - p')`` every period ``dt``; the
servos integrate it into a position target, ``q[k+1] = q[k] + dt w[k]``, and reach it one period
later (the measured position is the previous target, the measured rate the backward difference).
Per axis this is a linear recursion driven by the reference alone; its error gives the ITAE a run
on the robots should show when no servo limit is reached. The references are evaluated here from
their specs (min-jerk segments, y0 + (y1 - y0)(10 s^3 - 15 s^4 + 6 s^5)), not by the simulator.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

from sim.scenario import ReferenceSpec

Reference = Callable[[float], tuple[float, float]]
"""t (s) -> (position, velocity) of one axis's reference"""


def min_jerk(t: float, t0: float, y0: float, y1: float, duration: float) -> tuple[float, float]:
    """Position and velocity at ``t`` of a min-jerk move y0 -> y1 over [t0, t0 + duration]."""
    s = min(max((t - t0) / duration, 0.0), 1.0)
    moving = 0.0 < s < 1.0
    return y0 + (y1 - y0) * (10 * s**3 - 15 * s**4 + 6 * s**5), (y1 - y0) * 30 * s**2 * (1 - s) ** 2 / duration * moving


def reference(spec: ReferenceSpec, start: float) -> Reference:
    """The reference of a ``min_jerk`` or ``waypoints`` spec; ``start`` (the axis's initial position) where unset."""
    if spec.kind == "min_jerk":
        y0 = start if spec.start is None else spec.start
        return lambda t: min_jerk(t, spec.t0, y0, spec.target, spec.duration)
    if spec.kind == "waypoints":
        points = list(spec.waypoints)

        def through(t: float) -> tuple[float, float]:
            if t <= points[0][0]:
                return points[0][1], 0.0
            for (ta, ya), (tb, yb) in itertools.pairwise(points):
                if t < tb:
                    return min_jerk(t, ta, ya, yb, tb - ta)
            return points[-1][1], 0.0

        return through
    raise ValueError(f"reference kind {spec.kind!r} is not modelled here")


def pd_loop_itae(ref: Reference, kp: float, kd: float, duration: float, rate_hz: float, start: float) -> float:
    """ITAE (trapezoid on the loop's grid) of one axis under the ideal-servo PD loop, from rest at ``start``."""
    dt = 1.0 / rate_hz
    n = int(round(duration * rate_hz)) + 1
    t = np.arange(n) * dt
    err = np.zeros(n)
    target = measured = previous = start
    for k in range(n):
        rate = (measured - previous) / dt if k else 0.0
        r, rd = ref(float(t[k]))
        err[k] = r - measured
        target = target + dt * (kp * err[k] + kd * (rd - rate))
        previous, measured = measured, target  # measured next period: this period's target
    f = t * np.abs(err)
    return float(np.sum((f[1:] + f[:-1]) * 0.5 * dt))

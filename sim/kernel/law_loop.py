"""The discrete loop with a custom control law: compiled once for every law.

The law is a first-class function of type :data:`sim.kernel.custom_control.LAW_TYPE`; the loop
(:func:`sim.kernel.discrete_loop.discrete_loop`) is compiled with that type in its signature, so a new law only
compiles itself (:mod:`sim.custom_law`), never the loop.
"""

from __future__ import annotations

from typing import Any

import numba
from numba import njit

from sim.kernel.custom_control import LAW_TYPE
from sim.kernel.discrete_loop import discrete_loop

_COMPILED: dict[tuple, Any] = {}


def _simulate_discrete_law(law, needs, plant, wsp, ctrl, ws1, ws2, ref_kinds, ref_params, sensor_mode,
                           quantum, noise, dist, y0, t0, dt, n_steps, n_sub, p_max, v_max, memory, T, Y, Rr, Rd,
                           PM, TAU, U, UC):
    return discrete_loop(law, needs, plant, wsp, ctrl, ws1, ws2, ref_kinds, ref_params, sensor_mode, quantum,
                         noise, dist, y0, t0, dt, n_steps, n_sub, p_max, v_max, memory, T, Y, Rr, Rd, PM, TAU, U,
                         UC)


def simulate_discrete_law(law: Any, needs: int, *args: Any) -> tuple[int, float, int]:
    """:func:`sim.kernel.discrete_loop.simulate_discrete`'s arguments (after its ``law, needs``) after a compiled law and its model mask
    ``needs``; the loop is compiled (and cached on disk) once per argument types, not per law."""
    arg_types = tuple(numba.typeof(a) for a in args)
    entry = _COMPILED.get(arg_types)
    if entry is None:
        signature = (LAW_TYPE, numba.types.int64, *arg_types)
        entry = njit(signature, cache=True, nogil=True)(_simulate_discrete_law)
        _COMPILED[arg_types] = entry
    return entry(law, needs, *args)

"""Discrete control: the controller runs every ``dt`` on sampled, quantised, noisy measurements; its torque
is held while the plant is integrated by classic RK4 in ``n_sub`` sub-steps (the plant alone is not stiff).

State ``y = [p (nv), v (nv), x, y]``: axis positions (for a base ``p`` starts with the path length ``s`` and
heading ``phi``), quasi-velocities, and the base's world position when there is a base. Status codes in
:mod:`sim.kernel.samples`.
"""

from __future__ import annotations

from types import FunctionType

import numpy as np
from numba import njit

from sim.kernel.control_law import C_NU, C_NV, control_step, pack_controller
from sim.kernel.custom_control import (
    LAW_MATRICES,
    LAW_ROWS,
)
from sim.kernel.dynamics import (
    H_HAS_BASE,
    INNER,
)
from sim.kernel.plant import closed_form_kind, plant_disturbances, plant_io, plant_rate, plant_rate_closed_kind
from sim.kernel.samples import STATUS_DIVERGED, STATUS_LAW, STATUS_OK, diverged, record_sample
from sim.kernel.sensors import measure_discrete
from sim.kernel.signal_rows import S_R, S_ROWS, S_TAU
from sim.kernel.signals import clear_disturbances, reference_rows


def _discrete_loop(law, needs: int, plant: np.ndarray, wsp: np.ndarray, ctrl: tuple, ws1: np.ndarray,
                  ws2: np.ndarray, ref_kinds: np.ndarray, ref_params: np.ndarray, sensor_mode: int,
                  quantum: np.ndarray, noise: np.ndarray, dist: np.ndarray, y0: np.ndarray, t0: float, dt: float,
                  n_steps: int, n_sub: int, p_max: float, v_max: float, memory: np.ndarray, T: np.ndarray,
                  Y: np.ndarray, Rr: np.ndarray, Rd: np.ndarray, PM: np.ndarray, TAU: np.ndarray,
                  U: np.ndarray, UC: np.ndarray) -> tuple[int, float, int]:
    """Controller at 1/dt Hz with zero-order hold from ``t0``; returns (status, t_fail, samples written).

    ``plant``, ``ctrl``'s trees: packed trees; ``wsp``, ``ws1``, ``ws2``: their
    workspaces. Writes samples 0..n_steps (n_steps + 1 rows; the last one is
    the state at ``t0 + n_steps dt`` and its control). ``noise`` row k belongs
    to sample k. ``memory = [have_previous, pm held (nv), vm held (nv), settings]``
    carries the last measurement across calls (see :func:`measure_discrete`);
    it is updated in place, and the state at the end is left in ``Y[n_steps]``.
    ``U`` gets the applied (saturated) actuator torques, ``UC`` the commanded. ``law``: None for the
    built-in laws of ``ctrl``, else a custom law (:mod:`sim.kernel.custom_control`, reading the model terms
    in the mask ``needs``) that replaces them; a law's non-finite torque ends the run with ``STATUS_LAW``
    at that sample (recorded).
    """
    cfg, tree1, tree2 = pack_controller(ctrl)
    rows = np.zeros((len(LAW_ROWS), max(int(cfg[C_NV]), int(cfg[C_NU]))))
    mats = np.zeros((len(LAW_MATRICES), int(cfg[C_NV]), int(cfg[C_NV])))
    clear_disturbances(plant, wsp)
    k0 = np.round(t0 / dt)  # times from the global sample index: chunked runs equal one run bit for bit
    nv = quantum.shape[0]
    ny = y0.shape[0]
    nu = U.shape[1]
    y = y0.copy()
    sig = np.zeros((S_ROWS, max(nv, nu)))
    kk = np.empty(4 * ny)
    o_y, o_dy, o_u = plant_io(plant)
    n_dist = dist.shape[0]
    h = dt / n_sub
    has_base = int(plant[H_HAS_BASE])
    closed = closed_form_kind(plant, wsp)
    for k in range(n_steps + 1):
        t = (k0 + k) * dt
        t_left = np.nextafter((k0 + k + 1) * dt, -np.inf)
        measure_discrete(sensor_mode, quantum, noise, k, k0 + k, dt, y, has_base, memory, k < n_steps, sig)
        reference_rows(ref_kinds, ref_params, t, sig, S_R)
        law_ok = control_step(law, needs, cfg, tree1, ws1, tree2, ws2, sig, t, rows, mats)
        record_sample(k, t, y, sig, T, Y, Rr, Rd, PM, TAU, U, UC)
        if not law_ok:
            return STATUS_LAW, t, k + 1
        if k == n_steps:
            break
        for i in range(nv):
            wsp[o_u + i] = sig[S_TAU, i]
        for sub in range(n_sub):
            ts = t + sub * h
            ok = True
            for stage in range(4):  # classic RK4
                c = 0.0 if stage == 0 else (1.0 if stage == 3 else 0.5)
                for i in range(ny):
                    wsp[o_y + i] = y[i] if stage == 0 else y[i] + c * h * kk[(stage - 1) * ny + i]
                if n_dist > 0:  # pulses switch at sample times only: never past this period's end
                    plant_disturbances(plant, wsp, dist, min(ts + c * h, t_left))
                    ok &= plant_rate(plant, wsp)
                elif closed > 0:  # no disturbance: the fext block stays zero, the closed form applies
                    ok &= plant_rate_closed_kind(plant, wsp, closed)
                else:
                    ok &= plant_rate(plant, wsp)
                for i in range(ny):
                    kk[stage * ny + i] = wsp[o_dy + i]
            for i in range(ny):
                y[i] += h / 6.0 * (kk[i] + 2.0 * kk[ny + i] + 2.0 * kk[2 * ny + i] + kk[3 * ny + i])
            if not ok or diverged(y, nv, p_max, v_max):
                return STATUS_DIVERGED, ts + h, k + 1
    return STATUS_OK, 0.0, n_steps + 1


def _named_copy(fn: FunctionType, name: str) -> FunctionType:
    """``fn`` as a function of another name: a numba dispatcher (and disk-cache file) of its own."""
    copy = FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    copy.__qualname__ = name
    copy.__doc__ = fn.__doc__
    return copy
discrete_loop = njit(**INNER)(_discrete_loop)
"""The discrete loop inside other compiled code (:mod:`sim.kernel.law_loop`'s loop of custom laws)."""
simulate_discrete = njit(cache=True, nogil=True)(_named_copy(_discrete_loop, "simulate_discrete"))
"""The discrete loop called from Python: ``simulate_discrete(None, 0, plant, ...)`` runs the built-in laws
of ``ctrl``. The same body as :data:`discrete_loop`, compiled as the entry point itself rather than as a
wrapper that calls it, which would optimise the whole loop once more (about a fifth of its compile)."""

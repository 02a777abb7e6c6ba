"""Continuous control integrated by the L-stable two-stage Rosenbrock method ROS2 (Verwer et al. 1999,
gamma = 1 + 1/sqrt(2)); the default continuous integrator is :mod:`sim.kernel.radau_loop`.

The controller is part of the ODE, as in the thesis's simulations. The closed loop can have poles near
-5e5 1/s; the step uses a finite-difference Jacobian of the whole closed loop, an embedded first-order error
estimate and adaptive steps that land on every output time (references and pulses change only there).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.kernel.control_law import control, pack_controller
from sim.kernel.dynamics import (
    INNER,
)
from sim.kernel.linalg import lu_factor, lu_solve
from sim.kernel.plant import plant_disturbances, plant_io, plant_rate
from sim.kernel.samples import STATUS_DIVERGED, STATUS_OK, STATUS_STEP_CAP, STATUS_UNDERFLOW, diverged, record_sample
from sim.kernel.sensors import measure_continuous
from sim.kernel.signal_rows import S_R, S_ROWS, S_TAU
from sim.kernel.signals import clear_disturbances, reference_rows

ROS2_GAMMA = 1.0 + 1.0 / np.sqrt(2.0)


@njit(**INNER)
def closed_loop_rate(plant: np.ndarray, wsp: np.ndarray, cfg: np.ndarray, tree1: np.ndarray, ws1: np.ndarray,
                      tree2: np.ndarray, ws2: np.ndarray, ref_kinds: np.ndarray, ref_params: np.ndarray,
                      sensor_mode: int, quantum: np.ndarray, noise: np.ndarray, k: int, dt: float, dist: np.ndarray,
                      t: float, y: np.ndarray, sig: np.ndarray, dy: np.ndarray) -> bool:
    """dy = dy/dt of the closed loop (sensor, reference and controller inside the ODE)."""
    measure_continuous(sensor_mode, quantum, noise, k, dt, y, sig)
    reference_rows(ref_kinds, ref_params, t, sig, S_R)
    control(cfg, tree1, ws1, tree2, ws2, sig)
    o_y, o_dy, o_u = plant_io(plant)
    for i in range(quantum.shape[0]):
        wsp[o_u + i] = sig[S_TAU, i]
    ny = y.shape[0]
    for i in range(ny):
        wsp[o_y + i] = y[i]
    if dist.shape[0] > 0:
        plant_disturbances(plant, wsp, dist, t)
    ok = plant_rate(plant, wsp)
    for i in range(ny):
        dy[i] = wsp[o_dy + i]
    return ok


@njit(**INNER)
def _finish(stats: np.ndarray, h: float, accepted: int, rejected: int) -> None:
    stats[0] = h
    stats[1] += accepted
    stats[2] += rejected


@njit(cache=True, nogil=True)
def simulate_continuous(plant: np.ndarray, wsp: np.ndarray, ctrl: tuple, ws1: np.ndarray, ws2: np.ndarray,
                        ref_kinds: np.ndarray, ref_params: np.ndarray, sensor_mode: int, quantum: np.ndarray,
                        noise: np.ndarray, dist: np.ndarray, y0: np.ndarray, t0: float, dt: float, n_steps: int,
                        rtol: float, atol: float, h_min: float, max_steps: int, p_max: float, v_max: float,
                        T: np.ndarray, Y: np.ndarray, Rr: np.ndarray, Rd: np.ndarray, PM: np.ndarray,
                        TAU: np.ndarray, U: np.ndarray, UC: np.ndarray, stats: np.ndarray) -> tuple[int, float, int]:
    """Controller inside the ODE (ROS2, adaptive) from ``t0``; output every ``dt``.

    ``noise`` has n_steps + 2 rows: row k + 1 is the noise of sensor sample k,
    held over [t_k, t_k+1); row 0 is the sample before ``t0``. ``stats[0]``
    is the proposed step size (in: initial, out: last), ``stats[1:3]`` get
    the accepted and rejected step counts. ``max_steps`` (> 0) bounds the steps (accepted + rejected) of
    this call: once reached, the call ends at the last output sample it recorded with
    ``STATUS_STEP_CAP`` (rows 0..k written; the step size proposed at that sample is in ``stats[0]``),
    so the caller can check a deadline and resume from row k; 0 means no bound.

    Long on purpose: the whole integration is one compiled function so that its state stays in registers
    and its hot loop makes no calls (a call to a helper that is not inlined takes and drops a reference on
    every array it is passed); its parts are the inlined helpers it calls.
    """
    cfg, tree1, tree2 = pack_controller(ctrl)
    clear_disturbances(plant, wsp)
    k0 = np.round(t0 / dt)
    nv = quantum.shape[0]
    ny = y0.shape[0]
    nu = U.shape[1]
    nz = 2 * nv if ny <= 2 * nv + 2 else ny  # implicit part: positions and velocities (x, y never feed back; a slipping base's v_lat does)
    y = y0.copy()
    sig = np.zeros((S_ROWS, max(nv, nu)))
    f0 = np.empty(ny)
    fj = np.empty(ny)
    ft = np.empty(ny)
    f1 = np.empty(ny)
    yj = np.empty(ny)
    y1 = np.empty(ny)
    k1 = np.empty(ny)
    k2 = np.empty(ny)
    J = np.empty((nz, nz))
    W = np.empty((nz, nz))
    piv = np.empty(nz, dtype=np.int64)
    g = ROS2_GAMMA
    h_prop = stats[0] if stats[0] > 0.0 else dt
    accepted = 0
    rejected = 0
    t = 0.0
    for k in range(n_steps + 1):
        t_k = (k0 + k) * dt
        # output sample at t_k (sensor sample k, reference just at t_k)
        measure_continuous(sensor_mode, quantum, noise, k, dt, y, sig)
        reference_rows(ref_kinds, ref_params, t_k, sig, S_R)
        control(cfg, tree1, ws1, tree2, ws2, sig)
        record_sample(k, t_k, y, sig, T, Y, Rr, Rd, PM, TAU, U, UC)
        if k == n_steps:
            break
        t = t_k
        t_end = (k0 + k + 1) * dt
        t_left = np.nextafter(t_end, -np.inf)
        h_start = h_prop
        while t < t_end:
            if max_steps > 0 and accepted + rejected >= max_steps:
                _finish(stats, h_start, accepted, rejected)
                return STATUS_STEP_CAP, t_k, k + 1
            h = min(h_prop, t_end - t)
            ok = closed_loop_rate(plant, wsp, cfg, tree1, ws1, tree2, ws2, ref_kinds, ref_params, sensor_mode,
                                   quantum, noise, k, dt, dist, min(t, t_left), y, sig, f0)
            for j in range(nz):
                for i in range(ny):
                    yj[i] = y[i]
                eps = 1e-7 * max(1.0, abs(y[j]))
                yj[j] += eps
                ok &= closed_loop_rate(plant, wsp, cfg, tree1, ws1, tree2, ws2, ref_kinds, ref_params,
                                        sensor_mode, quantum, noise, k, dt, dist, min(t, t_left), yj, sig, fj)
                for i in range(nz):
                    J[i, j] = (fj[i] - f0[i]) / eps
            # time derivative of the closed loop (references enter through gains up to ~5e5): the
            # non-autonomous terms of the Rosenbrock stages, +g h f_t for k1 and -g h f_t for k2
            te = t + 1e-7 * max(1.0, abs(t))
            if te > t_left:
                te = t - 1e-7 * max(1.0, abs(t))
            ok &= closed_loop_rate(plant, wsp, cfg, tree1, ws1, tree2, ws2, ref_kinds, ref_params,
                                    sensor_mode, quantum, noise, k, dt, dist, te, y, sig, fj)
            for i in range(ny):
                ft[i] = (fj[i] - f0[i]) / (te - t)
            if not ok:
                _finish(stats, h_prop, accepted, rejected)
                return STATUS_DIVERGED, t, k + 1
            while True:
                for i in range(nz):
                    for j in range(nz):
                        W[i, j] = -g * h * J[i, j]
                    W[i, i] += 1.0
                if not lu_factor(W, piv):
                    _finish(stats, h_prop, accepted, rejected)
                    return STATUS_DIVERGED, t, k + 1
                for i in range(ny):
                    k1[i] = f0[i] + g * h * ft[i]
                lu_solve(W, piv, k1[:nz])
                for i in range(ny):
                    y1[i] = y[i] + h * k1[i]
                ok = closed_loop_rate(plant, wsp, cfg, tree1, ws1, tree2, ws2, ref_kinds, ref_params,
                                       sensor_mode, quantum, noise, k, dt, dist, min(t + h, t_left), y1, sig, f1)
                for i in range(ny):
                    k2[i] = f1[i] - 2.0 * k1[i] - g * h * ft[i]
                lu_solve(W, piv, k2[:nz])
                # error estimate filtered through W^-1 (Shampine), so stiff components that the
                # L-stable step damps anyway do not force tiny steps
                for i in range(ny):
                    yj[i] = 0.5 * h * (k1[i] + k2[i])
                lu_solve(W, piv, yj[:nz])
                err = 0.0
                for i in range(ny):
                    y_new = y[i] + 1.5 * h * k1[i] + 0.5 * h * k2[i]
                    scale = atol + rtol * max(abs(y[i]), abs(y_new))
                    e = yj[i] / scale
                    err += e * e
                err = np.sqrt(err / ny)
                if not ok or not np.isfinite(err):
                    err = 1e10
                factor = 0.9 / np.sqrt(max(err, 1e-10))
                factor = min(4.0, max(0.2, factor))
                if err <= 1.0:
                    for i in range(ny):
                        y[i] += 1.5 * h * k1[i] + 0.5 * h * k2[i]
                    clipped = h < h_prop
                    t = t + h if t + h < t_end else t_end
                    accepted += 1
                    h_prop = max(h_prop, h * factor) if clipped else h * factor
                    h_prop = min(h_prop, dt)
                    break
                rejected += 1
                h = h * factor
                h_prop = h
                if h < h_min:
                    _finish(stats, h_prop, accepted, rejected)
                    return STATUS_UNDERFLOW, t, k + 1
            if diverged(y, nv, p_max, v_max):
                _finish(stats, h_prop, accepted, rejected)
                return STATUS_DIVERGED, t, k + 1
    _finish(stats, h_prop, accepted, rejected)
    return STATUS_OK, 0.0, n_steps + 1

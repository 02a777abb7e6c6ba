"""Continuous control integrated by the 3-stage Radau IIA method at a fixed step.

The controller is part of the ODE (as the thesis simulated). Each step of
h = dt / n_sub solves the collocation equations by simplified Newton
iterations, to convergence (:data:`sim.radau.NEWTON_TOL`), with a
finite-difference Jacobian of the whole closed loop that is refreshed when
Newton slows down; so the result does not depend on the Jacobian and equals
the batch tuner's (:mod:`sim.batch`) to round-off. L-stability damps the
stiff closed-loop modes (poles near -5e5 1/s for the thesis's gains) in one
step. Sensors, references and pulses are sampled as in the ROS2 loop: noise
held per output period, references and disturbances at the stage times but
never past the period's end.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.kernel.continuous import closed_loop_rate
from sim.kernel.control_law import control, pack_controller
from sim.kernel.dynamics import INNER
from sim.kernel.linalg import lu_factor, lu_solve
from sim.kernel.samples import STATUS_DIVERGED, STATUS_OK, diverged, record_sample
from sim.kernel.sensors import measure_continuous
from sim.kernel.signal_rows import S_R, S_ROWS
from sim.kernel.signals import clear_disturbances, reference_rows

JAC_REFRESH_ITER = 6
"""Refresh the Jacobian when Newton needs more iterations than this."""


@njit(**INNER)
def _jacobian(plant: np.ndarray, wsp: np.ndarray, cfg: np.ndarray, tree1: np.ndarray, ws1: np.ndarray,
              tree2: np.ndarray, ws2: np.ndarray, ref_kinds: np.ndarray, ref_params: np.ndarray, sensor_mode: int,
              quantum: np.ndarray, noise: np.ndarray, k: int, dt: float, dist: np.ndarray, t: float, y: np.ndarray,
              sig: np.ndarray, J: np.ndarray, f0: np.ndarray, fj: np.ndarray, yj: np.ndarray, nz: int) -> bool:
    ok = closed_loop_rate(plant, wsp, cfg, tree1, ws1, tree2, ws2, ref_kinds, ref_params, sensor_mode, quantum,
                           noise, k, dt, dist, t, y, sig, f0)
    ny = y.shape[0]
    for j in range(ny):
        for i in range(ny):
            J[i, j] = 0.0
    for j in range(nz):
        for i in range(ny):
            yj[i] = y[i]
        eps = 1e-7 * max(1.0, abs(y[j]))
        yj[j] += eps
        ok &= closed_loop_rate(plant, wsp, cfg, tree1, ws1, tree2, ws2, ref_kinds, ref_params, sensor_mode, quantum,
                                noise, k, dt, dist, t, yj, sig, fj)
        for i in range(ny):
            J[i, j] = (fj[i] - f0[i]) / eps
    return ok


@njit(**INNER)
def _newton_matrix(J: np.ndarray, A: np.ndarray, h: float, W: np.ndarray, piv: np.ndarray) -> bool:
    ny = J.shape[0]
    for s in range(3):
        for q in range(3):
            for i in range(ny):
                for j in range(ny):
                    W[s * ny + i, q * ny + j] = -h * A[s, q] * J[i, j]
    for i in range(3 * ny):
        W[i, i] += 1.0
    return lu_factor(W, piv)


@njit(cache=True, nogil=True)
def simulate_continuous_radau(plant: np.ndarray, wsp: np.ndarray, ctrl: tuple, ws1: np.ndarray, ws2: np.ndarray,
                              ref_kinds: np.ndarray, ref_params: np.ndarray, sensor_mode: int, quantum: np.ndarray,
                              noise: np.ndarray, dist: np.ndarray, y0: np.ndarray, t0: float, dt: float, n_steps: int,
                              n_sub: int, graded: np.ndarray, grading: np.ndarray, fine: int, A: np.ndarray, c: np.ndarray,
                              newton_tol: float, newton_max: int,
                              p_max: float, v_max: float, T: np.ndarray, Y: np.ndarray, Rr: np.ndarray,
                              Rd: np.ndarray, PM: np.ndarray, TAU: np.ndarray, U: np.ndarray, UC: np.ndarray,
                              stats: np.ndarray) -> tuple[int, float, int]:
    """Controller inside the ODE, Radau IIA steps of dt / n_sub from ``t0``; output every ``dt``.

    Periods with ``graded[k] == 2`` (they start at a discontinuity) are split
    by the fractions in ``grading`` instead, those with ``graded[k] == 1``
    into ``fine`` equal steps (see :func:`sim.radau.graded_periods`). ``noise`` as for the ROS2 loop (row
    k + 1 = sample k). ``stats`` gets [steps, Newton iterations, Jacobian
    evaluations] added. ``U``/``UC``: applied (saturated) and commanded actuator torques.

    Long on purpose: the whole integration is one compiled function so that its state stays in registers
    and its hot loop makes no calls (a call to a helper that is not inlined takes and drops a reference on
    every array it is passed); its parts are the inlined helpers it calls.
    """
    cfg, tree1, tree2 = pack_controller(ctrl)
    clear_disturbances(plant, wsp)
    k0 = np.round(t0 / dt)  # times from the global sample index: chunked runs equal one run bit for bit
    nv = quantum.shape[0]
    ny = y0.shape[0]
    nu = U.shape[1]
    nz = 2 * nv if ny <= 2 * nv + 2 else ny  # a slipping base's v_lat (last) feeds back: all columns
    y = y0.copy()
    sig = np.zeros((S_ROWS, max(nv, nu)))
    f0 = np.empty(ny)
    fj = np.empty(ny)
    yj = np.empty(ny)
    ys = np.empty(ny)
    fs = np.empty(ny)
    J = np.zeros((ny, ny))
    W = np.empty((3 * ny, 3 * ny))
    piv = np.empty(3 * ny, dtype=np.int64)
    Z = np.zeros(3 * ny)
    F = np.zeros(3 * ny)
    R = np.zeros(3 * ny)
    h_uniform = dt / n_sub
    h_factored = 0.0
    have_jac = False
    steps = 0
    iters = 0
    jacs = 0
    for k in range(n_steps + 1):
        t_k = (k0 + k) * dt
        measure_continuous(sensor_mode, quantum, noise, k, dt, y, sig)
        reference_rows(ref_kinds, ref_params, t_k, sig, S_R)
        control(cfg, tree1, ws1, tree2, ws2, sig)
        record_sample(k, t_k, y, sig, T, Y, Rr, Rd, PM, TAU, U, UC)
        if k == n_steps:
            break
        t_left = np.nextafter((k0 + k + 1) * dt, -np.inf)
        level = graded[k]
        n_here = grading.shape[0] if level == 2 else (fine if level == 1 else n_sub)
        t = t_k
        for sub in range(n_here):
            h = grading[sub] * dt if level == 2 else (dt / fine if level == 1 else h_uniform)
            converged = False
            for attempt in range(2):
                if not have_jac or attempt == 1 or h != h_factored:
                    if not have_jac or attempt == 1:
                        ok = _jacobian(plant, wsp, cfg, tree1, ws1, tree2, ws2, ref_kinds, ref_params, sensor_mode,
                                       quantum, noise, k, dt, dist, min(t, t_left), y, sig, J, f0, fj, yj, nz)
                        jacs += 1
                    else:
                        ok = True
                    h_factored = h
                    if not ok or not _newton_matrix(J, A, h, W, piv):
                        stats[0] += steps
                        stats[1] += iters
                        stats[2] += jacs
                        return STATUS_DIVERGED, t, k + 1
                    have_jac = True
                for i in range(3 * ny):
                    Z[i] = 0.0
                for it in range(newton_max):
                    iters += 1
                    for s in range(3):
                        for i in range(ny):
                            ys[i] = y[i] + Z[s * ny + i]
                        closed_loop_rate(plant, wsp, cfg, tree1, ws1, tree2, ws2, ref_kinds, ref_params,
                                          sensor_mode, quantum, noise, k, dt, dist, min(t + c[s] * h, t_left), ys,
                                          sig, fs)
                        for i in range(ny):
                            F[s * ny + i] = fs[i]
                    for s in range(3):
                        for i in range(ny):
                            R[s * ny + i] = -Z[s * ny + i] + h * (A[s, 0] * F[i] + A[s, 1] * F[ny + i] + A[s, 2] * F[2 * ny + i])
                    lu_solve(W, piv, R)
                    big = 0.0
                    for s in range(3):
                        for i in range(ny):
                            Z[s * ny + i] += R[s * ny + i]
                            big = max(big, abs(R[s * ny + i]) / (1.0 + abs(y[i])))
                    if not np.isfinite(big):
                        break
                    if big < newton_tol:
                        converged = True
                        break
                    if it >= JAC_REFRESH_ITER and attempt == 0:
                        break
                if converged:
                    break
            if not converged:
                stats[0] += steps
                stats[1] += iters
                stats[2] += jacs
                return STATUS_DIVERGED, t, k + 1
            for i in range(ny):
                y[i] += Z[2 * ny + i]
            t += h
            steps += 1
            if diverged(y, nv, p_max, v_max):
                stats[0] += steps
                stats[1] += iters
                stats[2] += jacs
                return STATUS_DIVERGED, t, k + 1
    stats[0] += steps
    stats[1] += iters
    stats[2] += jacs
    return STATUS_OK, 0.0, n_steps + 1

"""Compiled closed-loop simulation: discrete (zero-order hold) and continuous control.

State ``y = [p (nv), v (nv), x, y]``: axis positions (for a base ``p`` starts
with the path length ``s`` and heading ``phi``), quasi-velocities, and the
base's world position when there is a base.

* **Discrete**: the controller runs every ``dt`` on sampled, quantised, noisy
  measurements; its torque is held while the plant is integrated by classic
  RK4 in ``n_sub`` sub-steps (the plant alone is not stiff).
* **Continuous**: the controller is part of the ODE, as in the thesis's
  simulations. The closed loop can have poles near -5e5 1/s, so it is
  integrated by the L-stable two-stage Rosenbrock method ROS2
  (Verwer et al. 1999, gamma = 1 + 1/sqrt(2)) with a finite-difference
  Jacobian of the whole closed loop, an embedded first-order error estimate
  and adaptive steps that land on every output time (references and pulses
  change only there).

Status codes: 0 finished, 1 diverged (non-finite or runaway state, or the
mass matrix lost positive definiteness), 2 step size underflow.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.kernel.dynamics import (
    T_FRICTION,
    T_HAS_BASE,
    T_PARENT,
    W_FEXT,
    W_H,
    W_L,
    W_M,
    W_QARM,
    W_R,
    W_SNV,
    cholesky_solve,
    crba,
    kinematics,
    rnea,
)
from sim.kernel.signals import disturbance_forces, reference

STATUS_OK, STATUS_DIVERGED, STATUS_UNDERFLOW = 0, 1, 2
CTRL_OPEN, CTRL_PD, CTRL_CTP = 0, 1, 2
SENSOR_IDEAL, SENSOR_ENCODER = 0, 1
ROS2_GAMMA = 1.0 + 1.0 / np.sqrt(2.0)
RK4_C = np.array([0.0, 0.5, 0.5, 1.0])


@njit(cache=True, inline="always")
def _ctp_part(tree: tuple, ws: tuple, off: int, n: int, Kp: np.ndarray, Kd: np.ndarray,
              pm: np.ndarray, vm: np.ndarray, r: np.ndarray, rd: np.ndarray, rdd: np.ndarray, tau: np.ndarray) -> None:
    """tau[off:off+n] = M(q) (rdd + Kd de + Kp e) + C v + G + F v with the tree's model."""
    has_base = tree[T_HAS_BASE]
    friction = tree[T_FRICTION]
    base_off = 2 if has_base == 1 else 0
    nb = n - base_off
    q_arm = ws[W_QARM]
    for i in range(nb):
        q_arm[i] = pm[off + base_off + i]
    scratch = ws[W_SNV]
    v = scratch[2]
    a = scratch[3]
    out = scratch[4]
    fext = ws[W_FEXT]
    fext[:, :] = 0.0
    for i in range(n):
        j = off + i
        v[i] = vm[j]
        a[i] = rdd[j] + Kd[j] * (rd[j] - vm[j]) + Kp[j] * (r[j] - pm[j])
    kinematics(tree, q_arm, ws)
    rnea(tree, ws, v, a, 1.0, fext, out)
    for i in range(n):
        tau[off + i] = out[i] + friction[i] * v[i]


@njit(cache=True, inline="always")
def control(ctrl: tuple, ws1: tuple, ws2: tuple, pm: np.ndarray, vm: np.ndarray, r: np.ndarray, rd: np.ndarray,
            rdd: np.ndarray, tau_app: np.ndarray, u: np.ndarray) -> None:
    """Controller law -> actuator torques ``u`` (saturated) -> applied generalized forces."""
    kind, Kp, Kd, B, Binv, u_open, u_max, tree1, off1, n1, tree2, off2, n2 = ctrl
    nv = pm.shape[0]
    tau = tau_app
    for i in range(nv):
        tau[i] = 0.0
    if kind == CTRL_PD:
        for i in range(nv):
            tau[i] = Kp[i] * (r[i] - pm[i]) + Kd[i] * (rd[i] - vm[i])
    elif kind == CTRL_CTP:
        _ctp_part(tree1, ws1, off1, n1, Kp, Kd, pm, vm, r, rd, rdd, tau)
        if n2 > 0:
            _ctp_part(tree2, ws2, off2, n2, Kp, Kd, pm, vm, r, rd, rdd, tau)
    nu = u.shape[0]
    for i in range(nu):
        s = u_open[i]
        for j in range(nv):
            s += Binv[i, j] * tau[j]
        if s > u_max[i]:
            s = u_max[i]
        elif s < -u_max[i]:
            s = -u_max[i]
        u[i] = s
    for i in range(nv):  # tau_app = B u (tau is no longer needed)
        s = 0.0
        for j in range(nu):
            s += B[i, j] * u[j]
        tau_app[i] = s


@njit(cache=True, inline="always")
def plant_rate(plant: tuple, ws: tuple, dist: np.ndarray, t: float, y: np.ndarray, tau_app: np.ndarray, dy: np.ndarray) -> bool:
    """dy/dt of the plant under applied generalized forces and disturbances."""
    parent = plant[T_PARENT]
    has_base = plant[T_HAS_BASE]
    friction = plant[T_FRICTION]
    nb = parent.shape[0]
    nv = tau_app.shape[0]
    off = 2 if has_base == 1 else 0
    q_arm = ws[W_QARM]
    for i in range(nb):
        q_arm[i] = y[off + i]
    kinematics(plant, q_arm, ws)
    scratch = ws[W_SNV]
    tau_d, zero, rhs, vdot, v = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4]
    fext = ws[W_FEXT]
    phi = y[1] if has_base == 1 else 0.0
    disturbance_forces(dist, t, ws[W_R], parent, phi, tau_d, fext)
    for i in range(nv):
        v[i] = y[nv + i]
        zero[i] = 0.0
    h = ws[W_H]
    rnea(plant, ws, v, zero, 1.0, fext, h)
    for i in range(nv):
        rhs[i] = tau_app[i] + tau_d[i] - h[i] - friction[i] * v[i]
    M = ws[W_M]
    crba(plant, ws, M)
    ok = cholesky_solve(M, rhs, ws[W_L], vdot)
    for i in range(nv):
        dy[i] = v[i]
        dy[nv + i] = vdot[i]
    if has_base == 1:
        dy[2 * nv] = v[0] * np.cos(y[1])
        dy[2 * nv + 1] = v[0] * np.sin(y[1])
    return ok


@njit(cache=True, inline="always")
def _measure_discrete(mode: int, quantum: np.ndarray, noise: np.ndarray, k: int, dt: float, y: np.ndarray,
                      have_prev: bool, pm_prev: np.ndarray, pm: np.ndarray, vm: np.ndarray) -> None:
    nv = pm.shape[0]
    for i in range(nv):
        if mode == SENSOR_IDEAL:
            pm[i] = y[i]
            vm[i] = y[nv + i]
        else:
            pm[i] = quantum[i] * (np.round(y[i] / quantum[i]) + noise[k, i])
            vm[i] = (pm[i] - pm_prev[i]) / dt if have_prev else 0.0


@njit(cache=True)
def _measure_continuous(mode: int, quantum: np.ndarray, noise: np.ndarray, k: int, dt: float, y: np.ndarray,
                        pm: np.ndarray, vm: np.ndarray) -> None:
    nv = pm.shape[0]
    for i in range(nv):
        pm[i] = y[i]
        vm[i] = y[nv + i]
        if mode == SENSOR_ENCODER:
            pm[i] += quantum[i] * noise[k + 1, i]
            vm[i] += quantum[i] * (noise[k + 1, i] - noise[k, i]) / dt


@njit(cache=True, inline="always")
def _diverged(y: np.ndarray, nv: int, p_max: float, v_max: float) -> bool:
    for i in range(y.shape[0]):
        if not np.isfinite(y[i]):
            return True
    for i in range(nv):
        if abs(y[i]) > p_max or abs(y[nv + i]) > v_max:
            return True
    return False


@njit(cache=True, inline="always")
def _record(k: int, t: float, y: np.ndarray, r: np.ndarray, rd: np.ndarray, pm: np.ndarray, tau: np.ndarray,
            u: np.ndarray, T: np.ndarray, Y: np.ndarray, Rr: np.ndarray, Rd: np.ndarray, PM: np.ndarray,
            TAU: np.ndarray, U: np.ndarray) -> None:
    T[k] = t
    Y[k, :] = y
    Rr[k, :] = r
    Rd[k, :] = rd
    PM[k, :] = pm
    TAU[k, :] = tau
    U[k, :] = u


@njit(cache=True)
def simulate_discrete(plant: tuple, wsp: tuple, ctrl: tuple, ws1: tuple, ws2: tuple, ref_kinds: np.ndarray,
                      ref_params: np.ndarray, sensor_mode: int, quantum: np.ndarray, noise: np.ndarray,
                      dist: np.ndarray, y0: np.ndarray, t0: float, dt: float, n_steps: int, n_sub: int,
                      p_max: float, v_max: float, memory: np.ndarray, T: np.ndarray, Y: np.ndarray, Rr: np.ndarray,
                      Rd: np.ndarray, PM: np.ndarray, TAU: np.ndarray, U: np.ndarray) -> tuple[int, float, int]:
    """Controller at 1/dt Hz with zero-order hold from ``t0``; returns (status, t_fail, samples written).

    Writes samples 0..n_steps (n_steps + 1 rows; the last one is the state at
    ``t0 + n_steps dt`` and its control). ``noise`` row k belongs to sample k.
    ``memory = [have_previous, pm_previous (nv)]`` carries the last measurement
    across calls (for the velocity derivative); it is updated in place, and
    the state at the end is left in ``Y[n_steps]``.
    """
    nv = quantum.shape[0]
    ny = y0.shape[0]
    nu = U.shape[1]
    y = y0.copy()
    r = np.empty(nv)
    rd = np.empty(nv)
    rdd = np.empty(nv)
    pm = np.empty(nv)
    pm_prev = np.empty(nv)
    vm = np.empty(nv)
    tau = np.empty(nv)
    u = np.empty(nu)
    kk = np.empty((4, ny))
    ys = np.empty(ny)
    h = dt / n_sub
    have_prev = memory[0] > 0.5
    for i in range(nv):
        pm_prev[i] = memory[1 + i]
    for k in range(n_steps + 1):
        t = t0 + k * dt
        _measure_discrete(sensor_mode, quantum, noise, k, dt, y, have_prev, pm_prev, pm, vm)
        have_prev = True
        if k < n_steps:
            for i in range(nv):
                pm_prev[i] = pm[i]
        memory[0] = 1.0
        for i in range(nv):
            memory[1 + i] = pm_prev[i]
        reference(ref_kinds, ref_params, t, r, rd, rdd)
        control(ctrl, ws1, ws2, pm, vm, r, rd, rdd, tau, u)
        _record(k, t, y, r, rd, pm, tau, u, T, Y, Rr, Rd, PM, TAU, U)
        if k == n_steps:
            break
        for sub in range(n_sub):
            ts = t + sub * h
            ok = True
            for stage in range(4):  # classic RK4; one call site for the inlined plant
                c = RK4_C[stage]
                for i in range(ny):
                    ys[i] = y[i] if stage == 0 else y[i] + c * h * kk[stage - 1, i]
                ok &= plant_rate(plant, wsp, dist, ts + c * h, ys, tau, kk[stage])
            for i in range(ny):
                y[i] += h / 6.0 * (kk[0, i] + 2.0 * kk[1, i] + 2.0 * kk[2, i] + kk[3, i])
            if not ok or _diverged(y, nv, p_max, v_max):
                return STATUS_DIVERGED, ts + h, k + 1
    return STATUS_OK, 0.0, n_steps + 1


@njit(cache=True)
def _closed_loop_rate(plant: tuple, wsp: tuple, ctrl: tuple, ws1: tuple, ws2: tuple, ref_kinds: np.ndarray,
                      ref_params: np.ndarray, sensor_mode: int, quantum: np.ndarray, noise: np.ndarray, k: int,
                      dt: float, dist: np.ndarray, t: float, y: np.ndarray, dy: np.ndarray, work: tuple) -> bool:
    r, rd, rdd, pm, vm, tau, u = work
    _measure_continuous(sensor_mode, quantum, noise, k, dt, y, pm, vm)
    reference(ref_kinds, ref_params, t, r, rd, rdd)
    control(ctrl, ws1, ws2, pm, vm, r, rd, rdd, tau, u)
    return plant_rate(plant, wsp, dist, t, y, tau, dy)


@njit(cache=True)
def _lu_factor(A: np.ndarray, piv: np.ndarray) -> bool:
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


@njit(cache=True)
def _lu_solve(A: np.ndarray, piv: np.ndarray, b: np.ndarray) -> None:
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


@njit(cache=True)
def _finish(stats: np.ndarray, h: float, accepted: int, rejected: int) -> None:
    stats[0] = h
    stats[1] += accepted
    stats[2] += rejected


@njit(cache=True)
def simulate_continuous(plant: tuple, wsp: tuple, ctrl: tuple, ws1: tuple, ws2: tuple, ref_kinds: np.ndarray,
                        ref_params: np.ndarray, sensor_mode: int, quantum: np.ndarray, noise: np.ndarray,
                        dist: np.ndarray, y0: np.ndarray, t0: float, dt: float, n_steps: int, rtol: float,
                        atol: float, h_min: float, p_max: float, v_max: float, T: np.ndarray, Y: np.ndarray,
                        Rr: np.ndarray, Rd: np.ndarray, PM: np.ndarray, TAU: np.ndarray, U: np.ndarray,
                        stats: np.ndarray) -> tuple[int, float, int]:
    """Controller inside the ODE (ROS2, adaptive) from ``t0``; output every ``dt``.

    ``noise`` has n_steps + 2 rows: row k + 1 is the noise of sensor sample k,
    held over [t_k, t_k+1); row 0 is the sample before ``t0``. ``stats[0]``
    is the proposed step size (in: initial, out: last), ``stats[1:3]`` get
    the accepted and rejected step counts.
    """
    nv = quantum.shape[0]
    ny = y0.shape[0]
    nu = U.shape[1]
    nz = 2 * nv  # implicit part: positions and velocities (x, y never feed back)
    y = y0.copy()
    work = (np.empty(nv), np.empty(nv), np.empty(nv), np.empty(nv), np.empty(nv), np.empty(nv), np.empty(nu))
    f0 = np.empty(ny)
    fj = np.empty(ny)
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
        t_k = t0 + k * dt
        # output sample at t_k (sensor sample k, reference just at t_k)
        r, rd, rdd, pm, vm, tau, u = work
        _measure_continuous(sensor_mode, quantum, noise, k, dt, y, pm, vm)
        reference(ref_kinds, ref_params, t_k, r, rd, rdd)
        control(ctrl, ws1, ws2, pm, vm, r, rd, rdd, tau, u)
        _record(k, t_k, y, r, rd, pm, tau, u, T, Y, Rr, Rd, PM, TAU, U)
        if k == n_steps:
            break
        t = t_k
        t_end = t0 + (k + 1) * dt
        t_left = np.nextafter(t_end, -np.inf)
        while t < t_end:
            h = min(h_prop, t_end - t)
            ok = _closed_loop_rate(plant, wsp, ctrl, ws1, ws2, ref_kinds, ref_params, sensor_mode, quantum, noise,
                                   k, dt, dist, min(t, t_left), y, f0, work)
            for j in range(nz):
                for i in range(ny):
                    yj[i] = y[i]
                eps = 1e-7 * max(1.0, abs(y[j]))
                yj[j] += eps
                ok &= _closed_loop_rate(plant, wsp, ctrl, ws1, ws2, ref_kinds, ref_params, sensor_mode, quantum,
                                        noise, k, dt, dist, min(t, t_left), yj, fj, work)
                for i in range(nz):
                    J[i, j] = (fj[i] - f0[i]) / eps
            if not ok:
                _finish(stats, h_prop, accepted, rejected)
                return STATUS_DIVERGED, t, k + 1
            while True:
                for i in range(nz):
                    for j in range(nz):
                        W[i, j] = -g * h * J[i, j]
                    W[i, i] += 1.0
                if not _lu_factor(W, piv):
                    _finish(stats, h_prop, accepted, rejected)
                    return STATUS_DIVERGED, t, k + 1
                for i in range(ny):
                    k1[i] = f0[i]
                _lu_solve(W, piv, k1[:nz])
                for i in range(ny):
                    y1[i] = y[i] + h * k1[i]
                ok = _closed_loop_rate(plant, wsp, ctrl, ws1, ws2, ref_kinds, ref_params, sensor_mode, quantum,
                                       noise, k, dt, dist, min(t + h, t_left), y1, f1, work)
                for i in range(ny):
                    k2[i] = f1[i] - 2.0 * k1[i]
                _lu_solve(W, piv, k2[:nz])
                err = 0.0
                for i in range(ny):
                    y_new = y[i] + 1.5 * h * k1[i] + 0.5 * h * k2[i]
                    scale = atol + rtol * max(abs(y[i]), abs(y_new))
                    e = 0.5 * h * (k1[i] + k2[i]) / scale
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
            if _diverged(y, nv, p_max, v_max):
                _finish(stats, h_prop, accepted, rejected)
                return STATUS_DIVERGED, t, k + 1
    _finish(stats, h_prop, accepted, rejected)
    return STATUS_OK, 0.0, n_steps + 1

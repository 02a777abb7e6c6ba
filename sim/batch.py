"""Batch simulation of one axis for gain tuning: many (Kp, Kd) at once.

The thesis tuned one axis at a time with the other axes held still. With
the others locked the axis is a one-degree-of-freedom system

    I w' = tau - b w - G(th),   G(th) = alpha cos(th) + beta sin(th),

whose I, b, alpha and beta are read from the pinocchio model at the locked
configuration (G of a revolute joint about a fixed axis always has this
form; the waist and the base have none). The controller is inside the ODE
(continuous control, as the thesis simulated), integrated by the same fixed
-step 3-stage Radau IIA scheme as the full simulator, so the two agree to
round-off (tests check it); candidates run in parallel threads (numba
prange). ITAE/IAE/ISE accumulate by the trapezoid rule on the 1/rate grid,
exactly as :mod:`sim.metrics` does on a trace.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from robot.model import DynamicsModel
from robot.model.axes import AXES
from sim.build import encode_reference, model_and_tree, sensor_quantum, snap_reference_times
from sim.kernel import readiness
from sim.kernel.signals import reference_axis
from sim.radau import FINE_SUBSTEPS, GRADING, NEWTON_MAX_ITER, NEWTON_TOL, RADAU_A, RADAU_C, graded_periods
from sim.scenario import ReferenceSpec

PD, CTP = 0, 1
ROWS = 7
"""Columns of :func:`evaluate_gains`'s rows."""
REJECTED = 2.0
"""``rows[:, 4]`` of a candidate that finished but broke the tuning's torque bound (1.0: diverged)."""


@dataclass(frozen=True)
class AxisPlant:
    """One axis with the others locked: I (kg*m^2 or kg), b, gravity alpha/beta (N*m)."""

    axis: str
    inertia: float
    friction: float
    alpha: float
    beta: float


def axis_plant(model: DynamicsModel, axis: str, q_locked: np.ndarray) -> AxisPlant:
    """Read the locked-axis parameters from the model at configuration ``q_locked``.

    ``q_locked`` is in the model's q layout; the axis's own coordinate is
    ignored (I and b do not depend on it; G is sampled at 0 and pi/2).
    """
    axes = AXES[model.name]
    i = axes.index(axis)
    M = model.mass_matrix(q_locked)
    inertia = float(M[i, i])
    friction = float(model.friction_coefficients()[i])
    if model.has_base and i < 2:
        return AxisPlant(axis, inertia, friction, 0.0, 0.0)
    qi = i + 1 if model.has_base else i
    q0, q1 = q_locked.copy(), q_locked.copy()
    q0[qi], q1[qi] = 0.0, np.pi / 2.0
    return AxisPlant(axis, inertia, friction, float(model.gravity(q0)[i]), float(model.gravity(q1)[i]))


@njit(cache=True, inline="always")
def _rate(ctrl: int, kp: float, kd: float, I: float, b: float, g: float, phase: float, Ic: float, bc: float,
          gc: float, phase_c: float, r: float, rd: float, rdd: float, th: float, w: float, thm: float, wm: float) -> float:
    """w' of the locked axis under PD or CTP (the CTP with its own model Ic, bc, gc, phase_c).

    Gravity alpha cos(th) + beta sin(th) is written g cos(th - phase).
    """
    if ctrl == 0:
        tau = kp * (r - thm) + kd * (rd - wm)
    else:
        tau = Ic * (rdd + kd * (rd - wm) + kp * (r - thm)) + gc * np.cos(thm - phase_c) + bc * wm
    return (tau - b * w - g * np.cos(th - phase)) / I


@njit(cache=True, parallel=True)
def simulate_axis_batch(ctrl: int, kp: np.ndarray, kd: np.ndarray, plant: np.ndarray, model: np.ndarray,
                        ref_kind: int, ref_params: np.ndarray, th0: float, dt: float, n_steps: int,
                        noise: np.ndarray, quantum: float, graded: np.ndarray, grading: np.ndarray, fine: int,
                        A: np.ndarray, c: np.ndarray, out: np.ndarray) -> None:
    """Simulate every candidate (kp[j], kd[j]); ``out[j] = [itae, iae, ise, final_error, diverged, t_fail]``.

    ``plant``/``model`` = [I, b, alpha, beta] of the plant and of the CTP's
    model. ``noise`` (n_steps + 2) in counts, held per period as in the
    kernel's continuous mode (row k + 1 = sample k), times ``quantum``.

    Long on purpose: the whole integration is one compiled function so that its state stays in registers
    and its hot loop makes no calls (a call to a helper that is not inlined takes and drops a reference on
    every array it is passed); its parts are the inlined helpers it calls.
    """
    I, b, al, be = plant[0], plant[1], plant[2], plant[3]
    Ic, bc, alc, bec = model[0], model[1], model[2], model[3]
    g, phase = np.hypot(al, be), np.arctan2(be, al)
    gc, phase_c = np.hypot(alc, bec), np.arctan2(bec, alc)
    h = dt
    for j in prange(kp.shape[0]):
        p = kp[j]
        d = kd[j]
        th = th0
        w = 0.0
        itae = 0.0
        iae = 0.0
        ise = 0.0
        r0, _, _ = reference_axis(ref_kind, ref_params, 0.0)
        e_prev = r0 - th
        diverged = 0.0
        t_fail = 0.0
        # frozen Jacobian of the closed loop at the start: [[0, 1], [j21, j22]]
        if ctrl == 0:
            j21 = -(p + (-al * np.sin(th0) + be * np.cos(th0))) / I
            j22 = -(d + b) / I
        else:
            j21 = -(Ic * p) / I
            j22 = -(Ic * d + b - bc) / I
        # Newton matrices N = I6 - h (A kron J) for z = [th_1, w_1, th_2, w_2, th_3, w_3], inverted once:
        # row 0 for the uniform step, rows 1.. for the graded fractions after a discontinuity
        n_h = 2 + grading.shape[0]
        Ni = np.zeros((n_h, 6, 6))
        for m in range(n_h):
            hm = dt if m == 0 else (dt / fine if m == 1 else grading[m - 2] * dt)
            N = np.zeros((6, 6))
            for s in range(3):
                for q in range(3):
                    N[2 * s, 2 * q + 1] -= hm * A[s, q]
                    N[2 * s + 1, 2 * q] -= hm * A[s, q] * j21
                    N[2 * s + 1, 2 * q + 1] -= hm * A[s, q] * j22
                N[2 * s, 2 * s] += 1.0
                N[2 * s + 1, 2 * s + 1] += 1.0
            Ni[m] = np.linalg.inv(N)
        Z = np.zeros(6)
        F = np.zeros(6)
        R = np.zeros(6)
        rs = np.zeros((3, 3))
        for k in range(n_steps):
            t_k = k * dt
            t_left = np.nextafter((k + 1) * dt, -np.inf)
            nk = noise[k + 1] * quantum
            dwk = (noise[k + 1] - noise[k]) * quantum / dt
            level = graded[k]
            n_here = grading.shape[0] if level == 2 else (fine if level == 1 else 1)
            t = t_k
            for sub in range(n_here):
                m = sub + 2 if level == 2 else (1 if level == 1 else 0)
                h = grading[sub] * dt if level == 2 else (dt / fine if level == 1 else dt)
                for s in range(3):
                    rs[s, 0], rs[s, 1], rs[s, 2] = reference_axis(ref_kind, ref_params, min(t + c[s] * h, t_left))
                tol_th = NEWTON_TOL * (1.0 + abs(th))
                tol_w = NEWTON_TOL * (1.0 + abs(w))
                if level == 2:
                    for q in range(6):
                        Z[q] = 0.0
                # otherwise Z starts from the previous step's stage increments (smooth solutions change little)
                for _ in range(NEWTON_MAX_ITER):
                    for s in range(3):
                        ths = th + Z[2 * s]
                        ws = w + Z[2 * s + 1]
                        F[2 * s] = ws
                        F[2 * s + 1] = _rate(ctrl, p, d, I, b, g, phase, Ic, bc, gc, phase_c, rs[s, 0], rs[s, 1],
                                             rs[s, 2], ths, ws, ths + nk, ws + dwk)
                    for s in range(3):
                        R[2 * s] = -Z[2 * s] + h * (A[s, 0] * F[0] + A[s, 1] * F[2] + A[s, 2] * F[4])
                        R[2 * s + 1] = -Z[2 * s + 1] + h * (A[s, 0] * F[1] + A[s, 1] * F[3] + A[s, 2] * F[5])
                    done = True
                    for row in range(6):
                        acc = 0.0
                        for q in range(6):
                            acc += Ni[m, row, q] * R[q]
                        Z[row] += acc
                        if abs(acc) > (tol_th if row % 2 == 0 else tol_w):
                            done = False
                    if done:
                        break
                th += Z[4]
                w += Z[5]
                t += h
            t = t_k
            if not (np.isfinite(th) and np.isfinite(w)) or abs(th) > 1e4 or abs(w) > 1e4:
                diverged = 1.0
                t_fail = (k + 1) * dt
                break
            t1 = (k + 1) * dt
            r1, _, _ = reference_axis(ref_kind, ref_params, t1)
            e = r1 - th
            itae += 0.5 * (t * abs(e_prev) + t1 * abs(e)) * dt
            iae += 0.5 * (abs(e_prev) + abs(e)) * dt
            ise += 0.5 * (e_prev * e_prev + e * e) * dt
            e_prev = e
        out[j, 0] = itae if diverged == 0.0 else np.inf
        out[j, 1] = iae if diverged == 0.0 else np.inf
        out[j, 2] = ise if diverged == 0.0 else np.inf
        out[j, 3] = e_prev
        out[j, 4] = diverged
        out[j, 5] = t_fail


@njit(cache=True, inline="always")
def _law(ctrl: int, kp: float, kd: float, Ic: float, bc: float, gc: float, phase_c: float, r: float, rd: float,
         rdd: float, thm: float, wm: float) -> float:
    """PD or CTP torque from the measured angle and velocity (the CTP with its own model)."""
    if ctrl == 0:
        return kp * (r - thm) + kd * (rd - wm)
    return Ic * (rdd + kd * (rd - wm) + kp * (r - thm)) + gc * np.cos(thm - phase_c) + bc * wm


@njit(cache=True, parallel=True)
def simulate_axis_batch_discrete(ctrl: int, kp: np.ndarray, kd: np.ndarray, plant: np.ndarray, model: np.ndarray,
                                 ref_kind: int, ref_params: np.ndarray, th0: float, dt: float, n_steps: int,
                                 noise: np.ndarray, sensor: np.ndarray, limit: float, bound: float, after: float,
                                 out: np.ndarray) -> None:
    """Discrete control at 1/dt with zero-order hold, as the full simulator's discrete mode on a locked axis.

    The torque is computed from the sensor's sample at t_k, clipped to
    +-``limit`` (the axis's generalized-force limit, inf = none) and held over
    one RK4 step of dt. ``sensor`` = [mode (kernel SENSOR_* code), quantum,
    period (control periods), reported-velocity quantum (0 = exact)]; see
    :func:`sim.kernel.sensors.measure_discrete`. ``noise`` (n_steps + 1) in
    counts, row k = sample k. ``out[j]`` as :func:`simulate_axis_batch`, plus
    ``out[j, 6]``: the peak |commanded| torque (before the clip) at t >= ``after`` (s);
    a candidate whose peak there exceeds ``bound`` (N*m, or N; inf = none) is
    rejected: ``out[j, 4] = REJECTED``, its ITAE kept.

    Long on purpose: the whole integration is one compiled function so that its state stays in registers
    and its hot loop makes no calls (a call to a helper that is not inlined takes and drops a reference on
    every array it is passed); its parts are the inlined helpers it calls.
    """
    I, b, al, be = plant[0], plant[1], plant[2], plant[3]
    Ic, bc, alc, bec = model[0], model[1], model[2], model[3]
    g, phase = np.hypot(al, be), np.arctan2(be, al)
    gc, phase_c = np.hypot(alc, bec), np.arctan2(bec, alc)
    mode, q, period, vq = int(sensor[0]), sensor[1], int(sensor[2]), sensor[3]
    for j in prange(kp.shape[0]):
        p = kp[j]
        d = kd[j]
        th = th0
        w = 0.0
        have = False
        pm_h = 0.0
        vm_h = 0.0
        itae = 0.0
        iae = 0.0
        ise = 0.0
        e_prev = 0.0
        diverged = 0.0
        t_fail = 0.0
        late_peak = 0.0
        for k in range(n_steps + 1):
            t = k * dt
            if mode == 0:
                thm, wm = th, w
            elif have and k % period != 0:
                thm, wm = pm_h, vm_h
            else:
                thm = q * (np.round(th / q) + noise[k])
                if mode == 2:
                    wm = w
                elif vq > 0.0:
                    wm = vq * np.round(w / vq)
                else:
                    wm = (thm - pm_h) / (period * dt) if have else 0.0
                pm_h, vm_h, have = thm, wm, True
            r, rd, rdd = reference_axis(ref_kind, ref_params, t)
            e = r - th
            if k > 0:
                itae += 0.5 * ((t - dt) * abs(e_prev) + t * abs(e)) * dt
                iae += 0.5 * (abs(e_prev) + abs(e)) * dt
                ise += 0.5 * (e_prev * e_prev + e * e) * dt
            e_prev = e
            if k == n_steps:
                break
            tau = _law(ctrl, p, d, Ic, bc, gc, phase_c, r, rd, rdd, thm, wm)
            if t >= after - 1e-12 and abs(tau) > late_peak:
                late_peak = abs(tau)
            tau = min(limit, max(-limit, tau))
            a1 = (tau - b * w - g * np.cos(th - phase)) / I
            th2, w2 = th + 0.5 * dt * w, w + 0.5 * dt * a1
            a2 = (tau - b * w2 - g * np.cos(th2 - phase)) / I
            th3, w3 = th + 0.5 * dt * w2, w + 0.5 * dt * a2
            a3 = (tau - b * w3 - g * np.cos(th3 - phase)) / I
            th4, w4 = th + dt * w3, w + dt * a3
            a4 = (tau - b * w4 - g * np.cos(th4 - phase)) / I
            th += dt / 6.0 * (w + 2.0 * w2 + 2.0 * w3 + w4)
            w += dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            if not (np.isfinite(th) and np.isfinite(w)) or abs(th) > 1e4 or abs(w) > 1e4:
                diverged = 1.0
                t_fail = (k + 1) * dt
                break
        out[j, 0] = itae if diverged == 0.0 else np.inf
        out[j, 1] = iae if diverged == 0.0 else np.inf
        out[j, 2] = ise if diverged == 0.0 else np.inf
        out[j, 3] = e_prev
        out[j, 4] = REJECTED if (diverged == 0.0 and late_peak > bound) else diverged
        out[j, 5] = t_fail
        out[j, 6] = late_peak


@dataclass(frozen=True)
class AxisTuningProblem:
    """Everything that fixes one axis's tuning runs except the gains."""

    model_name: str
    axis: str
    controller: str  # "pd", "ctp" or "custom" (``law``, run by :mod:`sim.law_tuning`)
    reference: ReferenceSpec
    duration: float = 20.0
    rate_hz: float = 1000.0
    noise_counts: int = 0
    seed: int = 0
    model_scale: float = 1.0
    locked: tuple[float, ...] | None = None
    """Configuration (model q layout) the other axes are held at; zeros by default."""
    control: str = "continuous"
    """``continuous`` (controller inside the ODE) or ``discrete`` (zero-order hold at rate_hz)."""
    robot_torque_limits: bool = False
    """Discrete only: saturate at the robot's actuator limits (params file)."""
    reading: str = "difference_quotient"
    """Discrete only: ``ideal`` (exact state) or an encoder reading of :class:`sim.scenario.SensorSpec`
    (quantised to whole counts, plus ``noise_counts`` of error)."""
    command_bound: float = np.inf
    """Discrete with limits only: a candidate is rejected when its commanded torque exceeds this many
    times the axis's limit at t >= ``settled_after`` (inf = no bound)."""
    settled_after: float = 0.0
    """s: start of the window the bound applies to (the end of the first transient)."""
    law: str | None = None
    """``custom``: the law's text (:mod:`sim.custom_law`); discrete control only."""


def evaluate_gains(problem: AxisTuningProblem, kp: np.ndarray, kd: np.ndarray) -> np.ndarray:
    """Rows ``[itae, iae, ise, final_error, diverged, t_fail, late_peak]`` for each candidate: ``diverged``
    1.0, or ``REJECTED`` when the discrete run broke ``problem.command_bound``; ``late_peak`` the peak
    |commanded| torque at t >= ``problem.settled_after`` (N*m or N; discrete runs only, else 0).
    A custom law's candidates are whole-model runs: :func:`sim.law_tuning.evaluate_law_gains`, same rows."""
    if problem.controller == "custom":
        raise ValueError("a custom law's candidates are evaluated by sim.law_tuning.evaluate_law_gains")
    model, _ = model_and_tree(problem.model_name)
    q = np.zeros(model.nq) if problem.locked is None else np.array(problem.locked, dtype=float)
    pl = axis_plant(model, problem.axis, q)
    if problem.model_scale != 1.0:
        scaled, _ = model_and_tree(problem.model_name, None, problem.model_scale)
        ml = axis_plant(scaled, problem.axis, q)
    else:
        ml = pl
    axes = AXES[problem.model_name]
    i = axes.index(problem.axis)
    th0 = float(q[i + 1] if model.has_base else q[i]) if problem.axis != "base_linear" else 0.0
    kind, prm = encode_reference(problem.reference, th0)
    dt = 1.0 / problem.rate_hz
    kinds, prms = np.array([kind]), prm[None, :].copy()
    snap_reference_times(kinds, prms, dt)
    prm = prms[0]
    n_steps = round(problem.duration * problem.rate_hz)
    noise = np.zeros(n_steps + 2)
    if problem.noise_counts > 0:
        noise[1:] = axis_noise(problem, n_steps + 1, i)
        noise[0] = noise[1]
    quantum = float(sensor_quantum(problem.model_name, model.params)[i])
    kp = np.ascontiguousarray(kp, dtype=float)
    kd = np.ascontiguousarray(kd, dtype=float)
    out = np.zeros((kp.shape[0], ROWS))
    readiness.wait_until_ready(readiness.AXIS_BATCH_DISCRETE if problem.control == "discrete"
                               else readiness.AXIS_BATCH_CONTINUOUS)
    if problem.control == "discrete":
        limit = axis_force_limit(problem.model_name, problem.axis, model) if problem.robot_torque_limits else np.inf
        bound = problem.command_bound * limit if problem.robot_torque_limits else np.inf
        simulate_axis_batch_discrete(PD if problem.controller == "pd" else CTP, kp, kd,
                                     np.array([pl.inertia, pl.friction, pl.alpha, pl.beta]),
                                     np.array([ml.inertia, ml.friction, ml.alpha, ml.beta]),
                                     int(kind), prm, th0, dt, n_steps, noise[1:], axis_sensor(problem, model, quantum),
                                     limit, bound, problem.settled_after, out)
        return out
    simulate_axis_batch(PD if problem.controller == "pd" else CTP, kp, kd,
                        np.array([pl.inertia, pl.friction, pl.alpha, pl.beta]),
                        np.array([ml.inertia, ml.friction, ml.alpha, ml.beta]),
                        int(kind), prm, th0, dt, n_steps, noise, quantum,
                        graded_periods(np.array([kind]), prm[None, :], np.zeros((0, 13)), 0.0, dt, n_steps), GRADING, FINE_SUBSTEPS,
                        RADAU_A, RADAU_C, out)
    return out


def axis_force_limit(model_name: str, axis: str, model: DynamicsModel) -> float:
    """Largest generalized force on ``axis`` alone (N*m, N for base_linear) within every actuator's limit."""
    from sim.build import robot_torque_limits

    i = AXES[model_name].index(axis)
    limits = robot_torque_limits(model_name, model.params)
    _, tree = model_and_tree(model_name)
    Binv = np.linalg.inv(tree.input_matrix)
    return float(min(u / abs(Binv[j, i]) for j, u in enumerate(limits.values()) if abs(Binv[j, i]) > 1e-15))


def axis_sensor(problem: AxisTuningProblem, model: DynamicsModel, quantum: float) -> np.ndarray:
    """[kernel sensor mode, quantum, period in control periods, reported-velocity quantum] of one axis."""
    from sim.build import SENSOR_MODES

    if problem.reading == "ideal":
        return np.array([0.0, quantum, 1.0, 0.0])
    p = model.params
    base_axis = problem.axis in ("base_linear", "base_angular")
    period, vq = 1.0, 0.0
    if problem.reading == "sampled" or (problem.reading == "robot" and not base_axis):
        period = max(1.0, round(problem.rate_hz / p.arm.sensor_rate_hz))
    elif problem.reading == "robot":
        period = max(1.0, round(problem.rate_hz / p.base.report_rate_hz))
        res = p.base.velocity_resolution
        vq = res if problem.axis == "base_linear" else 2.0 * res / p.base.track
    return np.array([float(SENSOR_MODES[problem.reading]), quantum, period, vq])


def axis_noise(problem: AxisTuningProblem, rows: int, axis_index: int) -> np.ndarray:
    """The same noise counts the full simulator draws for this axis (seeded blocks)."""
    from sim.simulation import NOISE_BLOCK

    nv = len(AXES[problem.model_name])
    n = problem.noise_counts
    out = np.empty(rows)
    for start in range(0, rows, NOISE_BLOCK):
        block = start // NOISE_BLOCK
        rng = np.random.default_rng([problem.seed, block])
        counts = rng.integers(-n, n + 1, size=(NOISE_BLOCK, nv)).astype(float)
        m = min(NOISE_BLOCK, rows - start)
        out[start : start + m] = counts[:m, axis_index]
    return out

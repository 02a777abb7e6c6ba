"""The simulator's integrators against independent reference solutions.

The references are written out here: the closed loop in plain numpy on the
pinocchio model (``robot.model``), integrated by scipy's Radau/DOP853 at
tight tolerances, piecewise between the reference's discontinuities;
the linear error dynamics of a computed-torque loop with a perfect model
(thesis eq. 2.5) in closed form; the stability of a zero-order-hold loop from
its exact discretisation.
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import pairwise
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from robot.model import DynamicsModel, load_arm, load_mobile_manipulator
from robot.model.axes import ARM_AXES, AXES
from sim.scenario import Scenario
from sim.simulation import run_scenario
from sim.trace import Trace

PD_THESIS = {"waist": (6630.0, 5740.0), "shoulder": (18000.0, 800.0), "elbow": (51400.0, 1040.0)}
CTP_THESIS = {"waist": (331500.0, 28700.0), "shoulder": (90000.0, 514000.0), "elbow": (8000.0, 5200.0)}
STEP_TARGETS = {"waist": 0.5, "shoulder": 1.0, "elbow": -0.5}
T0 = 0.2
RADAU = {"method": "Radau", "rtol": 1e-10, "atol": 1e-12}

Rhs = Callable[[float, np.ndarray], np.ndarray]


def _gains(gains: dict[str, tuple[float, float]]) -> dict[str, dict[str, float]]:
    return {a: {"kp": kp, "kd": kd} for a, (kp, kd) in gains.items()}


def _pin_q(model: DynamicsModel, y: np.ndarray) -> np.ndarray:
    """Pinocchio-layout q = [x, y, phi, th...] from the simulator's state [p, v, x, y]."""
    nv = model.nv
    if not model.has_base:
        return y[:nv]
    return np.concatenate((y[2 * nv : 2 * nv + 2], y[1:nv]))


def _plant_rate(model: DynamicsModel, y: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """dy/dt of the plant [p, v, (x, y)] under generalized forces tau."""
    nv = model.nv
    p, v = y[:nv], y[nv : 2 * nv]
    vdot = model.forward_dynamics(_pin_q(model, y), v, np.zeros(len(model.actuator_names)), f_ext=tau)
    parts = [v, vdot]
    if model.has_base:
        parts.append(np.array([v[0] * np.cos(p[1]), v[0] * np.sin(p[1])]))
    return np.concatenate(parts)


def _closed_loop(model: DynamicsModel, kind: str, kp: np.ndarray, kd: np.ndarray,
                 reference: Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]) -> Rhs:
    """PD: tau = Kp e + Kd de. CTP: tau = M(q) (qdd_d + Kd de + Kp e) + C v + G + F v."""
    nv = model.nv

    def rate(t: float, y: np.ndarray) -> np.ndarray:
        q, v = _pin_q(model, y), y[nv : 2 * nv]
        r, rd, rdd = reference(t)
        e, de = r - y[:nv], rd - v
        if kind == "pd":
            tau = kp * e + kd * de
        else:
            tau = model.mass_matrix(q) @ (rdd + kd * de + kp * e) + model.bias(q, v) + model.friction(v)
        return _plant_rate(model, y, tau)

    return rate


def _step_reference(y0: np.ndarray, y1: np.ndarray, t0: float) -> Callable[[float], tuple[np.ndarray, ...]]:
    zero = np.zeros_like(y0)
    return lambda t: (y1 if t >= t0 else y0, zero, zero)


def _exponential_reference(y0: np.ndarray, y1: np.ndarray, t0: float, tau: float) -> Callable[[float], tuple[np.ndarray, ...]]:
    zero = np.zeros_like(y0)

    def ref(t: float) -> tuple[np.ndarray, ...]:
        if t < t0:
            return y0, zero, zero
        e = np.exp(-(t - t0) / tau)
        d = y1 - y0
        return y1 - d * e, d / tau * e, -d / tau**2 * e

    return ref


def _integrate_piecewise(rate: Rhs, y0: np.ndarray, t: np.ndarray, breaks: list[float], **options: Any) -> np.ndarray:
    """Solution at the times ``t``, restarting the solver at each break (a jump of the right-hand side).

    On each piece [a, b) the right-hand side is its left limit at b, so a
    solver's last stage at b does not see the jump.
    """
    edges = [float(t[0]), *[b for b in breaks if t[0] < b < t[-1]], float(t[-1])]
    out = np.empty((t.size, y0.size))
    y = y0.copy()
    for a, b in pairwise(edges):
        mask = (t >= a) & (t < b)
        left = float(np.nextafter(b, -np.inf))

        def piece(s: float, z: np.ndarray, left: float = left) -> np.ndarray:
            return rate(min(s, left), z)

        sol = solve_ivp(piece, (a, b), y, t_eval=np.append(t[mask], b), **options)
        assert sol.status == 0, sol.message
        out[mask] = sol.y[:, :-1].T
        y = sol.y[:, -1]
    out[-1] = y
    return out


def _state(tr: Trace) -> np.ndarray:
    parts = [tr.position, tr.velocity]
    if "base_linear" in tr.axes:
        parts.append(tr.base_xy)
    return np.hstack(parts)


ACCURACY = 1e-6
"""Required agreement with the reference, relative to each signal's peak (at least 1 rad or 1 rad/s)."""


def _assert_matches(got: np.ndarray, want: np.ndarray, what: str) -> None:
    """Positions and velocities within ACCURACY of each signal's peak."""
    n = want.shape[1] // 2
    report, ok = [], True
    for cols, name in ((slice(0, n), "position"), (slice(n, 2 * n), "velocity")):
        peak = max(1.0, float(np.max(np.abs(want[:, cols]))))
        diff = np.max(np.abs(got[:, cols] - want[:, cols]), axis=1)
        worst = int(np.argmax(diff))
        ok &= bool(diff[worst] <= ACCURACY * peak)
        report.append(f"{name} {diff[worst]:.3e} at sample {worst} (peak {peak:.3g})")
    assert ok, f"{what}: max error against the reference: " + "; ".join(report)


def _time_grid(tr: Trace) -> np.ndarray:
    timing = tr.scenario.timing
    t = np.arange(timing.n_steps + 1) * timing.dt
    assert tr.status == "finished"
    np.testing.assert_allclose(tr.t, t, rtol=0.0, atol=1e-12)
    return t


# ----- (a) continuous mode against a tight reference -------------------------

INTEGRATORS = [pytest.param({}, id="default"), pytest.param({"integrator": "ros2"}, id="ros2")]


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize(("kind", "gains"), [("pd", PD_THESIS), ("ctp_wholebody", CTP_THESIS)], ids=["pd_thesis", "ctp_thesis"])
def test_continuous_mode_matches_radau_reference_with_stiff_thesis_gains(
        kind: str, gains: dict[str, tuple[float, float]], integrator: dict[str, str]) -> None:
    """Steps on all three joints at 0.2 s, arm starting stretched out horizontally.

    The run, with the timing defaults, must agree with the reference to 1e-6
    of each signal's peak over the whole run, the fast transients after the
    steps included (velocities reach ~24 rad/s within a fraction of a
    millisecond). With the CTP the error also follows
    eq. 2.5 in closed form (all three loops overdamped; the shoulder's slow
    pole of -0.175 1/s leaves most of its step unsettled at 2 s).
    """
    scenario = Scenario.model_validate({
        "model": "arm",
        "controller": {"kind": kind, "gains": _gains(gains)},
        "reference": {a: {"kind": "step", "target": STEP_TARGETS[a], "t0": T0} for a in ARM_AXES},
        "timing": {"duration": 2.0, "control": "continuous", "rate_hz": 1000.0, **integrator},
    })
    tr = run_scenario(scenario)
    t = _time_grid(tr)
    model = load_arm()
    kp = np.array([gains[a][0] for a in ARM_AXES])
    kd = np.array([gains[a][1] for a in ARM_AXES])
    ref = _step_reference(np.zeros(3), np.array([STEP_TARGETS[a] for a in ARM_AXES]), T0)
    want = _integrate_piecewise(_closed_loop(model, "pd" if kind == "pd" else "ctp", kp, kd, ref), np.zeros(6), t, [T0], **RADAU)
    _assert_matches(_state(tr), want, kind)
    if kind == "ctp_wholebody":
        after = t >= T0
        for i, a in enumerate(ARM_AXES):
            e, _ = _second_order_error(STEP_TARGETS[a], 0.0, *gains[a], t[after] - T0)
            err = float(np.max(np.abs(tr.error[after, i] - e)))
            assert err <= 1e-6, f"CTP {a}: e(t) off the closed form of eq. 2.5 by {err:.3e}"


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_continuous_ctp_exponential_reference_is_accurate_with_few_steps(integrator: dict[str, str]) -> None:
    """The thesis's CTP reference (exponential, tau = 0.1 s) through the stiffest loop (shoulder, pole -5.1e5 1/s).

    The arm starts on the reference (position and velocity), so there is no
    fast transient to resolve. Accuracy against Radau and eq. 2.5, and cost: an L-stable second-order method on a
    reference whose time scale is 0.1 s needs h ~ tau * rtol^(1/3) ~ 5e-4 s
    for rtol = 1e-7, i.e. about 20 steps in 10 ms (10 at least, since outputs
    come every 1 ms); 1000 steps is a generous budget for any integrator.
    """
    duration = 0.01
    gains = {"shoulder": CTP_THESIS["shoulder"]}
    scenario = Scenario.model_validate({
        "model": "arm",
        "controller": {"kind": "ctp_wholebody", "gains": _gains(gains)},
        "reference": {"shoulder": {"kind": "exponential", "target": 1.0, "t0": 0.0, "tau": 0.1}},
        "initial": {"velocities": {"shoulder": 10.0}},
        "timing": {"duration": duration, "control": "continuous", "rate_hz": 1000.0, **integrator},
    })
    tr = run_scenario(scenario)
    t = _time_grid(tr)
    kp = np.array([0.0, gains["shoulder"][0], 0.0])
    kd = np.array([0.0, gains["shoulder"][1], 0.0])
    ref = _exponential_reference(np.zeros(3), np.array([0.0, 1.0, 0.0]), 0.0, 0.1)
    y0 = np.array([0.0, 0.0, 0.0, 0.0, 10.0, 0.0])
    want = _integrate_piecewise(_closed_loop(load_arm(), "ctp", kp, kd, ref), y0, t, [], **RADAU)
    _assert_matches(_state(tr), want, "ctp exponential")
    exact = 1.0 - np.exp(-t / 0.1)
    assert float(np.max(np.abs(tr.position[:, 1] - exact))) <= 1e-6, "starting on the reference, e stays 0 (eq. 2.5)"
    steps = sum(int(tr.info.get(k, 0)) for k in ("accepted_steps", "rejected_steps", "steps"))
    assert steps > 0, tr.info
    # ROS2 keeps a second-order error in the stiff components under time-varying forcing (order
    # reduction of Rosenbrock methods), so its adaptive steps stay near 7 us here (~1400 steps);
    # fixed-step Radau IIA needs one step per output period plus the graded start
    budget = 2000 if integrator.get("integrator") == "ros2" else 1000
    assert steps <= budget, f"{steps} integrator steps for {duration} s of a smooth reference"


# ----- (b) CTP with a perfect model: e'' + kd e' + kp e = 0 exactly ---------

def _second_order_error(e0: float, de0: float, kp: float, kd: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form e(t), e'(t) of e'' + kd e' + kp e = 0."""
    sigma = kd / 2.0
    if kd * kd > 4.0 * kp * (1.0 + 1e-12):
        root = np.sqrt(sigma * sigma - kp)
        fast = -(sigma + root)
        slow = kp / fast
        b = (de0 - slow * e0) / (fast - slow)
        a = e0 - b
        return a * np.exp(slow * t) + b * np.exp(fast * t), a * slow * np.exp(slow * t) + b * fast * np.exp(fast * t)
    if abs(kd * kd - 4.0 * kp) <= 1e-12 * kp:
        c = de0 + sigma * e0
        ex = np.exp(-sigma * t)
        return (e0 + c * t) * ex, (c - sigma * (e0 + c * t)) * ex
    assert kd * kd < 4.0 * kp
    wd = np.sqrt(kp - sigma * sigma)
    b = (de0 + sigma * e0) / wd
    ex = np.exp(-sigma * t)
    cs, sn = np.cos(wd * t), np.sin(wd * t)
    e = ex * (e0 * cs + b * sn)
    de = ex * ((b * wd - sigma * e0) * cs - (e0 * wd + sigma * b) * sn)
    return e, de


GAINS_EQ25 = {"base_linear": (64.0, 16.0), "base_angular": (49.0, 4.2), "waist": (100.0, 20.0),
              "shoulder": (100.0, 4.0), "elbow": (64.0, 4.8)}
"""Critically damped (kd^2 = 4 kp): base_linear, waist; underdamped (zeta 0.2-0.3): the others."""
START = {"base_linear": (0.0, 0.3), "base_angular": (0.3, -0.4), "waist": (0.2, 0.5),
         "shoulder": (-0.3, -1.0), "elbow": (0.5, 0.8)}
HELD = {"base_linear": 0.5, "base_angular": -0.2, "waist": 0.6, "shoulder": 0.4, "elbow": -0.2}


def _eq25_scenario(model_name: str, model_scale: float = 1.0, duration: float = 1.5) -> Scenario:
    axes = AXES[model_name]
    return Scenario.model_validate({
        "model": model_name,
        "controller": {"kind": "ctp_wholebody", "gains": _gains({a: GAINS_EQ25[a] for a in axes}), "model_scale": model_scale},
        "reference": {a: {"kind": "hold", "start": HELD[a]} for a in axes},
        "initial": {"positions": {a: START[a][0] for a in axes}, "velocities": {a: START[a][1] for a in axes}},
        "timing": {"duration": duration, "control": "continuous", "rate_hz": 1000.0},
    })


@pytest.mark.parametrize("model_name", ["arm", "mobile_manipulator"])
def test_ctp_perfect_model_gives_linear_error_dynamics(model_name: str) -> None:
    """Thesis eq. 2.5: held reference, initial error and error rate on every axis."""
    axes = AXES[model_name]
    zeta = [GAINS_EQ25[a][1] / (2.0 * np.sqrt(GAINS_EQ25[a][0])) for a in axes]
    assert any(abs(z - 1.0) < 1e-12 for z in zeta) and any(z < 0.5 for z in zeta)
    tr = run_scenario(_eq25_scenario(model_name))
    t = _time_grid(tr)
    for i, a in enumerate(axes):
        kp, kd = GAINS_EQ25[a]
        e, de = _second_order_error(HELD[a] - START[a][0], -START[a][1], kp, kd, t)
        err_e = float(np.max(np.abs(tr.error[:, i] - e)))
        err_de = float(np.max(np.abs(-tr.velocity[:, i] - de)))
        assert err_e <= 1e-6, f"{model_name} {a}: e(t) off the closed form by {err_e:.3e}"
        assert err_de <= 1e-5, f"{model_name} {a}: e'(t) off the closed form by {err_de:.3e}"


def test_imperfect_model_breaks_the_linear_error_dynamics() -> None:
    """A CTP model with masses 20 % off does not give eq. 2.5 (the check above can fail)."""
    tr = run_scenario(_eq25_scenario("arm", model_scale=1.2, duration=0.5))
    t = _time_grid(tr)
    e, _ = _second_order_error(HELD["shoulder"] - START["shoulder"][0], -START["shoulder"][1], *GAINS_EQ25["shoulder"], t)
    assert float(np.max(np.abs(tr.error[:, 1] - e))) > 1e-3


# ----- (c) discrete mode: RK4 between samples --------------------------------

def _reintegrate_held_forces(model: DynamicsModel, tr: Trace) -> np.ndarray:
    """States at the samples from the plant alone under the trace's forces, each held over its period."""
    t = _time_grid(tr)
    force = tr.generalized_force
    y = _state(tr)[0].copy()
    out = np.empty((t.size, y.size))
    out[0] = y
    for k in range(t.size - 1):
        sol = solve_ivp(lambda _t, z, f=force[k]: _plant_rate(model, z, f), (t[k], t[k + 1]), y,
                        method="DOP853", rtol=1e-12, atol=1e-12)
        y = sol.y[:, -1]
        out[k + 1] = y
    return out


def test_discrete_plant_integration_matches_tight_reference() -> None:
    """Re-integrate the plant under the recorded held forces (DOP853, rtol 1e-12) from the same start.

    Whole robot, PD on every axis, min-jerk moves, the arm swinging under
    gravity (up to ~4 rad/s). The plant's fastest mode is ~1e2 1/s, so one
    RK4 step of 1 ms errs by ~(h lambda)^5 / 120 ~ 1e-7 relative: the global
    error must stay below 1e-6. RK4's global error scales as h^4, so four
    substeps per period must cut it by at least 100 (ideally 256).
    """
    pd = {"base_linear": (200.0, 60.0), "base_angular": (40.0, 8.0), "waist": (60.0, 5.0),
          "shoulder": (150.0, 8.0), "elbow": (80.0, 4.0)}
    targets = {"base_linear": 0.3, "base_angular": 0.8, "waist": 1.0, "shoulder": 0.6, "elbow": -0.7}
    model = load_mobile_manipulator()
    errors = {}
    for substeps in (1, 4):
        scenario = Scenario.model_validate({
            "model": "mobile_manipulator",
            "controller": {"kind": "pd", "gains": _gains(pd)},
            "reference": {a: {"kind": "min_jerk", "target": targets[a], "t0": 0.1, "duration": 0.5} for a in pd},
            "initial": {"velocities": {"base_angular": 0.2}, "x": 0.4, "y": -0.1},
            "timing": {"duration": 1.0, "control": "discrete", "rate_hz": 1000.0, "substeps": substeps},
        })
        tr = run_scenario(scenario)
        want = _reintegrate_held_forces(model, tr)
        assert float(np.max(np.abs(want - want[0]))) > 0.5, "the run should move"
        errors[substeps] = float(np.max(np.abs(_state(tr) - want)))
    assert errors[1] <= 1e-6, f"RK4 at 1 ms differs from the reference by {errors[1]:.3e}"
    assert errors[4] <= errors[1] / 100.0, f"no fourth-order convergence: {errors}"


# ----- (d) the thesis's CTP gains cannot be held by a 1 kHz ZOH loop ---------

def _zoh_spectral_radius(kp: float, kd: float, dt: float) -> float:
    """Spectral radius of the exact ZOH discretisation of e'' = -kp e - kd e' (perfect-model CTP)."""
    phi = np.array([[1.0, dt], [0.0, 1.0]])
    gamma = np.array([[dt * dt / 2.0], [dt]])
    k = np.array([[kp, kd]])
    return float(np.max(np.abs(np.linalg.eigvals(phi - gamma @ k))))


def test_discrete_ctp_with_thesis_gains_diverges_and_reports_it() -> None:
    dt = 1e-3
    radii = {a: _zoh_spectral_radius(*CTP_THESIS[a], dt) for a in ARM_AXES}
    assert radii["shoulder"] > 100.0 and radii["waist"] > 10.0 and radii["elbow"] > 1.0, radii
    scenario = Scenario.model_validate({
        "model": "arm",
        "controller": {"kind": "ctp_wholebody", "gains": _gains(CTP_THESIS)},
        "reference": {a: {"kind": "exponential", "target": STEP_TARGETS[a], "t0": T0, "tau": 0.1} for a in ARM_AXES},
        "timing": {"duration": 2.0, "control": "discrete", "rate_hz": 1.0 / dt},
    })
    tr = run_scenario(scenario)
    assert tr.status == "diverged"
    assert tr.t_fail is not None and np.isfinite(tr.t_fail)
    assert 0.0 < tr.t_fail <= T0 + 10 * dt, "errors grow ~500-fold per period once the reference moves"
    assert tr.t.size < scenario.timing.n_steps + 1
    assert tr.t[-1] <= tr.t_fail + 1e-12
    assert np.all(np.isfinite(tr.position)) and np.all(np.isfinite(tr.velocity))


def test_discrete_ctp_with_gains_inside_the_zoh_stability_region_tracks() -> None:
    dt = 1e-3
    gains = {"waist": (2000.0, 100.0), "shoulder": (2000.0, 100.0), "elbow": (2000.0, 100.0)}
    assert all(_zoh_spectral_radius(*g, dt) < 1.0 for g in gains.values())
    scenario = Scenario.model_validate({
        "model": "arm",
        "controller": {"kind": "ctp_wholebody", "gains": _gains(gains)},
        "reference": {a: {"kind": "exponential", "target": STEP_TARGETS[a], "t0": T0, "tau": 0.1} for a in ARM_AXES},
        "timing": {"duration": 2.0, "control": "discrete", "rate_hz": 1.0 / dt},
    })
    tr = run_scenario(scenario)
    assert tr.status == "finished" and tr.t_fail is None
    assert float(np.max(np.abs(tr.error[-1]))) < 1e-3

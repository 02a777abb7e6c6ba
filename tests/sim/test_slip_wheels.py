"""Slip base with wheel spin (``base.slip_longitudinal``): kernel vs pinocchio, closed forms, ICRs, energy.

Independent numbers: the pinocchio reference (robot/model/slip_wheels.py) for
the compiled plant; closed forms typed here from the parameter file for the
straight run (first-order speed with the wheels' equivalent mass, the steady
slip ``v_eps atanh(tau / (R mu N_side))``), the wheels spinning up above the
grip limit (traction ``mu N``, spin acceleration ``(tau - R mu N_side)/J``),
the turn-in-place breakaway of the friction circle
``mu m g R / sqrt((L/a)^2 + 4)`` with its terminal rate and the tread ICRs'
expansion factor (Mandow et al. 2007); the steady-turn balances solved here
with scipy (Kozlowski and Pazderski 2004); the rolling slip model as a second
implementation for straight driving; the energy balance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.optimize import fsolve

from robot.model import wheel_slip_model
from robot.params import load_params
from sim.build import RK4_STEP_BOUND, initial_state, plant_model_and_tree, plant_spectral_radius, plant_substeps
from sim.kernel.dynamics import workspace
from sim.kernel.slip import slip_rate
from sim.scenario import Scenario
from sim.simulation import Simulation

HANG = {"waist": 0.0, "shoulder": -math.pi / 2.0, "elbow": 0.0}
SPIN = {"base.slip_longitudinal": True}


def _scenario(model: str = "mobile_manipulator", torques: dict[str, float] | None = None, duration: float = 4.0,
              positions: dict[str, float] | None = None, velocities: dict[str, float] | None = None,
              params: dict[str, object] | None = None, substeps: int = 1) -> Scenario:
    return Scenario.model_validate({
        "model": model, "base_model": "slip", "params": {**SPIN, **(params or {})},
        "initial": {"positions": positions if positions is not None else (HANG if model != "base" else {}),
                    "velocities": velocities or {}},
        "controller": {"kind": "none", "open_loop_torques": torques or {}},
        "timing": {"duration": duration, "control": "discrete", "rate_hz": 1000.0, "substeps": substeps},
    })


def _split(y: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kernel state [p, v, x, y, v_lat, w_r, w_l] -> (q, v = [v, omega, arm..., v_lat], w)."""
    q = np.concatenate(([y[2 * n], y[2 * n + 1], y[1]], y[2:n]))
    v = np.concatenate((y[n : 2 * n], [y[2 * n + 2]]))
    return q, v, y[2 * n + 3 : 2 * n + 5]


def _run(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    sim = Simulation(sc)
    out = sim.advance(sc.timing.n_steps)
    assert sim.status == "running"
    return out["t"], out["y"]


def _robot_mass(p: object) -> float:
    return p.base.mass + p.arm.m1 + p.arm.m2 + p.arm.m3  # type: ignore[attr-defined]


@pytest.mark.parametrize("model", ["base", "mobile_manipulator"])
def test_compiled_plant_matches_pinocchio(model: str) -> None:
    rng = np.random.default_rng(5)
    sc = _scenario(model)
    rigid, tree = plant_model_and_tree(sc)
    q0 = np.concatenate(([0.0, 0.0, 0.0], [HANG[a] for a in HANG])) if model != "base" else None
    ref = wheel_slip_model(rigid, q0)
    n = rigid.nv
    ws = workspace(tree.nb, tree.nv)
    B = rigid.input_matrix()
    for _ in range(20):
        y = rng.normal(size=2 * n + 5)
        y[n : n + 2] *= 0.05  # slips across the friction law's transition, not only saturated
        y[2 * n + 2] *= 0.02
        y[2 * n + 3 :] = (y[n] + np.array([1.0, -1.0]) * 0.19 * y[n + 1]) / 0.111 + 0.1 * rng.normal(size=2)
        u = rng.normal(size=n) * 5.0
        dy = np.empty_like(y)
        assert slip_rate(tree.packed, ws, y, B @ u, dy)
        q, v, w = _split(y, n)
        vdot, wdot = ref.forward_dynamics(q, v, w, u)
        np.testing.assert_allclose(dy[n : 2 * n], vdot[:-1], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(dy[2 * n + 2], vdot[-1], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(dy[2 * n + 3 :], wdot, rtol=1e-9, atol=1e-9)


def test_straight_driving_with_small_torque_rolls() -> None:
    """Base alone, 0.5 N*m a side: m_eff v_dot + Cv v = 2 tau / R with m_eff = m + 2 J / R^2, and each side
    slips by the law's v_eps atanh(tau / (R mu N_side)) once steady; the rolling slip model, driven by the
    same traction (2 tau in the thesis's B) with the wheels' equivalent mass, runs beside it."""
    p = load_params()
    b = p.base
    tau, R, J = 0.5, b.wheel_radius_right, b.wheel_inertia
    t, y = _run(_scenario("base", {"tau_r": tau, "tau_l": tau}, duration=15.0))
    n = 2
    m_eff = b.mass + 2.0 * J / R**2
    v_inf = 2.0 * tau / (R * b.linear_friction)
    v_exact = v_inf * (1.0 - np.exp(-b.linear_friction * t / m_eff))
    slip = y[:, n] - R * y[:, 2 * n + 3]  # v - R w (m/s)
    bound = 2.0 * J * np.max(np.abs(slip)) / (R**2 * m_eff)  # the slip's share of the wheels' momentum
    assert 0.0 < np.max(np.abs(y[:, n] - v_exact)) <= bound
    assert np.max(np.abs(y[:, 2 * n + 2])) == 0.0 and np.array_equal(y[:, 2 * n + 3], y[:, 2 * n + 4])
    steady = b.slip_speed * math.atanh(tau / (R * b.tyre_friction * b.mass * p.gravity / 2.0))
    assert R * y[-1, 2 * n + 3] - y[-1, n] == pytest.approx(steady, rel=1e-4)
    rolling = Scenario.model_validate({
        "model": "base", "base_model": "slip", "params": {"base.mass": m_eff},
        "controller": {"kind": "none", "open_loop_torques": {"tau_r": 2 * tau, "tau_l": 2 * tau}},
        "timing": {"duration": 15.0, "control": "discrete", "rate_hz": 1000.0}})
    _, yr = _run(rolling)
    assert np.max(np.abs(y[:, n] - yr[:, n])) <= bound
    assert np.max(np.abs(y[:, 0] - yr[:, 0])) <= bound * 15.0


def test_mobile_manipulator_drives_straight_like_the_rolling_model() -> None:
    """The whole robot, arm hanging free: the same comparison, with the arm swinging as the base accelerates."""
    p = load_params()
    b = p.base
    tau, R, J = 0.5, b.wheel_radius_right, b.wheel_inertia
    _, y = _run(_scenario(torques={"tau_r": tau, "tau_l": tau}, duration=6.0))
    rolling = Scenario.model_validate({
        "model": "mobile_manipulator", "base_model": "slip", "params": {"base.mass": b.mass + 2.0 * J / R**2},
        "initial": {"positions": HANG},
        "controller": {"kind": "none", "open_loop_torques": {"tau_r": 2 * tau, "tau_l": 2 * tau}},
        "timing": {"duration": 6.0, "control": "discrete", "rate_hz": 1000.0}})
    _, yr = _run(rolling)
    n = 5
    slip = y[:, n] - R * y[:, 2 * n + 3]
    bound = 2.0 * J * np.max(np.abs(slip)) / (R**2 * _robot_mass(p))
    assert np.max(np.abs(y[:, n] - yr[:, n])) <= bound
    assert np.max(np.abs(y[:, n + 3] - yr[:, n + 3])) > 1e-3  # the arm does swing (shoulder rate)
    np.testing.assert_allclose(y[:, :n], yr[:, :n], rtol=0, atol=6.0 * bound)


def test_above_the_grip_limit_the_wheels_spin_up() -> None:
    """Base alone, 6 N*m a side > R mu N_side = 3.27 N*m: traction saturates at mu m g, so
    m v_dot + Cv v = mu m g, and each side's wheels accelerate at (tau - R mu N_side) / J."""
    p = load_params()
    b = p.base
    tau, R, J = 6.0, b.wheel_radius_right, b.wheel_inertia
    grip = R * b.tyre_friction * b.mass * p.gravity / 2.0
    assert tau > grip
    t, y = _run(_scenario("base", {"tau_r": tau, "tau_l": tau}, duration=3.0))
    n = 2
    v_exact = b.tyre_friction * p.gravity * b.mass / b.linear_friction * (1.0 - np.exp(-b.linear_friction * t / b.mass))
    late = t >= 0.5
    np.testing.assert_allclose(y[late, n], v_exact[late], rtol=2e-3)
    spin = np.polyfit(t[late], y[late, 2 * n + 3], 1)[0]
    assert spin == pytest.approx((tau - grip) / J, rel=1e-4)
    rigid, _ = plant_model_and_tree(_scenario("base"))
    ref = wheel_slip_model(rigid)
    _, v, w = _split(y[-1], n)
    np.testing.assert_allclose(ref.side_pull(v, w), [grip / R, grip / R], rtol=1e-9)
    # just below the limit the wheels keep rolling: steady slip of the law, no spin-up
    tau = 0.9 * grip
    t, y = _run(_scenario("base", {"tau_r": tau, "tau_l": tau}, duration=15.0))
    steady = b.slip_speed * math.atanh(0.9)
    assert R * y[-1, 2 * n + 3] - y[-1, n] == pytest.approx(steady, rel=2e-3)


def test_energy_is_only_dissipated() -> None:
    """Arm released from horizontal while the base turns: dE = motor work - viscous losses + contact work,
    the contacts' power never positive."""
    sc = _scenario(torques={"tau_r": 4.0, "tau_l": -1.0}, duration=3.0, positions={"shoulder": 0.0})
    sim = Simulation(sc)
    out = sim.advance(3000)
    rigid = sim.model
    ref = wheel_slip_model(rigid, np.zeros(6))
    n = rigid.nv
    E, p_in, p_loss, p_tyre = [], [], [], []
    for y, u in zip(out["y"], out["u"], strict=True):
        q, v, w = _split(y, n)
        E.append(ref.energy(q, v, w))
        p_in.append(float(u[:2] @ w + u[2:] @ v[2:-1]))  # motors on the wheels, the arm's joints
        p_loss.append(float(ref.body.viscous(v) @ v))
        p_tyre.append(ref.contact_power(v, w))
    t = out["t"]
    E, p_in, p_loss, p_tyre = map(np.asarray, (E, p_in, p_loss, p_tyre))
    assert np.all(p_tyre <= 0.0) and np.min(p_tyre) < -1.0
    work = np.trapezoid(p_in + p_tyre - p_loss, t)
    assert E[-1] - E[0] == pytest.approx(work, abs=1e-3 * np.trapezoid(np.abs(p_in), t))
    assert np.trapezoid(p_in, t) >= E[-1] - E[0] + np.trapezoid(p_loss, t)  # motor work >= dE + viscous losses


def test_with_zero_torque_the_kinetic_energy_decays_monotonically() -> None:
    sc = _scenario("base", duration=3.0, velocities={"base_linear": 1.0, "base_angular": 2.0})
    _, y = _run(sc)
    rigid, _ = plant_model_and_tree(sc)
    ref = wheel_slip_model(rigid)
    ke = np.array([ref.kinetic_energy(*_split(row, 2)) for row in y])
    assert np.all(np.diff(ke) <= 1e-12 * ke[0])
    assert ke[-1] < 0.05 * ke[0]


def _turn(tau: float, duration: float = 6.0) -> np.ndarray:
    return _run(_scenario(torques={"tau_r": tau, "tau_l": -tau}, duration=duration))[1]


def test_turn_in_place_starts_at_the_friction_circle_torque() -> None:
    """tau* = mu m g R / sqrt((L/a)^2 + 4) (equal loads, arm hanging on the axis); below it only creep
    (|omega| <= v_eps atanh(tau/tau*) / a), above it the terminal rate where
    L tau / R = 4 a sqrt((mu N)^2 - (tau / 2R)^2) + Cw omega."""
    p = load_params()
    b = p.base
    m = _robot_mass(p)
    R, L, a = b.wheel_radius_right, b.track, b.wheelbase / 2.0
    tau_star = b.tyre_friction * m * p.gravity * R / math.sqrt((L / a) ** 2 + 4.0)
    rigid, _ = plant_model_and_tree(_scenario())
    ref = wheel_slip_model(rigid, np.concatenate(([0.0, 0.0, 0.0], [HANG[k] for k in HANG])))
    assert ref.turn_in_place_torque() == pytest.approx(tau_star, rel=1e-12)
    assert tau_star < b.tyre_friction * m * p.gravity * a * R / L  # the rolling model's: traction takes grip
    N = m * p.gravity / 4.0
    for ratio in (0.9, 1.1, 1.3):  # (faster than ~5 rad/s the hanging arm would swing out)
        tau = ratio * tau_star
        y = _turn(tau)
        wz = y[:, 6]
        if ratio < 1.0:
            assert np.max(np.abs(wz)) <= b.slip_speed * math.atanh(ratio) / a * (1 + 1e-3)
        else:
            w_inf = (L * tau / R - 4.0 * a * math.sqrt((b.tyre_friction * N) ** 2 - (tau / (2 * R)) ** 2)) \
                / b.angular_friction
            assert wz[-1] == pytest.approx(w_inf, rel=2e-3)
        assert np.max(np.hypot(y[:, 10], y[:, 11])) < 1e-9  # turns about its centre


def test_turn_in_place_tread_icrs_expand_as_the_law_predicts() -> None:
    """Mandow et al.'s kinematics: tread ICRs at y = (vx - R w_side)/omega, vehicle ICR at -v_lat/omega.
    Turning in place at 1.3 tau* every contact slides at the circle's limit with tau/2R along, so the treads'
    ICRs sit outside the tracks by a k, k = F_x / sqrt((mu N)^2 - F_x^2): expansion chi = 1 + a k / (L/2)."""
    p = load_params()
    b = p.base
    m = _robot_mass(p)
    R, c, a = b.wheel_radius_right, b.track / 2.0, b.wheelbase / 2.0
    tau = 1.3 * b.tyre_friction * m * p.gravity * R / math.sqrt((b.track / a) ** 2 + 4.0)
    y = _turn(tau)[-1]
    vx, wz, vy, w_r, w_l = y[5], y[6], y[12], y[13], y[14]
    y_left, y_right = (vx - R * w_l) / wz, (vx - R * w_r) / wz
    fx = tau / (2.0 * R)
    k = fx / math.sqrt((b.tyre_friction * m * p.gravity / 4.0) ** 2 - fx**2)
    assert (y_left - y_right) / b.track == pytest.approx(1.0 + a * k / c, rel=1e-3)
    assert y_left == pytest.approx(-y_right, rel=1e-9) and abs(vy / wz) < 1e-9


def test_steady_turn_icrs_agree_with_the_force_balance() -> None:
    """Base alone, tau_r = 2, tau_l = -0.5 N*m: the steady (vx, v_lat, omega, w_r, w_l) against the chassis and
    wheel balances solved here. Kozlowski and Pazderski: the vehicle ICR moves ahead of the centre, inside the
    wheelbase; Mandow et al.: the tread ICRs lie outside the wheel tracks (expansion factor > 1)."""
    p = load_params()
    b = p.base
    tau_r, tau_l = 2.0, -0.5
    y = _run(_scenario("base", {"tau_r": tau_r, "tau_l": tau_l}, duration=25.0))[1][-1]
    sim_state = np.array([y[2], y[3], y[6], y[7], y[8]])
    a, c, R = b.wheelbase / 2.0, b.track / 2.0, b.wheel_radius_right
    xs, ys = np.array([a, a, -a, -a]), np.array([c, -c, c, -c])
    right = ys < 0
    N = np.full(4, b.mass * p.gravity / 4.0)

    def balance(z: np.ndarray) -> np.ndarray:
        u, w, s, wr, wl = z
        sx = u - w * ys - R * np.where(right, wr, wl)
        sy = s + w * xs
        speed = np.hypot(sx, sy)
        g = b.tyre_friction * N * np.tanh(speed / b.slip_speed) / speed
        fx, fy = -g * sx, -g * sy
        return np.array([np.sum(fx) - b.linear_friction * u + b.mass * w * s,
                         np.sum(fy) - b.mass * u * w,
                         np.sum(xs * fy - ys * fx) - b.angular_friction * w,
                         tau_r - R * np.sum(fx[right]),
                         tau_l - R * np.sum(fx[~right])])
    solved = fsolve(balance, sim_state, xtol=1e-13)
    assert np.max(np.abs(balance(solved))) < 1e-9
    np.testing.assert_allclose(sim_state, solved, rtol=1e-5, atol=1e-8)
    vx, wz, vy, w_r, w_l = sim_state
    x_icr, y_icr = -vy / wz, vx / wz
    assert 0.0 < x_icr < a and y_icr > 0.0
    y_left, y_right = (vx - R * w_l) / wz, (vx - R * w_r) / wz
    assert y_left > c and y_right < -c
    assert (y_left - y_right) / b.track > 1.0


def test_stiffness_sets_the_rk4_substeps() -> None:
    """Base alone the fastest mode is the wheel slip, (mu / v_eps)(g + R^2 N_side / J); the discrete loop takes
    enough sub-steps to keep h |lambda| <= RK4_STEP_BOUND, inside RK4's stability interval (2.785)."""
    p = load_params()
    b = p.base
    sc = _scenario("base")
    _, tree = plant_model_and_tree(sc)
    closed = b.tyre_friction / b.slip_speed * (p.gravity + b.wheel_radius_right**2 * b.mass * p.gravity / 2.0
                                                / b.wheel_inertia)
    rho = plant_spectral_radius(tree, initial_state(sc))
    assert rho == pytest.approx(closed, rel=1e-3)
    assert RK4_STEP_BOUND < 2.785
    for positions in (HANG, {"waist": math.pi / 2, "shoulder": 0.0}):
        sc = _scenario(positions=positions)
        _, tree = plant_model_and_tree(sc)
        rho = plant_spectral_radius(tree, initial_state(sc))
        n_sub = plant_substeps(sc)
        assert rho * sc.timing.dt / n_sub <= RK4_STEP_BOUND < rho * sc.timing.dt / max(n_sub - 1, 0.5)
    assert plant_substeps(_scenario(substeps=5)) == 5


def test_the_chosen_substeps_resolve_the_wheels() -> None:
    """The whole robot turning and driving, arm released: the chosen sub-steps against 16 per period.

    The torque step at t = 0 excites the wheel-slip mode (2.2e3 1/s), which one RK4 step per period damps by
    0.41 instead of exp(-2.2) = 0.11: the first milliseconds differ, then the runs agree."""
    torques = {"tau_r": 3.0, "tau_l": -0.5}
    sc = _scenario(torques=torques, duration=3.0, positions={"shoulder": 0.0})
    coarse = _run(sc)[1]
    fine = _run(_scenario(torques=torques, duration=3.0, positions={"shoulder": 0.0}, substeps=16))[1]
    assert np.max(np.abs(fine[:, 12])) > 1e-3 and np.max(np.abs(fine[:, 13] - fine[:, 5] / 0.111)) > 0.1
    assert plant_substeps(sc) == 1
    np.testing.assert_allclose(coarse, fine, rtol=0, atol=2e-3)
    np.testing.assert_allclose(coarse[20:], fine[20:], rtol=0, atol=1e-5)


def test_continuous_integrators_agree_with_spinning_wheels() -> None:
    """Whole-body CTP (the no-slip model) on the spinning-wheel plant: Radau IIA (fixed step) and ROS2 (adaptive)."""
    from experiments.slip_study import study_scenario

    base = study_scenario("ctp_wholebody", "slip", "continuous")
    runs = []
    for integrator in ("radau", "ros2"):
        timing = base.timing.model_copy(update={"integrator": integrator, "duration": 2.0})
        sim = Simulation(base.model_copy(update={"timing": timing, "params": {**base.params, **SPIN}}))
        runs.append(sim.advance(2000)["y"])
        assert sim.status == "running"
    assert runs[0].shape[1] == 15 and np.max(np.abs(runs[0][:, 12])) > 0.01
    scale = np.max(np.abs(runs[0]), axis=0) + 1.0
    assert np.max(np.abs(runs[0] - runs[1]) / scale) < 1e-4


def test_rolling_stays_the_default_and_bad_input_is_refused() -> None:
    assert load_params().base.slip_longitudinal is False
    sc = Scenario.model_validate({"model": "base", "base_model": "slip"})
    assert initial_state(sc).shape == (7,) and plant_substeps(sc) == 1
    assert initial_state(_scenario("base", velocities={"base_linear": 0.3})).shape == (9,)
    with pytest.raises(ValidationError, match=r"base\.wheel_inertia"):
        Scenario.model_validate({"base_model": "slip", "params": {**SPIN, "base.wheel_inertia": 0.0}})
    with pytest.raises(ValidationError, match=r"base\.slip_longitudinal"):
        Scenario.model_validate({"base_model": "slip", "params": {"base.slip_longitudinal": "sometimes"}})

"""Skid-steer base with lateral slip: kernel vs pinocchio, closed forms, ICR, energy, bad input.

Independent numbers: the pinocchio model (robot/model/slip_base.py) for the
compiled plant; closed forms from the parameter file for the straight run,
the turn-in-place breakaway torque mu g m (wheelbase/2) R / L and the
terminal turn rate above it; the steady-turn force and moment balances
solved here with scipy for the ICR (Kozlowski and Pazderski 2004); and the
energy balance along a trajectory.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.optimize import fsolve

from robot.model import load_base, load_mobile_manipulator, slip_model
from robot.params import load_params
from sim.build import base_model_of, controller_arrays, plant_model_and_tree
from sim.kernel.dynamics import workspace
from sim.kernel.slip import slip_rate
from sim.scenario import Scenario
from sim.simulation import Simulation, run_scenario

HANG = {"waist": 0.0, "shoulder": -math.pi / 2.0, "elbow": 0.0}


def _scenario(model: str = "mobile_manipulator", torques: dict[str, float] | None = None, duration: float = 4.0,
              positions: dict[str, float] | None = None, base_model: str | None = "slip", **extra: object) -> Scenario:
    return Scenario.model_validate({
        "model": model, "base_model": base_model,
        "initial": {"positions": positions if positions is not None else (HANG if model != "base" else {})},
        "controller": {"kind": "none", "open_loop_torques": torques or {}},
        "timing": {"duration": duration, "control": "discrete", "rate_hz": 1000.0}, **extra,
    })


def _split(y: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Kernel state [p, v, x, y, v_lat] -> (q = [x, y, phi, arm...], v = [v, omega, arm..., v_lat])."""
    q = np.concatenate(([y[2 * n], y[2 * n + 1], y[1]], y[2:n]))
    v = np.concatenate((y[n : 2 * n], [y[2 * n + 2]]))
    return q, v


@pytest.mark.parametrize("model", ["base", "mobile_manipulator"])
def test_compiled_plant_matches_pinocchio(model: str) -> None:
    rng = np.random.default_rng(3)
    sc = _scenario(model)
    rigid, tree = plant_model_and_tree(sc)
    assert tree.has_base == 2 and tree.nv == rigid.nv + 1
    ref = slip_model(rigid, np.concatenate(([0.0, 0.0, 0.0], [HANG[a] for a in HANG])) if model != "base" else None)
    n = rigid.nv
    ws = workspace(tree.nb, tree.nv)
    B = rigid.input_matrix()
    for _ in range(20):
        y = rng.normal(size=2 * n + 3)
        y[n + 1] *= 0.05  # yaw rates across the friction law's transition, not only saturated
        y[-1] *= 0.02
        u = rng.normal(size=n) * 5.0
        dy = np.empty_like(y)
        assert slip_rate(tree.packed, ws, y, B @ u, dy)
        q, v = _split(y, n)
        vdot = ref.forward_dynamics(q, v, u)
        qdot = ref.configuration_rate(q, v)
        np.testing.assert_allclose(dy[n : 2 * n], vdot[:-1], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(dy[2 * n + 2], vdot[-1], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(dy[2 * n : 2 * n + 2], qdot[:2], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(dy[:n], v[:-1], rtol=0, atol=0)


@pytest.mark.parametrize("model", ["base", "mobile_manipulator"])
def test_straight_driving_matches_the_no_slip_model(model: str) -> None:
    torques = {"tau_r": 1.0, "tau_l": 1.0}
    slip = Simulation(_scenario(model, torques=torques))
    out = slip.advance(4000)
    rigid = run_scenario(_scenario(model, torques=torques, base_model="no_slip"))
    n = len(rigid.axes)
    assert np.max(np.abs(out["y"][:, 2 * n + 2])) == 0.0  # no lateral velocity, so no lateral force
    np.testing.assert_allclose(out["y"][:, :n], rigid.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["y"][:, 2 * n : 2 * n + 2], rigid.base_xy, rtol=0, atol=1e-12)
    if model == "base":  # thesis eq. 2.14: first-order speed
        b = load_params().base
        force = 1.0 / (2 * b.wheel_radius_right) + 1.0 / (2 * b.wheel_radius_left)
        v_exact = force / b.linear_friction * (1.0 - math.exp(-4.0 * b.linear_friction / b.mass))
        assert out["y"][-1, n] == pytest.approx(v_exact, rel=1e-9)


def _breakaway_torque(p: object, mass: float) -> float:
    b = p.base  # type: ignore[attr-defined]
    return b.tyre_friction * mass * p.gravity * (b.wheelbase / 2.0) * b.wheel_radius_right / b.track  # type: ignore[attr-defined]


def test_turn_in_place_needs_the_friction_torque_and_not_less() -> None:
    p = load_params()
    b = p.base
    mass = b.mass + p.arm.m1 + p.arm.m2 + p.arm.m3
    tau_star = _breakaway_torque(p, mass)
    rigid, _ = plant_model_and_tree(_scenario())
    assert slip_model(rigid).turn_in_place_torque() == pytest.approx(tau_star, rel=1e-12)
    a = b.wheelbase / 2.0
    limit = b.tyre_friction * mass * p.gravity * a  # N*m, the Coulomb moment of the four wheels
    yaw = b.track / b.wheel_radius_right  # N*m of yaw per N*m of opposite wheel torque
    rates = {}
    for ratio in (0.8, 0.95, 1.2, 1.5):
        tau = ratio * tau_star
        tr = run_scenario(_scenario(torques={"tau_r": tau, "tau_l": -tau}, duration=6.0))
        rates[ratio] = float(tr.velocity[-1, 1])
        if ratio < 1.0:  # creep only: the regularised law holds the moment at a sliding speed v_eps atanh(ratio)
            creep = b.slip_speed / a * math.atanh(ratio)
            assert np.max(np.abs(tr.velocity[:, 1])) <= creep * (1 + 1e-6)
            assert abs(tr.position[-1, 1]) < 6.0 * creep * 1.01
        else:  # terminal rate where drive = Coulomb moment + Cw omega
            w_inf = (yaw * tau - limit) / b.angular_friction
            assert rates[ratio] == pytest.approx(w_inf, rel=5e-3)
        assert np.max(np.hypot(tr.base_xy[:, 0], tr.base_xy[:, 1])) < 1e-12  # symmetric loads: turns in place
    # the simulated breakaway: the line through the two rates above it crosses zero at tau*
    t1, t2 = 1.2 * tau_star, 1.5 * tau_star
    tau_sim = t1 - rates[1.2] * (t2 - t1) / (rates[1.5] - rates[1.2])
    assert tau_sim == pytest.approx(tau_star, rel=5e-3)
    assert rates[0.95] < 0.1 * rates[1.2]


def test_steady_turn_icr_agrees_with_the_force_balance() -> None:
    """Base alone, tau_r = 6, tau_l = -1 N*m: steady (vx, v_lat, omega) against the balances solved here.

    Kozlowski and Pazderski's kinematics: ICR at (x, y) = (-v_lat/omega, vx/omega); the
    lateral forces must carry the centripetal m vx omega, so the ICR moves ahead of the
    centre and stays inside the wheelbase (|x_ICR| < wheelbase/2).
    """
    p = load_params()
    b = p.base
    tau_r, tau_l = 6.0, -1.0
    sim = Simulation(_scenario("base", {"tau_r": tau_r, "tau_l": tau_l}, duration=12.0))
    y = sim.advance(12000)["y"][-1]
    vx, wz, vy = y[2], y[3], y[6]
    a, c = b.wheelbase / 2.0, b.track / 2.0
    xs = np.array([a, a, -a, -a])
    N = np.full(4, b.mass * p.gravity / 4.0)
    F = tau_r / (2 * b.wheel_radius_right) + tau_l / (2 * b.wheel_radius_left)
    M = b.track * (tau_r / (2 * b.wheel_radius_right) - tau_l / (2 * b.wheel_radius_left))

    def balance(z: np.ndarray) -> np.ndarray:
        u, w, s = z
        f = -b.tyre_friction * N * np.tanh((s + w * xs) / b.slip_speed)
        return np.array([F - b.linear_friction * u + b.mass * w * s,  # along: m (du - w s) = F - Cv u
                         np.sum(f) - b.mass * u * w,  # across: m (ds + u w) = sum F_i
                         M - b.angular_friction * w + np.sum(xs * f)])  # yaw
    u, w, s = fsolve(balance, [vx, wz, vy], xtol=1e-13)
    assert vx == pytest.approx(u, rel=1e-5) and wz == pytest.approx(w, rel=1e-5) and vy == pytest.approx(s, rel=1e-4)
    x_icr, y_icr = -vy / wz, vx / wz
    assert 0.0 < x_icr < a  # ahead of the centre, inside the wheelbase
    assert x_icr == pytest.approx(-s / w, rel=1e-4) and y_icr == pytest.approx(u / w, rel=1e-5)
    del c


def test_energy_is_only_dissipated() -> None:
    """Arm released from horizontal while the base turns and drives: dE = work in - losses, friction power <= 0."""
    sc = _scenario(torques={"tau_r": 6.0, "tau_l": -1.0}, duration=3.0, positions={"shoulder": 0.0})
    sim = Simulation(sc)
    out = sim.advance(3000)
    rigid = sim.model
    ref = slip_model(rigid, np.zeros(6))
    n = rigid.nv
    E, p_in, p_loss, p_tyre = [], [], [], []
    for y, tau in zip(out["y"], out["tau"], strict=True):
        q, v = _split(y, n)
        E.append(ref.energy(q, v))
        p_in.append(float(tau @ v[:-1]))
        p_loss.append(float(ref.viscous(v) @ v))
        p_tyre.append(ref.friction_power(v))
    t = out["t"]
    E, p_in, p_loss, p_tyre = map(np.asarray, (E, p_in, p_loss, p_tyre))
    assert np.all(p_tyre <= 0.0) and np.min(p_tyre) < -1.0  # the tyres do slide, and only take energy
    work = np.trapezoid(p_in + p_tyre - p_loss, t)
    assert E[-1] - E[0] == pytest.approx(work, abs=1e-3 * np.trapezoid(np.abs(p_in), t))


def test_friction_power_is_never_positive() -> None:
    ref = slip_model(load_base())
    rng = np.random.default_rng(0)
    for v in rng.normal(size=(500, 3)) * np.array([1.0, 3.0, 0.05]):
        assert ref.friction_power(v) <= 0.0


def test_controllers_keep_the_no_slip_model() -> None:
    gains = {a: {"kp": 400.0, "kd": 40.0} for a in ("base_linear", "base_angular", "waist", "shoulder", "elbow")}
    for kind in ("ctp_decoupled", "ctp_wholebody"):
        sc = _scenario(controller={"kind": kind, "gains": gains})
        _, plant = plant_model_and_tree(sc)
        ctrl = controller_arrays(sc, plant)
        assert plant.has_base == 2
        assert ctrl.tree1.has_base in (0, 1) and ctrl.tree2.has_base in (0, 1)
        assert ctrl.B.shape == (5, 5)


def test_default_stays_the_no_slip_model() -> None:
    sc = Scenario()
    assert load_params().base.model == "no_slip" and base_model_of(sc) == "no_slip"
    assert plant_model_and_tree(sc)[1].has_base == 1
    assert base_model_of(Scenario(params={"base.model": "slip"})) == "slip"


def test_bad_base_input_is_refused_naming_the_field() -> None:
    with pytest.raises(ValidationError, match="base_model"):
        Scenario.model_validate({"base_model": "skid"})
    with pytest.raises(ValidationError, match="base_model"):
        Scenario.model_validate({"model": "arm", "base_model": "slip"})
    with pytest.raises(ValidationError, match=r"base\.tyre_friction"):
        Scenario.model_validate({"base_model": "slip", "params": {"base.tyre_friction": -0.2}})
    with pytest.raises(ValidationError, match=r"base\.slip_speed"):
        Scenario.model_validate({"params": {"base.slip_speed": 0.0}})
    with pytest.raises(ValidationError, match=r"base\.model"):
        Scenario.model_validate({"params": {"base.model": "tracks"}})


def test_cli_refuses_bad_base_model_in_one_line(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from app.cli import EXIT_USAGE, main

    for text, field in (("base_model: skid\n", "base_model"),
                        ("base_model: slip\nparams: {base.tyre_friction: -0.5}\n", "base.tyre_friction")):
        path = tmp_path / "bad.yaml"
        path.write_text(text)
        assert main(["run", str(path), "--out", str(tmp_path / "out")]) == EXIT_USAGE
        err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
        assert len(err) == 1 and field in err[0], err


def test_mobile_manipulator_mass_matrix_is_the_full_planar_one() -> None:
    """The slip layout's M restricted to (v, omega, arm) is the no-slip model's reduced M."""
    rigid = load_mobile_manipulator()
    ref = slip_model(rigid)
    q = np.array([0.3, -0.2, 0.7, 0.4, 0.3, -0.6])
    np.testing.assert_allclose(ref.mass_matrix(q)[:5, :5], rigid.mass_matrix(q), rtol=0, atol=1e-14)


def test_slip_costs_the_whole_body_ctp_its_perfect_model() -> None:
    """On the no-slip plant the whole-body CTP's model is exact (e'' + Kd e' + Kp e = 0 from zero error: ITAE at
    round-off); on the slipping plant the same controller meets forces its model lacks, and the base's turn
    (where the tyres slide) pays most."""
    from experiments.slip_study import run_cell, study_scenario

    rigid = run_cell(study_scenario("ctp_wholebody", "no_slip", "continuous"))
    slip = run_cell(study_scenario("ctp_wholebody", "slip", "continuous"))
    assert rigid.status == slip.status == "finished"
    assert max(rigid.itae.values()) < 1e-10 and rigid.max_lateral_speed == 0.0
    assert slip.max_lateral_speed > 0.05
    assert slip.itae["base_angular"] > 1e-5 and slip.itae["base_angular"] == max(slip.itae.values())


def test_one_rk4_step_per_period_resolves_the_friction_law() -> None:
    """The regularisation keeps the tyre law non-stiff at 1 kHz: 1 and 8 RK4 steps per period agree."""
    torques = {"tau_r": 6.0, "tau_l": -1.0}
    coarse = Simulation(_scenario(torques=torques, duration=3.0)).advance(3000)["y"]
    fine_sc = _scenario(torques=torques, duration=3.0)
    fine_sc = fine_sc.model_copy(update={"timing": fine_sc.timing.model_copy(update={"substeps": 8})})
    fine = Simulation(fine_sc).advance(3000)["y"]
    assert np.max(np.abs(fine[:, -1])) > 0.05  # it does slide sideways
    np.testing.assert_allclose(coarse, fine, rtol=0, atol=2e-6)


def test_continuous_integrators_agree_on_the_slipping_plant() -> None:
    """Whole-body CTP with the thesis's gains on the slipping plant: Radau IIA (fixed step) and ROS2 (adaptive)."""
    from experiments.slip_study import study_scenario

    base = study_scenario("ctp_wholebody", "slip", "continuous")
    runs = []
    for integrator in ("radau", "ros2"):
        timing = base.timing.model_copy(update={"integrator": integrator, "duration": 3.0})
        sim = Simulation(base.model_copy(update={"timing": timing}))
        runs.append(sim.advance(3000)["y"])
        assert sim.status == "running"
    assert np.max(np.abs(runs[0][:, -1])) > 0.05
    np.testing.assert_allclose(runs[0], runs[1], rtol=0, atol=1e-6)


def test_v10_turn_in_place_check_passes_with_its_numbers() -> None:
    from experiments.validation import get_test, run_test

    result = run_test(get_test("v10_slip_turn"))
    assert result.passed, [c.as_dict() for c in result.checks if not c.passed]
    p = load_params()
    tau_star = _breakaway_torque(p, p.base.mass + p.arm.m1 + p.arm.m2 + p.arm.m3)
    assert result.numbers["breakaway_torque_predicted_Nm"] == pytest.approx(tau_star, rel=1e-12)
    assert result.numbers["breakaway_torque_simulated_Nm"] == pytest.approx(tau_star, rel=1e-3)


def test_cli_validate_only_v10(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from app.cli import main

    assert main(["validate", "--out", str(tmp_path), "--only", "v10_slip_turn"]) == 0
    assert "1 passed, 0 failed" in capsys.readouterr().out

"""Behaviour of the simulator: determinism, sensors, disturbances, saturation,
references, the two CTP variants, divergence and chunked runs.

Expected values come from the robot's parameter file and closed forms
written out here (encoder counts, impulse-momentum, B = thesis eq. 2.15,
min-jerk quintics, s = a t^2 / 2), or from pinocchio's models.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from robot.model import load_arm, load_base, load_mobile_manipulator
from robot.params import load_params
from sim.scenario import Scenario
from sim.simulation import P_MAX, Simulation, run_scenario
from sim.trace import Trace

ARM = ("waist", "shoulder", "elbow")
MM = ("base_linear", "base_angular", "waist", "shoulder", "elbow")
FREE_BASE = {"base.linear_friction": 0.0, "base.angular_friction": 0.0}
HANGING = -np.pi / 2.0


def _gains(kp: float, kd: float, axes: tuple[str, ...]) -> dict[str, dict[str, float]]:
    return {a: {"kp": kp, "kd": kd} for a in axes}


def _noisy_arm(seed: int, noise: int = 3, duration: float = 0.5, control: str = "discrete") -> Scenario:
    return Scenario.model_validate({
        "model": "arm",
        "controller": {"kind": "pd", "gains": _gains(20.0, 2.0, ARM)},
        "reference": {"shoulder": {"kind": "exponential", "target": 0.4, "t0": 0.1, "tau": 0.1},
                      "elbow": {"kind": "min_jerk", "target": -0.3, "t0": 0.05, "duration": 0.3}},
        "sensor": {"kind": "encoder", "noise_counts": noise, "seed": seed},
        "timing": {"duration": duration, "control": control},
    })


def _arrays(tr: Trace) -> dict[str, np.ndarray]:
    return {"t": tr.t, "position": tr.position, "velocity": tr.velocity, "base_xy": tr.base_xy,
            "reference": tr.reference, "reference_velocity": tr.reference_velocity, "measured": tr.measured,
            "generalized_force": tr.generalized_force, "actuator": tr.actuator}


# ----- determinism -----------------------------------------------------------

def test_same_seed_same_trace_bitwise_and_other_seed_differs() -> None:
    a, b, c = (run_scenario(_noisy_arm(seed)) for seed in (11, 11, 12))
    for name, arr in _arrays(a).items():
        assert arr.tobytes() == _arrays(b)[name].tobytes(), f"{name} differs between two runs with the same seed"
    assert not np.array_equal(a.measured, c.measured)
    assert not np.array_equal(a.position, c.position)


def test_seed_is_irrelevant_with_ideal_sensors() -> None:
    runs = []
    for seed in (1, 2):
        spec = _noisy_arm(seed).model_dump()
        spec["sensor"]["kind"] = "ideal"
        runs.append(run_scenario(Scenario.model_validate(spec)))
    for name, arr in _arrays(runs[0]).items():
        assert np.array_equal(arr, _arrays(runs[1])[name]), name
    np.testing.assert_array_equal(runs[0].measured, runs[0].position)


# ----- encoder sensor --------------------------------------------------------

def _quanta() -> dict[str, float]:
    p = load_params()
    wheel = 2.0 * np.pi * 0.5 * (p.base.wheel_radius_left + p.base.wheel_radius_right) / p.base.encoder_counts
    joints = {a: 2.0 * np.pi / c for a, c in zip(ARM, p.arm.encoder_counts, strict=True)}
    return {"base_linear": wheel, "base_angular": wheel / p.base.track, **joints}


def test_encoder_measures_whole_counts_plus_bounded_integer_noise() -> None:
    n_counts = 3
    scenario = Scenario.model_validate({
        "model": "mobile_manipulator",
        "controller": {"kind": "pd", "gains": _gains(30.0, 3.0, MM)},
        "reference": {a: {"kind": "min_jerk", "target": 0.3, "t0": 0.1, "duration": 0.5} for a in MM},
        "initial": {"positions": {"shoulder": -0.2}},
        "sensor": {"kind": "encoder", "noise_counts": n_counts, "seed": 3},
        "timing": {"duration": 1.0, "control": "discrete"},
    })
    tr = run_scenario(scenario)
    assert tr.status == "finished"
    quanta = _quanta()
    for i, axis in enumerate(MM):
        q = quanta[axis]
        counts = tr.measured[:, i] / q
        assert np.max(np.abs(counts - np.round(counts))) < 1e-6, f"{axis}: measurement not a whole number of counts"
        noise = np.round(counts) - np.round(tr.position[:, i] / q)
        assert np.all(np.abs(noise) <= n_counts), f"{axis}: noise beyond {n_counts} counts"
        values, freq = np.unique(noise, return_counts=True)
        assert values.tolist() == list(range(-n_counts, n_counts + 1)), f"{axis}: noise values {values}"
        assert np.all(np.abs(freq / noise.size - 1.0 / (2 * n_counts + 1)) < 0.05), f"{axis}: noise not uniform {freq}"
        assert np.max(np.abs(tr.measured[:, i] - tr.position[:, i])) <= (n_counts + 0.5) * q + 1e-12


def test_discrete_velocity_is_backward_difference_of_measured_positions() -> None:
    """PD with known gains: the measured velocity is recovered from the applied force (arm, B = I)."""
    scenario = _noisy_arm(seed=5)
    tr = run_scenario(scenario)
    kp, kd, dt = 20.0, 2.0, scenario.timing.dt
    vm = tr.reference_velocity - (tr.generalized_force - kp * (tr.reference - tr.measured)) / kd
    np.testing.assert_allclose(vm[0], 0.0, atol=1e-9)
    backward = np.diff(tr.measured, axis=0) / dt
    np.testing.assert_allclose(vm[1:], backward, rtol=0.0, atol=1e-9)
    assert np.max(np.abs(backward)) > 0.1


# ----- disturbances ----------------------------------------------------------

@pytest.mark.parametrize("edges", [
    pytest.param((0.5, 0.6, 0.2, 0.3), id="edges_equal_k_dt"),
    pytest.param((0.35, 0.7, 0.2, 0.35), id="edges_one_ulp_below_k_dt"),
])
@pytest.mark.parametrize("control", ["discrete", "continuous"])
def test_axis_pulses_on_a_free_base_act_only_inside_their_window(control: str, edges: tuple[float, ...]) -> None:
    """Frictionless base alone: v and omega are exactly piecewise linear, ramps of F/m and N/Jb in [t0, t1).

    All pulse edges are sample times at 1 kHz. In floating point k * dt equals
    0.2, 0.3, 0.5 and 0.6 exactly, while 350 * 0.001 and 700 * 0.001 land one
    ulp above 0.35 and 0.7; either way the pulse must act over whole periods.
    """
    force, torque = 2.0, 0.3
    t0, t1, s0, s1 = edges
    scenario = Scenario.model_validate({
        "model": "base",
        "params": FREE_BASE,
        "disturbances": [{"kind": "axis", "axis": "base_linear", "magnitude": force, "t0": t0, "t1": t1},
                         {"kind": "axis", "axis": "base_angular", "magnitude": torque, "t0": s0, "t1": s1}],
        "timing": {"duration": 1.0, "control": control},
    })
    tr = run_scenario(scenario)
    p = load_params()
    t = tr.t
    v = force / p.base.mass * np.clip(t - t0, 0.0, t1 - t0)
    w = torque / p.base.yaw_inertia * np.clip(t - s0, 0.0, s1 - s0)
    assert abs(v[-1] - force * (t1 - t0) / p.base.mass) < 1e-15
    err_v = float(np.max(np.abs(tr.velocity[:, 0] - v)))
    err_w = float(np.max(np.abs(tr.velocity[:, 1] - w)))
    at_t0 = float(tr.velocity[int(round(t0 / scenario.timing.dt)), 0])
    assert err_v <= 1e-12, f"{control}: base speed off the impulse solution by {err_v:.3e} m/s (at t0 = {t0} s it is {at_t0:.3e}, not 0)"
    assert err_w <= 1e-12, f"{control}: turn rate off the impulse solution by {err_w:.3e} rad/s"


def _com_velocity_x(tr: Trace) -> np.ndarray:
    model = load_mobile_manipulator(overrides=FREE_BASE)
    data = model.pin_model.createData()
    out = np.empty(tr.t.size)
    for k in range(tr.t.size):
        q = np.concatenate((tr.base_xy[k], tr.position[k, 1:]))
        pin.centerOfMass(model.pin_model, data, model.pin_configuration(q), model.pin_velocity(tr.velocity[k]))
        out[k] = data.vcom[0][0]
    return out


@pytest.mark.parametrize("pulse", [
    {"kind": "axis", "axis": "base_linear", "magnitude": 1.0},
    {"kind": "body", "body": "base_link", "force": [1.0, 0.0, 0.0], "point": "com"},
], ids=["axis", "body_at_base_com"])
def test_pulse_on_free_mobile_manipulator_gives_com_velocity_jump_of_impulse_over_total_mass(pulse: dict[str, Any]) -> None:
    """No base friction, arm hanging in the base's vertical plane: the horizontal momentum changes by the impulse only.

    The arm swings (joint friction is internal), the base's own speed does
    not jump by J/m; the centre of mass of the whole robot does.
    """
    t0, t1 = 0.3, 0.4
    scenario = Scenario.model_validate({
        "model": "mobile_manipulator",
        "params": FREE_BASE,
        "initial": {"positions": {"shoulder": HANGING}},
        "disturbances": [{**pulse, "t0": t0, "t1": t1}],
        "timing": {"duration": 1.0, "control": "discrete"},
    })
    tr = run_scenario(scenario)
    p = load_params()
    total_mass = p.base.mass + p.arm.m1 + p.arm.m2 + p.arm.m3
    vcom = _com_velocity_x(tr)
    before, after = tr.t < t0 - 1e-9, tr.t > t1 + 1e-9
    jump = 1.0 * (t1 - t0) / total_mass
    assert np.max(np.abs(vcom[before])) <= 1e-12
    assert np.max(np.abs(vcom[after] - jump)) <= 1e-10, f"COM speed after the pulse {vcom[after][[0, -1]]}, expected {jump}"
    base_speed_after = tr.velocity[after, 0]
    assert np.max(np.abs(base_speed_after - jump)) > 1e-4, "the arm's swing should make the base speed differ from the COM's"


# ----- saturation ------------------------------------------------------------

def test_torque_saturation_limits_actuators_and_applied_forces() -> None:
    limits = {"tau_r": 1.5, "tau_l": 1.0, "tau1": 0.8, "tau2": 2.0, "tau3": 1.2}
    gains = {"base_linear": (200.0, 60.0), "base_angular": (40.0, 8.0), "waist": (60.0, 5.0),
             "shoulder": (150.0, 8.0), "elbow": (80.0, 4.0)}
    scenario = Scenario.model_validate({
        "model": "mobile_manipulator",
        "controller": {"kind": "pd", "gains": {a: {"kp": kp, "kd": kd} for a, (kp, kd) in gains.items()},
                       "torque_limits": limits},
        "reference": {a: {"kind": "step", "target": 0.5, "t0": 0.1} for a in MM},
        "timing": {"duration": 1.0, "control": "discrete"},
    })
    tr = run_scenario(scenario)
    assert tr.status == "finished"
    p = load_params().base
    B = np.zeros((5, 5))
    B[:2, :2] = [[1.0 / (2.0 * p.wheel_radius_right), 1.0 / (2.0 * p.wheel_radius_left)],
                 [p.track / (2.0 * p.wheel_radius_right), -p.track / (2.0 * p.wheel_radius_left)]]
    B[2:, 2:] = np.eye(3)
    u_max = np.array([limits[a] for a in tr.actuators])
    assert np.all(np.abs(tr.actuator) <= u_max)
    for j in range(5):
        assert np.any(np.abs(tr.actuator[:, j]) == u_max[j]), f"{tr.actuators[j]} never saturates"
    np.testing.assert_allclose(tr.generalized_force, tr.actuator @ B.T, rtol=0.0, atol=1e-13)
    kp = np.array([gains[a][0] for a in MM])
    kd = np.array([gains[a][1] for a in MM])
    tau_pd = kp * (tr.reference - tr.position) + kd * (tr.reference_velocity - tr.velocity)
    u_pd = np.clip(np.linalg.solve(B, tau_pd.T).T, -u_max, u_max)
    np.testing.assert_allclose(tr.actuator, u_pd, rtol=0.0, atol=1e-12)


# ----- references ------------------------------------------------------------

def _min_jerk(t: np.ndarray, t0: float, y0: float, y1: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    s = np.clip((t - t0) / T, 0.0, 1.0)
    d = y1 - y0
    return y0 + d * (10 * s**3 - 15 * s**4 + 6 * s**5), d / T * (30 * s**2 - 60 * s**3 + 30 * s**4)


def test_references_through_a_run_match_their_closed_forms() -> None:
    """Break points sit between samples, so the closed forms need no convention at the jumps."""
    waypoints = [(0.1005, 0.0), (0.6005, 0.8), (1.5005, -0.2)]
    scenario = Scenario.model_validate({
        "model": "mobile_manipulator",
        "reference": {
            "base_linear": {"kind": "ramp", "t0": 0.3005, "rate": 0.4, "t1": 1.3005},
            "base_angular": {"kind": "exponential", "start": 0.2, "target": -0.4, "t0": 0.5005, "tau": 0.2},
            "waist": {"kind": "min_jerk", "target": 1.0, "t0": 0.2005, "duration": 1.0},
            "shoulder": {"kind": "waypoints", "waypoints": waypoints},
            "elbow": {"kind": "step", "target": 0.5, "t0": 0.7005},
        },
        "initial": {"positions": {"base_linear": 0.1, "base_angular": 0.7, "waist": -0.3, "shoulder": 0.4, "elbow": 0.25}},
        "timing": {"duration": 2.0, "control": "discrete"},
    })
    tr = run_scenario(scenario)
    t = np.arange(scenario.timing.n_steps + 1) * scenario.timing.dt
    want_r = np.empty((t.size, 5))
    want_v = np.zeros((t.size, 5))
    inside = (t >= 0.3005) & (t < 1.3005)
    want_r[:, 0] = 0.1 + 0.4 * (np.clip(t, 0.3005, 1.3005) - 0.3005)
    want_v[inside, 0] = 0.4
    on = t >= 0.5005
    decay = np.exp(-(t - 0.5005) / 0.2)
    want_r[:, 1] = np.where(on, -0.4 + 0.6 * decay, 0.2)
    want_v[:, 1] = np.where(on, -0.6 / 0.2 * decay, 0.0)
    want_r[:, 2], want_v[:, 2] = _min_jerk(t, 0.2005, -0.3, 1.0, 1.0)
    seg = np.searchsorted([w[0] for w in waypoints], t, side="right") - 1
    for k in range(len(waypoints) - 1):
        (ta, ya), (tb, yb) = waypoints[k], waypoints[k + 1]
        m = seg == k
        want_r[m, 3], want_v[m, 3] = _min_jerk(t[m], ta, ya, yb, tb - ta)
    want_r[seg < 0, 3] = waypoints[0][1]
    want_r[seg >= len(waypoints) - 1, 3] = waypoints[-1][1]
    want_r[:, 4] = np.where(t >= 0.7005, 0.5, 0.25)
    np.testing.assert_allclose(tr.reference, want_r, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(tr.reference_velocity, want_v, rtol=0.0, atol=1e-11)
    assert abs(tr.reference[1, 0] - 0.1) < 1e-15, "an omitted start is the initial position"
    i = int(np.argmin(np.abs(t - 0.6005)))
    assert abs(tr.reference[i, 3] - 0.8) < 1e-5 and abs(tr.reference_velocity[i, 3]) < 1e-2


# ----- decoupled vs whole-body CTP -------------------------------------------

def _turning_base(kind: str) -> Scenario:
    return Scenario.model_validate({
        "model": "mobile_manipulator",
        "controller": {"kind": kind, "gains": _gains(100.0, 20.0, MM)},
        "reference": {"base_angular": {"kind": "min_jerk", "target": 1.5, "t0": 0.2, "duration": 1.0}},
        "initial": {"positions": {"shoulder": 0.3, "elbow": -0.6}},
        "timing": {"duration": 1.5, "control": "discrete"},
    })


def _ctp_command(tr: Trace, k: int) -> np.ndarray:
    """qdd_d + Kd de + Kp e of the turning-base scenario at sample k (min-jerk turn, other axes held)."""
    t = tr.t[k]
    s = np.clip((t - 0.2) / 1.0, 0.0, 1.0)
    rdd = np.zeros(5)
    rdd[1] = 1.5 * (60 * s - 180 * s**2 + 120 * s**3) if 0.2 < t < 1.2 else 0.0
    return rdd + 20.0 * (tr.reference_velocity[k] - tr.velocity[k]) + 100.0 * (tr.reference[k] - tr.position[k])


def test_decoupled_ctp_uses_arm_only_and_base_only_models() -> None:
    dec, whole = run_scenario(_turning_base("ctp_decoupled")), run_scenario(_turning_base("ctp_wholebody"))
    arm, base, mm = load_arm(), load_base(), load_mobile_manipulator()
    for k in (0, 300, 500, 700, 1000):
        a = _ctp_command(dec, k)
        q_base = np.concatenate((dec.base_xy[k], dec.position[k, 1:2]))
        expected = np.concatenate((base.inverse_dynamics(q_base, dec.velocity[k, :2], a[:2]),
                                   arm.inverse_dynamics(dec.position[k, 2:], dec.velocity[k, 2:], a[2:])))
        np.testing.assert_allclose(dec.generalized_force[k], expected, rtol=1e-12, atol=1e-12)
        a = _ctp_command(whole, k)
        q_mm = np.concatenate((whole.base_xy[k], whole.position[k, 1:]))
        np.testing.assert_allclose(whole.generalized_force[k], mm.inverse_dynamics(q_mm, whole.velocity[k], a),
                                   rtol=1e-12, atol=1e-12)
    q_mm = np.concatenate((dec.base_xy[500], dec.position[500, 1:]))
    coupled = mm.inverse_dynamics(q_mm, dec.velocity[500], _ctp_command(dec, 500))
    assert np.max(np.abs(coupled - dec.generalized_force[500])) > 0.1, "the decoupled and coupled laws should differ"


def test_turning_base_disturbs_the_arm_under_decoupled_ctp_more_than_under_wholebody_ctp() -> None:
    """The arm-only model misses the centrifugal and Coriolis forces of the turning base; the whole-body model has them."""
    dec, whole = run_scenario(_turning_base("ctp_decoupled")), run_scenario(_turning_base("ctp_wholebody"))
    itae_dec = dec.running_itae()[-1]
    itae_whole = whole.running_itae()[-1]
    arm_dec, arm_whole = itae_dec[2:].sum(), itae_whole[2:].sum()
    assert np.max(np.abs(whole.error[:, 2:])) < 1e-3, "whole-body CTP keeps the arm still up to the zero-order hold"
    assert arm_dec > 100.0 * arm_whole and np.max(np.abs(dec.error[:, 2:])) > 0.03, (arm_dec, arm_whole)
    assert itae_dec[1] > itae_whole[1], "the base-only model misses the arm's yaw inertia"


# ----- divergence ------------------------------------------------------------

def _sane() -> Scenario:
    return Scenario.model_validate({
        "model": "arm",
        "controller": {"kind": "pd", "gains": _gains(50.0, 5.0, ARM)},
        "reference": {"shoulder": {"kind": "step", "target": 0.3, "t0": 0.1}},
        "timing": {"duration": 0.5, "control": "discrete"},
    })


def test_unstable_gains_diverge_then_a_new_simulation_still_works() -> None:
    before = run_scenario(_sane())
    wild = Scenario.model_validate({
        "model": "arm",
        "controller": {"kind": "pd", "gains": _gains(1.0e6, 1.0e5, ARM)},
        "reference": {"shoulder": {"kind": "step", "target": 0.3, "t0": 0.1}},
        "timing": {"duration": 2.0, "control": "discrete"},
    })
    sim = Simulation(wild)
    tr = sim.run()
    assert tr.status == "diverged"
    assert tr.t_fail is not None and 0.0 < tr.t_fail < 2.0
    assert np.all(np.isfinite(tr.position)) and tr.t[-1] <= tr.t_fail
    with pytest.raises(RuntimeError):
        sim.advance(10)
    after = run_scenario(_sane())
    assert after.status == "finished"
    for name, arr in _arrays(before).items():
        assert np.array_equal(arr, _arrays(after)[name]), name


@pytest.mark.parametrize("control", ["discrete", "continuous"])
def test_runaway_base_is_stopped_when_the_path_passes_the_bound(control: str) -> None:
    """Frictionless base, constant wheel torques: s = a t^2 / 2 crosses P_MAX at t = sqrt(2 P_MAX / a)."""
    p = load_params().base
    tau = 1000.0
    accel = (tau / (2.0 * p.wheel_radius_right) + tau / (2.0 * p.wheel_radius_left)) / p.mass
    t_cross = float(np.sqrt(2.0 * P_MAX / accel))
    scenario = Scenario.model_validate({
        "model": "base",
        "params": FREE_BASE,
        "controller": {"open_loop_torques": {"tau_r": tau, "tau_l": tau}},
        "timing": {"duration": 6.0, "control": control},
    })
    tr = run_scenario(scenario)
    assert tr.status == "diverged"
    assert tr.t_fail is not None
    assert abs(tr.t_fail - t_cross) <= scenario.timing.dt, (tr.t_fail, t_cross)
    np.testing.assert_allclose(tr.position[:, 0], 0.5 * accel * tr.t**2, rtol=1e-9, atol=1e-12)
    assert run_scenario(_sane()).status == "finished"


# ----- chunked runs ----------------------------------------------------------

def _chunks(scenario: Scenario, n_chunks: int, size: int) -> dict[str, np.ndarray]:
    sim = Simulation(scenario)
    outs = [sim.advance(size) for _ in range(n_chunks)]
    assert sim.status == "running"
    return {key: np.concatenate([outs[0][key]] + [o[key][1:] for o in outs[1:]]) for key in outs[0]}


def _chunk_pairs(tr: Trace, joined: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray, np.ndarray]]:
    y = np.hstack((tr.position, tr.velocity))
    return [("t", tr.t, joined["t"]), ("state", y, joined["y"]), ("measured", tr.measured, joined["pm"]),
            ("reference", tr.reference, joined["r"]), ("force", tr.generalized_force, joined["tau"]),
            ("actuator", tr.actuator, joined["u"])]


def test_advance_in_chunks_carries_sensor_memory_and_noise_stream() -> None:
    scenario = _noisy_arm(seed=9, duration=1.0)
    tr = run_scenario(scenario)
    joined = _chunks(scenario, 10, 100)
    for name, single, chunked in _chunk_pairs(tr, joined):
        np.testing.assert_allclose(chunked, single, rtol=0.0, atol=1e-12, err_msg=name)


def test_advance_in_chunks_reproduces_a_single_run_exactly() -> None:
    scenario = _noisy_arm(seed=9, duration=1.0)
    tr = run_scenario(scenario)
    joined = _chunks(scenario, 10, 100)
    differ = {name: float(np.max(np.abs(chunked - single)))
              for name, single, chunked in _chunk_pairs(tr, joined) if not np.array_equal(chunked, single)}
    assert not differ, f"chunked run differs from the single run (max abs difference): {differ}"

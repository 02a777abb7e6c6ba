"""One control law: the hardware loop (:class:`RobotLoop`) and the simulator command the same torque for the
same state, for the built-in kinds and custom laws; and the torque is the model's (pinocchio's inverse
dynamics, independent of the kernel). A custom law runs on the emulated robots like the built-in ones."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, cast

import numpy as np
import pytest

from robot.hardware.connect import open_drivers
from robot.hardware.motion_sim import EmulatedRobots
from robot.model import load_model
from robot.params import load_params
from sim.build import encode_reference, robot_torque_limits
from sim.plants.robot_gains import hardware_controller
from sim.plants.robot_loop import RobotLoop
from sim.scenario import Scenario
from sim.simulation import Simulation

SIMULATED_TIME = True
"""Deterministic: not retried (see conftest)."""
CTP_BY_HAND = "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + friction*qd"
PD_GRAVITY = "tau = kp*e + kd*de + G(q)"
REF = {"kind": "min_jerk", "t0": 0.2, "duration": 1.5}
TARGETS = {"base_linear": 0.3, "base_angular": 0.3, "waist": 0.4, "shoulder": 0.6, "elbow": -1.0}
START = {"waist": 0.0, "shoulder": 1.0, "elbow": -1.5}


def scenario(kind: str, law: str | None = None, model: str = "mobile_manipulator",
             limits: dict[str, float] | None = None) -> Scenario:
    base = "pd" if kind == "pd" else "ctp_wholebody"
    controller = {**hardware_controller(base, model).model_dump(), "kind": kind, "law": law,
                  "torque_limits": limits or {}}
    axes = [a for a in TARGETS if model == "mobile_manipulator" or (model == "arm") == (a in START)]
    return Scenario.model_validate({
        "model": model, "controller": controller,
        "reference": {a: {**REF, "target": TARGETS[a]} for a in axes},
        "initial": {"positions": {a: START[a] for a in axes if a in START}},
        "sensor": {"kind": "ideal"}, "timing": {"control": "discrete", "duration": 2.0, "rate_hz": 25.0}})


def hardware_loop(sc: Scenario) -> RobotLoop:
    """A RobotLoop whose drivers are never used: only its control law is called."""
    stand_in = cast(Any, object())
    loop = RobotLoop(sc, arm=stand_in, base=stand_in)
    loop._xy = np.array([sc.initial.x, sc.initial.y])
    loop._refs = [encode_reference(sc.reference.get(a), sc.initial.positions.get(a, 0.0)) for a in loop.axes]
    return loop


def both_paths(sc: Scenario, seed: int, states: int = 12) -> Iterator[dict[str, np.ndarray]]:
    """For random states at random sample times: the simulator's recorded sample and the hardware loop's law."""
    rng = np.random.default_rng(seed)
    sim = Simulation(sc)
    hw = hardware_loop(sc)
    n = len(sim.axes)
    for _ in range(states):
        k = int(rng.integers(0, sc.timing.n_steps))
        y = sim.y.copy()
        y[:n] = rng.uniform(-1.2, 1.2, n)
        y[n:2 * n] = rng.uniform(-1.5, 1.5, n)
        sim.y, sim.t = y, k * sim.dt
        row = sim.advance(0)
        r, rd, rdd = hw._reference(sim.t)
        assert np.array_equal(r, row["r"][0]) and np.array_equal(rd, row["rd"][0])  # the same reference
        out, u, _acc = hw._control(sim.t, y[:n], y[n:2 * n], r, rd, rdd)
        yield {"q": y[:n], "qd": y[n:2 * n], "r": r, "rd": rd, "rdd": rdd, "sim_tau": row["tau"][0],
               "sim_u": row["u"][0], "sim_uc": row["uc"][0], "hw_out": out, "hw_u": u, "hw": hw}


@pytest.mark.parametrize(("kind", "law", "limits"), [
    ("ctp_decoupled", None, None),
    ("ctp_wholebody", None, None),
    ("ctp_wholebody_saturation", None, {"tau_r": 2.0, "tau_l": 2.0}),
    ("custom", CTP_BY_HAND, None),
    ("custom", PD_GRAVITY, {"tau1": 1.0, "tau2": 3.0, "tau3": 2.0}),
])
def test_the_robots_and_the_simulator_command_the_same_torque(kind: str, law: str | None,
                                                               limits: dict[str, float] | None) -> None:
    saturated = 0
    for s in both_paths(scenario(kind, law, limits=limits), seed=len(kind) + len(law or "")):
        assert np.max(np.abs(s["hw_out"] - s["sim_tau"])) <= 1e-12 * max(1.0, np.max(np.abs(s["sim_tau"])))
        assert np.max(np.abs(s["hw_u"] - s["sim_u"])) <= 1e-12 * max(1.0, np.max(np.abs(s["sim_u"])))
        saturated += int(np.any(s["sim_u"] != s["sim_uc"]))
    if limits:
        assert saturated > 0  # the limits were reached: the saturation is part of what both paths share


def test_the_pd_velocity_setpoint_is_the_kernel_law() -> None:
    """PD on the robots: the law's output Kp e + Kd de, before any actuator mapping (a velocity setpoint)."""
    for s in both_paths(scenario("pd"), seed=3):
        hw = s["hw"]
        expected = hw.kp * (s["r"] - s["q"]) + hw.kd * (s["rd"] - s["qd"])
        assert np.max(np.abs(s["hw_out"] - expected)) <= 1e-12
        assert np.max(np.abs(s["sim_tau"] - expected)) <= 1e-12  # no limits: the simulator applies the same


@pytest.mark.parametrize(("kind", "law"), [("ctp_wholebody", None), ("custom", CTP_BY_HAND),
                                           ("ctp_decoupled", None)])
def test_the_ctp_torque_is_the_models_inverse_dynamics(kind: str, law: str | None) -> None:
    """Independent numbers: pinocchio's inverse dynamics of the nominal models (robot.model) plus friction."""
    params = load_params()
    mm, arm, base = (load_model(name, params) for name in ("mobile_manipulator", "arm", "base"))
    for s in both_paths(scenario(kind, law), seed=11, states=6):
        hw = s["hw"]
        a = s["rdd"] + hw.kd * (s["rd"] - s["qd"]) + hw.kp * (s["r"] - s["q"])
        q, v = s["q"], s["qd"]
        if kind == "ctp_decoupled":
            tau = np.concatenate((base.inverse_dynamics(np.array([0.0, 0.0, q[1]]), v[:2], a[:2]),
                                  arm.inverse_dynamics(q[2:], v[2:], a[2:])))
        else:
            tau = mm.inverse_dynamics(np.concatenate(([0.0, 0.0], q[1:])), v, a)
        assert np.max(np.abs(s["hw_out"] - tau)) <= 1e-9 * max(1.0, np.max(np.abs(tau)))


def test_the_arm_alone_runs_the_same_law() -> None:
    limits = robot_torque_limits("arm")
    for s in both_paths(scenario("custom", PD_GRAVITY, model="arm", limits=limits), seed=5):
        assert np.max(np.abs(s["hw_out"] - s["sim_tau"])) <= 1e-12 * max(1.0, np.max(np.abs(s["sim_tau"])))


@pytest.fixture
def robots_loop(sim_robots: EmulatedRobots) -> Iterator[Callable[[Scenario], RobotLoop]]:
    made: list[RobotLoop] = []

    def make(sc: Scenario) -> RobotLoop:
        arm, base = open_drivers(sim_robots.arm_url, sim_robots.base_url, base_baud=9600)
        loop = RobotLoop(sc, arm=arm, base=base)
        loop.connect()
        made.append(loop)
        return loop

    yield make
    for loop in made:
        loop.close()


def robots_move(kind: str, law: str | None = None) -> Scenario:
    """Arm from the emulator's start (0, 1, -1.5) to (0.4, 0.6, -1.0), base 0.3 m and 0.3 rad."""
    sc = scenario(kind, law)
    return sc.model_copy(update={"sensor": Scenario().sensor, "timing": sc.timing.model_copy(update={"duration": 3.5})})


def test_a_custom_law_drives_the_emulated_robots_to_the_target(robots_loop, sim_robots: EmulatedRobots) -> None:
    """The Katana takes positions: the law's torque goes through the nominal forward dynamics into its targets."""
    loop = robots_loop(robots_move("custom", CTP_BY_HAND))
    trace = loop.run()
    assert loop.status == "finished", loop.fault
    assert sim_robots.plant.arm_angles == pytest.approx([0.4, 0.6, -1.0], abs=0.05)
    pose = sim_robots.plant.base_state
    assert pose.theta == pytest.approx(0.3, abs=0.03)
    assert np.hypot(pose.x, pose.y) == pytest.approx(0.3, abs=0.04)
    assert np.all(np.isfinite(trace.generalized_force)) and np.any(trace.generalized_force != 0.0)


def test_a_law_that_gives_nan_faults_the_run_and_halts_the_robots(robots_loop, sim_robots: EmulatedRobots) -> None:
    loop = robots_loop(robots_move("custom", "tau = where(t > 0.5, log(-1 + 0*q), 0*q)"))
    loop.run()
    assert loop.status == "faulted" and loop.fault is not None and loop.fault.kind == "law"
    assert "non-finite torque" in loop.fault.message
    assert loop.fault.t == pytest.approx(0.5, abs=0.05)


def test_on_the_emulated_robots_a_custom_ctp_runs_as_the_builtin_ctp() -> None:
    """From the same start in simulated time, CTP written as a law and the built-in whole-body CTP give the same
    run on the robots (the Katana's position targets, the Pioneer's velocities, so the same trace)."""
    from robot.hardware.clock import SimClock

    traces = {}
    for kind, law in (("ctp_wholebody", None), ("custom", CTP_BY_HAND)):
        clock = SimClock(limit=600.0, stall_timeout=60.0)
        robots = EmulatedRobots(arm=(0.0, 0.0, 0.0), transport="sim", clock=clock).start()
        try:
            arm, base = open_drivers(robots.arm_url, robots.base_url, base_baud=9600)
            loop = RobotLoop(robots_move(kind, law).model_copy(update={"initial": Scenario().initial}), arm=arm,
                             base=base)
            loop.connect()
            traces[kind] = loop.run()
            assert loop.status == "finished", loop.fault
            loop.close()
        finally:
            robots.stop()
            clock.detach()
    a, b = traces["ctp_wholebody"], traces["custom"]
    assert a.t.size == b.t.size > 50
    assert np.allclose(a.position, b.position, atol=1e-9, rtol=0.0)
    assert np.allclose(a.generalized_force, b.generalized_force, atol=1e-9, rtol=1e-9)
    assert np.max(np.abs(a.position[-1, 2:] - a.position[0, 2:])) > 0.3  # the arm moved

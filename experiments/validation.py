"""The thesis's nine open-loop verification tests (section 2.3), with checks, and
beside them the slip base's turn in place (v10).

Each test runs a shipped scenario and checks the behaviour the thesis
describes against independent numbers: closed forms from the parameter file
(terminal speeds v_inf = (1/2Rr + 1/2Rl) tau / Cv and omega_inf = L (1/2Rr +
1/2Rl) tau / Cw; the total base displacement after an impulse J, which
momentum balance fixes at J / Cv whatever the arm does), symmetry (no yaw,
no waist motion) and rest states (hanging arm).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from experiments.shipped_scenarios import load_named
from robot.params import RobotParams
from sim.scenario import Scenario
from sim.simulation import Simulation
from sim.trace import Trace

HANGING = -math.pi / 2.0


@dataclass
class Check:
    """One assertion: ``value`` compared with ``expected`` within ``tolerance``
    (or ``value`` against a bound when ``kind`` is "max"/"min")."""

    what: str
    value: float
    expected: float
    tolerance: float
    kind: str = "close"

    @property
    def passed(self) -> bool:
        if not math.isfinite(self.value):
            return False
        if self.kind == "max":
            return bool(self.value <= self.expected)
        if self.kind == "min":
            return bool(self.value >= self.expected)
        return bool(abs(self.value - self.expected) <= self.tolerance)

    def as_dict(self) -> dict[str, Any]:
        return {"what": self.what, "value": float(self.value), "expected": float(self.expected),
                "tolerance": float(self.tolerance),
                "kind": self.kind, "passed": self.passed}


@dataclass
class ValidationResult:
    """Outcome of one test."""

    name: str
    title: str
    checks: list[Check]
    numbers: dict[str, float]
    trace: Trace = field(repr=False)

    @property
    def passed(self) -> bool:
        return self.trace.status == "finished" and all(c.passed for c in self.checks)

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "title": self.title,
            "passed": self.passed,
            "status": self.trace.status,
            "numbers": self.numbers,
            "checks": [c.as_dict() for c in self.checks],
        }


def _wrap(angle: np.ndarray | float) -> np.ndarray | float:
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def _swing_period(t: np.ndarray, x: np.ndarray, rest: float) -> float:
    """Time between the first two upward crossings of the rest angle (s); nan if fewer."""
    d = _wrap(x - rest)
    up = np.flatnonzero((d[:-1] < 0.0) & (d[1:] >= 0.0))
    return float(t[up[1]] - t[up[0]]) if up.size >= 2 else float("nan")


def _tail(tr: Trace, seconds: float = 1.0) -> slice:
    n = int(round(seconds / tr.scenario.timing.dt))
    return slice(max(0, tr.t.size - n), tr.t.size)


def _arm_rest_checks(tr: Trace, rest_shoulder: float) -> list[Check]:
    sh, el = tr.axis("shoulder"), tr.axis("elbow")
    tail = _tail(tr)
    return [
        Check("shoulder ends hanging (rad from -pi/2)", float(np.max(np.abs(_wrap(tr.position[tail, sh] - rest_shoulder)))), 0.0, 5e-3),
        Check("elbow ends straight (rad)", float(np.max(np.abs(_wrap(tr.position[tail, el])))), 0.0, 5e-3),
        Check("arm at rest at the end (rad/s)", float(np.max(np.abs(tr.velocity[tail, sh:el + 1]))), 1e-2, 0.0, "max"),
    ]


def _waist_still(tr: Trace) -> Check:
    w = tr.axis("waist")
    return Check("waist does not move (rad)", float(np.max(np.abs(tr.position[:, w] - tr.position[0, w]))), 1e-9, 0.0, "max")


def _check_arm_vertical(tr: Trace, p: RobotParams) -> tuple[list[Check], dict[str, float]]:
    sh = tr.axis("shoulder")
    dev = np.abs(tr.position[:, sh] - math.pi / 2.0)
    tipped = np.flatnonzero(dev > 0.01)
    t_tip = float(tr.t[tipped[0]]) if tipped.size else float("nan")
    checks = [
        Check("holds upright for the first second (rad)", float(np.max(dev[tr.t <= 1.0])), 1e-6, 0.0, "max"),
        Check("round-off tips it over within the run (s)", t_tip, tr.t[-1] - 10.0, 0.0, "max"),
        _waist_still(tr),
        *_arm_rest_checks(tr, HANGING),
    ]
    numbers = {"tip_over_time_s": t_tip, "final_shoulder_rad": float(tr.position[-1, sh]),
               "final_elbow_rad": float(tr.position[-1, tr.axis("elbow")])}
    return checks, numbers


def _check_arm_horizontal(tr: Trace, p: RobotParams) -> tuple[list[Check], dict[str, float]]:
    sh = tr.axis("shoulder")
    period = _swing_period(tr.t, tr.position[:, sh], HANGING)
    lowest = float(np.min(tr.position[:, sh]))
    checks = [
        Check("first swing goes past hanging (rad)", lowest, HANGING, 0.0, "max"),
        Check("swings at least twice (period found)", 0.0 if math.isnan(period) else 1.0, 1.0, 0.0, "min"),
        _waist_still(tr),
        *_arm_rest_checks(tr, HANGING),
    ]
    numbers = {"first_swing_period_s": period, "lowest_shoulder_rad": lowest,
               "final_shoulder_rad": float(tr.position[-1, sh]), "final_elbow_rad": float(tr.position[-1, tr.axis("elbow")])}
    return checks, numbers


def _pulse_start(tr: Trace) -> float:
    return min(d.t0 for d in tr.scenario.disturbances)


def _check_arm_pulse(tr: Trace, p: RobotParams) -> tuple[list[Check], dict[str, float]]:
    sh, el = tr.axis("shoulder"), tr.axis("elbow")
    before = tr.t < _pulse_start(tr)
    dev_sh = np.abs(tr.position[:, sh] - HANGING)
    dev_el = np.abs(tr.position[:, el])
    checks = [
        Check("at rest before the pulse (rad)", float(max(dev_sh[before].max(), dev_el[before].max())), 1e-9, 0.0, "max"),
        Check("shoulder deflects (rad)", float(dev_sh.max()), 1e-3, 0.0, "min"),
        Check("elbow deflects (rad)", float(dev_el.max()), 1e-3, 0.0, "min"),
        _waist_still(tr),
        *_arm_rest_checks(tr, HANGING),
    ]
    numbers = {"peak_shoulder_deflection_rad": float(dev_sh.max()), "peak_elbow_deflection_rad": float(dev_el.max())}
    return checks, numbers


def _wheel_force(p: RobotParams, tau_r: float, tau_l: float) -> tuple[float, float]:
    """Thesis eqs. 2.13-2.14 right-hand sides: (force N, torque N*m)."""
    b = p.base
    force = tau_r / (2.0 * b.wheel_radius_right) + tau_l / (2.0 * b.wheel_radius_left)
    torque = b.track * (tau_r / (2.0 * b.wheel_radius_right) - tau_l / (2.0 * b.wheel_radius_left))
    return force, torque


def _open_loop(tr: Trace) -> tuple[float, float]:
    u = tr.scenario.controller.open_loop_torques
    return u.get("tau_r", 0.0), u.get("tau_l", 0.0)


def _check_base_drive(tr: Trace, p: RobotParams) -> tuple[list[Check], dict[str, float]]:
    force, _ = _wheel_force(p, *_open_loop(tr))
    v_inf = force / p.base.linear_friction
    lin, ang = tr.axis("base_linear"), tr.axis("base_angular")
    phi0 = float(tr.position[0, ang])
    v_end = float(tr.velocity[-1, lin])
    x, y = tr.base_xy[:, 0], tr.base_xy[:, 1]
    s = tr.position[:, lin]
    t = tr.t
    tau_v = p.base.mass / p.base.linear_friction
    s_exact = v_inf * (t - tau_v * (1.0 - np.exp(-t / tau_v)))
    along = x * math.cos(phi0) + y * math.sin(phi0)
    across = -x * math.sin(phi0) + y * math.cos(phi0)
    checks = [
        Check("terminal speed = (tau_r/2Rr + tau_l/2Rl)/Cv (m/s)", v_end, v_inf, 1e-3 * abs(v_inf)),
        Check("path length follows the first-order solution (m)", float(np.max(np.abs(s - s_exact))), 1e-6, 0.0, "max"),
        Check("moves along its heading (m, across)", float(np.max(np.abs(across))), 1e-9, 0.0, "max"),
        Check("displacement along heading equals path length (m)", float(np.max(np.abs(along - s))), 1e-9, 0.0, "max"),
        Check("heading unchanged (rad)", float(np.max(np.abs(tr.position[:, ang] - phi0))), 1e-12, 0.0, "max"),
    ]
    numbers = {"terminal_speed_mps": v_end, "analytic_terminal_speed_mps": v_inf, "final_x_m": float(x[-1]),
               "final_y_m": float(y[-1])}
    return checks, numbers


def _check_base_turn(tr: Trace, p: RobotParams) -> tuple[list[Check], dict[str, float]]:
    _, torque = _wheel_force(p, *_open_loop(tr))
    w_inf = torque / p.base.angular_friction
    ang = tr.axis("base_angular")
    w_end = float(tr.velocity[-1, ang])
    checks = [
        Check("terminal turn rate = L(tau_r/2Rr - tau_l/2Rl)/Cw (rad/s)", w_end, w_inf, 1e-3 * abs(w_inf)),
        Check("turns in place (m)", float(np.max(np.hypot(tr.base_xy[:, 0], tr.base_xy[:, 1]))), 1e-9, 0.0, "max"),
        Check("turns counter-clockwise (rad)", float(tr.position[-1, ang] - tr.position[0, ang]), 1.0, 0.0, "min"),
    ]
    numbers = {"terminal_turn_rate_radps": w_end, "analytic_terminal_turn_rate_radps": w_inf,
               "final_heading_rad": float(tr.position[-1, ang])}
    return checks, numbers


def _check_slip_turn(tr: Trace, p: RobotParams) -> tuple[list[Check], dict[str, float]]:
    """Turn in place on the slipping base: breakaway torque and terminal rate from the Coulomb moment.

    Independent numbers: the four wheels' Coulomb moment mu sum N_i |x_i| =
    mu m g (wheelbase/2) for equal front/rear loads (arm hanging on the base
    axis), the B matrix's yaw moment L (tau_r/2Rr - tau_l/2Rl), and below
    breakaway the regularised law's creep bound v_eps atanh(tau/tau*) / (wheelbase/2).
    """
    b = p.base
    mass = b.mass + p.arm.m1 + p.arm.m2 + p.arm.m3
    a = b.wheelbase / 2.0
    coulomb = b.tyre_friction * mass * p.gravity * a
    _, drive = _wheel_force(p, *_open_loop(tr))
    yaw_per_torque = b.track / (2.0 * b.wheel_radius_right) + b.track / (2.0 * b.wheel_radius_left)
    tau_star = coulomb / yaw_per_torque
    w_inf = (drive - coulomb) / b.angular_friction
    ang = tr.axis("base_angular")
    w_end = float(tr.velocity[-1, ang])
    tau_sim = (drive - b.angular_friction * w_end) / yaw_per_torque  # the breakaway torque the run implies
    below = 0.9 * tau_star
    controller = tr.scenario.controller.model_copy(update={"open_loop_torques": {"tau_r": below, "tau_l": -below}})
    creep_run = Simulation(tr.scenario.model_copy(update={"controller": controller})).run()
    creep = float(np.max(np.abs(creep_run.velocity[:, ang])))
    creep_bound = b.slip_speed * math.atanh(0.9) / a
    checks = [
        Check("terminal turn rate = (L(tau_r/2Rr - tau_l/2Rl) - mu m g wheelbase/2)/Cw (rad/s)", w_end, w_inf,
              1e-3 * abs(w_inf)),
        Check("breakaway torque implied by the run = mu m g (wheelbase/2) R/L (N*m)", tau_sim, tau_star, 1e-3 * tau_star),
        Check("at 0.9 of it the base only creeps: yaw rate within v_eps atanh(0.9)/(wheelbase/2) (rad/s)", creep,
              creep_bound, 0.0, "max"),
        Check("turns in place (m)", float(np.max(np.hypot(tr.base_xy[:, 0], tr.base_xy[:, 1]))), 1e-9, 0.0, "max"),
        Check("turns counter-clockwise (rad)", float(tr.position[-1, ang] - tr.position[0, ang]), 1.0, 0.0, "min"),
        _waist_still(tr),
    ]
    numbers = {"breakaway_torque_predicted_Nm": tau_star, "breakaway_torque_simulated_Nm": tau_sim,
               "terminal_turn_rate_radps": w_end, "analytic_terminal_turn_rate_radps": w_inf,
               "creep_rate_at_0.9_radps": creep, "creep_bound_radps": creep_bound}
    return checks, numbers


def _impulse_along_heading(tr: Trace) -> float:
    total = 0.0
    for d in tr.scenario.disturbances:
        width = d.t1 - d.t0
        total += d.magnitude * width if d.kind == "axis" and d.axis == "base_linear" else d.force[0] * width
    return total


def _check_mm(tr: Trace, p: RobotParams) -> tuple[list[Check], dict[str, float]]:
    lin, ang = tr.axis("base_linear"), tr.axis("base_angular")
    s = tr.position[:, lin]
    impulse = _impulse_along_heading(tr)
    expected = impulse / p.base.linear_friction
    tail = _tail(tr)
    checks = [
        Check("base moves (m)", float(np.max(np.abs(s))), 1e-4, 0.0, "min"),
        Check("final base displacement = impulse / Cv (m)", float(s[-1]), expected, 2e-4 + 1e-3 * abs(expected)),
        Check("base at rest at the end (m/s)", float(np.max(np.abs(tr.velocity[tail, lin]))), 1e-4, 0.0, "max"),
        Check("heading unchanged (rad)", float(np.max(np.abs(tr.position[:, ang]))), 1e-9, 0.0, "max"),
        _waist_still(tr),
        *_arm_rest_checks(tr, HANGING),
    ]
    if tr.scenario.disturbances:
        sh, el = tr.axis("shoulder"), tr.axis("elbow")
        before = tr.t < _pulse_start(tr)
        dev = np.abs(_wrap(tr.position[:, sh] - HANGING)) + np.abs(tr.position[:, el])
        checks.insert(0, Check("at rest before the pulse (rad)", float(dev[before].max()), 1e-9, 0.0, "max"))
        checks.append(Check("shoulder/elbow are disturbed (rad)", float(dev.max()), 1e-4, 0.0, "min"))
    numbers = {"max_base_displacement_m": float(np.max(np.abs(s))), "final_base_displacement_m": float(s[-1]),
               "expected_final_displacement_m": expected, "final_shoulder_rad": float(tr.position[-1, tr.axis("shoulder")])}
    return checks, numbers


@dataclass(frozen=True)
class ValidationTest:
    """A named scenario with the label a student sees and its checks."""

    name: str
    title: str
    check: Callable[[Trace, RobotParams], tuple[list[Check], dict[str, float]]]

    def scenario(self) -> Scenario:
        return load_named(self.name)


VALIDATION_TESTS: tuple[ValidationTest, ...] = (
    ValidationTest("v1_arm_vertical", "Arm falls from vertical", _check_arm_vertical),
    ValidationTest("v2_arm_horizontal", "Arm released from horizontal", _check_arm_horizontal),
    ValidationTest("v3_arm_elbow_pulse", "Torque pulse on the elbow", _check_arm_pulse),
    ValidationTest("v4_base_forward", "Both wheels forward (+1/+1 N·m)", _check_base_drive),
    ValidationTest("v5_base_backward", "Both wheels backward at 45°", _check_base_drive),
    ValidationTest("v6_base_turn", "Wheels opposite: turn in place", _check_base_turn),
    ValidationTest("v7_mm_arm_falls", "Falling arm moves the base", _check_mm),
    ValidationTest("v8_mm_push_arm", "Push on the arm link", _check_mm),
    ValidationTest("v9_mm_push_base", "Impulse on the base", _check_mm),
)
"""The thesis's nine tests (the console's buttons, ``mmlab validate``, ``GET /validation-tests``)."""

SLIP_TESTS: tuple[ValidationTest, ...] = (
    ValidationTest("v10_slip_turn", "Turn in place on a slipping base", _check_slip_turn),
)
"""Beside the nine: checks of the slipping base (``base_model: slip``); by name through :func:`get_test`
(``mmlab validate --only v10_slip_turn``, ``POST /sessions/{id}/tests/v10_slip_turn``)."""

ALL_TESTS = VALIDATION_TESTS + SLIP_TESTS


def get_test(name: str) -> ValidationTest:
    """Look a validation test up by name.

    Parameters
    ----------
    name : str
        The test's name (``mmlab validate --only`` takes the same), one of :data:`ALL_TESTS`.

    Returns
    -------
    ValidationTest
        Its scenario, the label a student sees, and its checks.

    Raises
    ------
    KeyError
        No test has that name (the message lists them).
    """
    for test in ALL_TESTS:
        if test.name == name:
            return test
    raise KeyError(f"no validation test {name!r}; known: {', '.join(t.name for t in ALL_TESTS)}")


def run_test(test: ValidationTest, scenario: Scenario | None = None) -> ValidationResult:
    """Run one test (optionally a modified copy of its scenario) and check it.

    Parameters
    ----------
    test : ValidationTest
        The test, for example from :data:`VALIDATION_TESTS` or :func:`get_test`.
    scenario : Scenario or None
        A modified copy of the test's scenario to run instead; None: the test's own.

    Returns
    -------
    ValidationResult
        Each check (value, expected value and tolerance in the quantity's SI unit), the key numbers and the trace.
    """
    sim = Simulation(scenario or test.scenario())
    trace = sim.run()
    checks, numbers = test.check(trace, sim.params)
    return ValidationResult(test.name, test.title, checks, numbers, trace)


def run_all(names: list[str] | None = None) -> list[ValidationResult]:
    """Run the named tests (the nine and the slip base's by default)."""
    tests = ALL_TESTS if not names else tuple(get_test(n) for n in names)
    return [run_test(t) for t in tests]

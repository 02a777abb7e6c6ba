"""The nine verification tests and one closed-loop run, in mmlab and in another engine (MuJoCo or Drake), side by side.

The engine is a plant class run on the same scenario (:data:`ENGINES`):
MuJoCo from the exported MJCF (:mod:`experiments.mujoco_plant`), Drake from
the exported URDF (:mod:`experiments.drake_plant`).

* **Interop inertia** (:func:`interop_effect`): each test run by mmlab with the
  thesis's thin rods and with the interop rod radius the exports use; the key
  numbers must agree within ``INTEROP_RTOL`` (1e-6) relative.
* **Cross-engine** (:func:`crosscheck`): each test run by mmlab and by MuJoCo
  from the exported MJCF (both with the interop radius, so only the engine
  differs); the key numbers must agree within ``ENGINE_RTOL`` (1e-3)
  relative. Read by the same check functions (:mod:`experiments.validation`).
* **Closed loop** (:func:`closed_loop`): the arm under CTP at 1 kHz (zero-order
  hold), the same gains and mmlab's model as the controller's in both; only
  the plant differs. Joint trajectories must agree within ``CLOSED_LOOP_ATOL``.

What MuJoCo cannot express, and what is checked instead:

* The no-side-slip constraint is non-holonomic (not a MuJoCo equality); the
  MJCF base slides freely in the plane. In all nine tests no force acts across
  the heading, so the constraint carries no force: MuJoCo's largest side
  speed is reported per test and must stay below ``SIDE_SPEED_MAX``.
* Test 1's tip-over time is set by round-off at the upright equilibrium
  (about 6e-17 N*m of gravity torque at th2 = pi/2 in floating point, grown
  exponentially), which differs between engines; it is reported, not
  compared. The swing after the tip (period, first minimum) is compared.
* Test 7's final base displacement is zero by momentum balance (no external
  impulse); it is compared absolutely (``ZERO_ATOL``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from experiments.mujoco_plant import MujocoPlant
from experiments.validation import HANGING, VALIDATION_TESTS, ValidationTest, _swing_period
from robot.model import load_model
from robot.params import load_params
from sim.scenario import ControllerSpec, Gains, ReferenceSpec, Scenario, TimingSpec
from sim.simulation import Simulation
from sim.trace import Trace


def _drake_plant() -> type:
    from experiments.drake_plant import DrakePlant

    return DrakePlant


ENGINES: dict[str, Any] = {"mujoco": lambda: MujocoPlant, "drake": _drake_plant}
"""Engine name -> a function returning its plant class (``Plant(scenario).run(controller) -> Trace``)."""
ENGINE_LABELS = {"mujoco": ("MuJoCo", "exported MJCF"), "drake": ("Drake", "MultibodyPlant of the exported URDF")}

ENGINE_RTOL = 1e-3
INTEROP_RTOL = 1e-6
CLOSED_LOOP_ATOL = 1e-6
"""rad."""
ZERO_ATOL = 1e-9
"""m: numbers that are zero by momentum balance."""
SIDE_SPEED_MAX = 1e-9
"""m/s: MuJoCo's largest speed across the heading (the thesis forbids any)."""

KEY_NUMBERS: dict[str, tuple[str, ...]] = {
    "v1_arm_vertical": ("swing_period_s", "lowest_shoulder_rad"),
    "v2_arm_horizontal": ("swing_period_s", "lowest_shoulder_rad"),
    "v3_arm_elbow_pulse": ("peak_shoulder_deflection_rad", "peak_elbow_deflection_rad"),
    "v4_base_forward": ("terminal_speed_mps", "final_x_m"),
    "v5_base_backward": ("terminal_speed_mps", "final_x_m", "final_y_m"),
    "v6_base_turn": ("terminal_turn_rate_radps", "final_heading_rad"),
    "v7_mm_arm_falls": ("max_base_displacement_m", "swing_period_s", "lowest_shoulder_rad"),
    "v8_mm_push_arm": ("final_base_displacement_m", "peak_shoulder_deflection_rad", "peak_elbow_deflection_rad"),
    "v9_mm_push_base": ("final_base_displacement_m", "peak_shoulder_deflection_rad", "peak_elbow_deflection_rad"),
}
"""Per test, the numbers compared relatively."""
ZERO_NUMBERS: dict[str, tuple[str, ...]] = {"v7_mm_arm_falls": ("final_base_displacement_m",)}
REPORTED_ONLY: dict[str, tuple[str, str]] = {
    "v1_arm_vertical": ("tip_over_time_s", "set by round-off at the upright equilibrium, which differs between engines"),
}


@dataclass(frozen=True)
class Comparison:
    """One number from two runs: ``kind`` "rel" (relative tolerance), "abs" or "info" (not compared)."""

    test: str
    number: str
    reference: float
    other: float
    kind: str
    tolerance: float

    @property
    def difference(self) -> float:
        """Relative difference for "rel", absolute otherwise."""
        d = abs(self.other - self.reference)
        return d / abs(self.reference) if self.kind == "rel" else d

    @property
    def passed(self) -> bool:
        if self.kind == "info":
            return True
        return math.isfinite(self.difference) and self.difference <= self.tolerance

    def as_dict(self) -> dict[str, Any]:
        return {"test": self.test, "number": self.number, "reference": self.reference, "other": self.other,
                "kind": self.kind, "difference": self.difference, "tolerance": self.tolerance, "passed": self.passed}


def interop_scenario(scenario: Scenario) -> Scenario:
    """``scenario`` with the rods' radius of the exports (``arm.interop_rod_radius``)."""
    radius = load_params(scenario.params).arm.interop_rod_radius
    return scenario.model_copy(update={"params": {**scenario.params, "arm.rod_radius": radius}})


def swing_period_after_release(t: np.ndarray, shoulder: np.ndarray, moved: float = 0.01) -> float:
    """Time between the first two upward crossings of hanging once the shoulder has moved ``moved`` rad (s).

    Counting from the release keeps the round-off at an upright start (test 1) out of it.
    """
    start = np.flatnonzero(np.abs(shoulder - shoulder[0]) > moved)
    if start.size == 0:
        return float("nan")
    return _swing_period(t[start[0]:], shoulder[start[0]:], HANGING)


def key_numbers(test: ValidationTest, trace: Trace) -> dict[str, float]:
    """The test's own numbers plus the swing and deflection numbers of the arm."""
    _, numbers = test.check(trace, load_params(trace.scenario.params))
    numbers = dict(numbers)
    if "shoulder" in trace.axes:
        sh = trace.position[:, trace.axis("shoulder")]
        el = trace.position[:, trace.axis("elbow")]
        numbers["swing_period_s"] = swing_period_after_release(trace.t, sh)
        numbers.setdefault("lowest_shoulder_rad", float(np.min(sh)))
        numbers.setdefault("peak_shoulder_deflection_rad", float(np.max(np.abs(sh - HANGING))))
        numbers.setdefault("peak_elbow_deflection_rad", float(np.max(np.abs(el))))
    return numbers


def compare(test: str, reference: dict[str, float], other: dict[str, float], rtol: float) -> list[Comparison]:
    """The test's key numbers of two runs."""
    rows = [Comparison(test, n, reference[n], other[n], "rel", rtol) for n in KEY_NUMBERS[test]]
    rows += [Comparison(test, n, reference[n], other[n], "abs", ZERO_ATOL) for n in ZERO_NUMBERS.get(test, ())]
    if test in REPORTED_ONLY:
        n = REPORTED_ONLY[test][0]
        rows.append(Comparison(test, n, reference[n], other[n], "info", math.inf))
    return rows


def _mmlab(test: ValidationTest, scenario: Scenario) -> dict[str, float]:
    trace = Simulation(scenario).run()
    if trace.status != "finished":
        raise RuntimeError(f"{test.name}: mmlab run {trace.status}")
    return key_numbers(test, trace)


def interop_effect(names: list[str] | None = None) -> list[Comparison]:
    """mmlab with the thesis's rods (reference) vs with the interop radius, key numbers of each test."""
    rows: list[Comparison] = []
    for test in _tests(names):
        thesis = _mmlab(test, test.scenario())
        interop = _mmlab(test, interop_scenario(test.scenario()))
        rows += compare(test.name, thesis, interop, INTEROP_RTOL)
    return rows


def crosscheck(names: list[str] | None = None, engine: str = "mujoco") -> tuple[list[Comparison], dict[str, float]]:
    """mmlab (reference) vs the engine, both with the interop radius; also the engine's largest side speed per test."""
    plant = ENGINES[engine]()
    rows: list[Comparison] = []
    side: dict[str, float] = {}
    for test in _tests(names):
        scenario = interop_scenario(test.scenario())
        ours = _mmlab(test, scenario)
        trace = plant(scenario).run()
        rows += compare(test.name, ours, key_numbers(test, trace), ENGINE_RTOL)
        side[test.name] = float(trace.info["max_side_speed_mps"])
    return rows, side


def closed_loop_scenario(kp: float = 400.0, kd: float = 40.0) -> Scenario:
    """The arm under CTP at 1 kHz: min-jerk moves of all three joints (critically damped error, 20 rad/s)."""
    targets = {"waist": 0.6, "shoulder": 0.8, "elbow": -0.7}
    return interop_scenario(Scenario(
        name="crosscheck_ctp_arm",
        model="arm",
        controller=ControllerSpec(kind="ctp_decoupled", gains={a: Gains(kp=kp, kd=kd) for a in targets}),
        reference={a: ReferenceSpec(kind="min_jerk", target=q, t0=0.5, duration=1.5) for a, q in targets.items()},
        timing=TimingSpec(duration=3.0, control="discrete", rate_hz=1000.0),
    ))


def closed_loop(scenario: Scenario | None = None, engine: str = "mujoco") -> dict[str, float]:
    """Run the CTP arm in mmlab and with the engine as the plant; the largest joint difference (rad).

    The engine's run's controller is the same law on mmlab's model:
    ``u = M(q)(r_dd + Kd (r_d - q_d) + Kp (r - q)) + C q_d + G + F q_d``
    (``DynamicsModel.inverse_dynamics``), with the reference mmlab's kernel samples.
    """
    from sim.kernel.signals import reference

    sc = scenario or closed_loop_scenario()
    sim = Simulation(sc)
    ours = sim.run()
    model = load_model(sc.model, load_params(sc.params))
    kp = np.array([sc.controller.gains[a].kp for a in ours.axes])
    kd = np.array([sc.controller.gains[a].kd for a in ours.axes])
    kinds, prm = sim.ref_kinds, sim.ref_params
    r, rd, rdd = (np.zeros(len(ours.axes)) for _ in range(3))

    def ctp(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        reference(kinds, prm, t, r, rd, rdd)
        return model.inverse_dynamics(q, v, rdd + kd * (rd - v) + kp * (r - q))

    theirs = ENGINES[engine]()(sc).run(ctp)
    diff = np.abs(theirs.position - ours.position)
    return {"max_joint_difference_rad": float(diff.max()), "max_tracking_error_rad": float(np.abs(ours.error).max()),
            "largest_move_rad": float(np.abs(ours.position - ours.position[0]).max()), "samples": float(ours.t.size)}


def side_slip_gap(duration: float = 10.0) -> dict[str, float]:
    """Where the missing constraint shows: the base driven and turned at once (tau_r 1.5, tau_l 0.5 N*m).

    mmlab's base follows its heading (a unicycle); MuJoCo's, without the
    no-side-slip constraint, slides sideways. Returns the final positions'
    distance (m) and MuJoCo's largest side speed (m/s).
    """
    sc = Scenario(name="drive_and_turn", model="base",
                  controller=ControllerSpec(kind="none", open_loop_torques={"tau_r": 1.5, "tau_l": 0.5}),
                  timing=TimingSpec(duration=duration, control="discrete", rate_hz=1000.0))
    ours = Simulation(sc).run()
    theirs = MujocoPlant(sc).run()
    return {"final_position_distance_m": float(np.hypot(*(theirs.base_xy[-1] - ours.base_xy[-1]))),
            "max_side_speed_mps": float(theirs.info["max_side_speed_mps"]),
            "turn_rate_difference_radps": float(abs(theirs.velocity[-1, 1] - ours.velocity[-1, 1]))}


def _tests(names: list[str] | None) -> tuple[ValidationTest, ...]:
    from experiments.validation import get_test

    return VALIDATION_TESTS if not names else tuple(get_test(n) for n in names)


def format_table(rows: list[Comparison], title: str, left: str, right: str) -> str:
    """Plain-text table of comparisons."""
    lines = [title, f"{'test':20s} {'number':30s} {left:>16s} {right:>16s} {'difference':>11s}  ok"]
    for c in rows:
        diff = "reported" if c.kind == "info" else f"{c.difference:.2e}" + (" abs" if c.kind == "abs" else "")
        lines.append(f"{c.test:20s} {c.number:30s} {c.reference:16.9g} {c.other:16.9g} {diff:>11s}  "
                     f"{'yes' if c.passed else 'NO'}")
    return "\n".join(lines)


def report(names: list[str] | None = None, with_interop: bool = True, engine: str = "mujoco") -> tuple[str, bool]:
    """The full cross-check against ``engine`` as text, and whether everything agreed."""
    label, source = ENGINE_LABELS[engine]
    parts: list[str] = []
    ok = True
    if with_interop:
        rows = interop_effect(names)
        ok &= all(r.passed for r in rows)
        parts.append(format_table(rows, f"Interop rod radius vs thesis thin rods (mmlab), relative tolerance {INTEROP_RTOL:g}",
                                  "thesis", "interop"))
    rows, side = crosscheck(names, engine)
    ok &= all(r.passed for r in rows)
    parts.append(format_table(rows, f"mmlab vs {label} ({source}), relative tolerance {ENGINE_RTOL:g}", "mmlab", label))
    if side:
        worst = max(side.values())
        ok &= worst <= SIDE_SPEED_MAX
        parts.append(f"No-side-slip (not expressible in {label}): largest side speed in {label} {worst:.2e} m/s "
                     f"(limit {SIDE_SPEED_MAX:g}): the constraint carries no force in these tests")
    if not names and engine == "mujoco":
        gap = side_slip_gap()
        parts.append(f"Outside the nine, driving and turning at once (tau_r 1.5, tau_l 0.5 N*m, 10 s): MuJoCo's base "
                     f"slides sideways up to {gap['max_side_speed_mps']:.3f} m/s and ends {gap['final_position_distance_m']:.3f} m "
                     f"from mmlab's (turn rates equal to {gap['turn_rate_difference_radps']:.1e} rad/s): "
                     "what the missing constraint does")
    for test, (number, why) in REPORTED_ONLY.items():
        if names is None or test in names:
            parts.append(f"{test} {number} reported, not compared: {why}")
    if not names:
        cl = closed_loop(engine=engine)
        ok &= cl["max_joint_difference_rad"] <= CLOSED_LOOP_ATOL
        parts.append(f"Closed loop, arm CTP at 1 kHz (Kp 400, Kd 40, min-jerk moves up to {cl['largest_move_rad']:.2f} rad): "
                     f"largest joint difference mmlab vs {label} {cl['max_joint_difference_rad']:.2e} rad "
                     f"(limit {CLOSED_LOOP_ATOL:g}); largest tracking error {cl['max_tracking_error_rad']:.2e} rad")
    return "\n\n".join(parts) + "\n", ok

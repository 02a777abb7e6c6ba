"""Speed benchmark: real-time factors of the simulator, and the ratio against
the Robotics Toolbox for Python simulating the same arm scenario.

Run with ``mmlab bench`` (``--json`` for one JSON object). The toolbox is an
optional extra (``pip install -e '.[bench]'``); without it the ratio is
reported as null.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from robot.model.axes import ARM_AXES, AXES
from robot.params import load_params
from sim.scenario import Scenario
from sim.simulation import run_scenario

MM_AXES = AXES["mobile_manipulator"]


def wholebody_ctp_scenario(duration: float = 20.0, base_model: str = "no_slip", spinning_wheels: bool = False) -> Scenario:
    """Whole-body CTP of the full robot at 1 kHz, encoder noise on (3 counts); ``base_model="slip"``: on the
    slipping skid-steer base (the controller keeps the no-slip model), with ``spinning_wheels`` its
    longitudinal option (``base.slip_longitudinal``)."""
    gains = {a: {"kp": 400.0, "kd": 40.0} for a in MM_AXES}
    name = "bench_wholebody_ctp" if base_model == "no_slip" else "bench_wholebody_ctp_slip"
    return Scenario.model_validate({
        "name": name + ("_longitudinal" if spinning_wheels else ""),
        "model": "mobile_manipulator", "base_model": base_model,
        "params": {"base.slip_longitudinal": True} if spinning_wheels else {},
        "controller": {"kind": "ctp_wholebody", "gains": gains},
        "reference": {a: {"kind": "min_jerk", "target": 0.5, "t0": 1.0, "duration": 2.0} for a in MM_AXES},
        "sensor": {"kind": "encoder", "noise_counts": 3, "seed": 1},
        "timing": {"duration": duration, "control": "discrete", "rate_hz": 1000.0},
    })


CTP_BY_HAND = "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + friction*qd"
"""The whole-body CTP written as a custom law (docs/custom_law.md)."""


def custom_ctp_scenario(duration: float = 20.0) -> Scenario:
    """:func:`wholebody_ctp_scenario` with its controller written by hand as a custom law."""
    sc = wholebody_ctp_scenario(duration)
    controller = sc.controller.model_copy(update={"kind": "custom", "law": CTP_BY_HAND})
    return sc.model_copy(update={"name": "bench_custom_ctp", "controller": controller})


def law_compile_seconds() -> float:
    """Wall time (s) to check and compile a law never compiled before (a fresh constant in its text, so
    neither this process nor the disk cache has it)."""
    from sim.custom_law.compiler import compile_law

    fresh = f"{CTP_BY_HAND} + 0.0 * {time.time_ns() % 10**9}"
    start = time.perf_counter()
    compile_law(fresh, len(MM_AXES))
    return time.perf_counter() - start


def arm_pd_scenario(duration: float = 20.0, noise: bool = True) -> Scenario:
    """PD on the arm alone at 1 kHz."""
    gains = {a: {"kp": 200.0, "kd": 3.0} for a in ARM_AXES}  # held by the 1 kHz loop over the workspace (sim.stability)
    return Scenario.model_validate({
        "name": "bench_arm_pd", "model": "arm",
        "controller": {"kind": "pd", "gains": gains},
        "reference": {a: {"kind": "min_jerk", "target": 0.5, "t0": 1.0, "duration": 2.0} for a in ARM_AXES},
        "sensor": {"kind": "encoder" if noise else "ideal", "noise_counts": 3, "seed": 1},
        "timing": {"duration": duration, "control": "discrete", "rate_hz": 1000.0},
    })


def realtime_factor(scenario: Scenario, repeats: int = 5) -> tuple[float, Any]:
    """Simulated seconds per wall second (best of ``repeats``, metrics included), after a warm-up."""
    rtf, _, trace = realtime_factors(scenario, repeats)
    return rtf, trace


def realtime_factors(scenario: Scenario, repeats: int = 5) -> tuple[float, float, Any]:
    """(simulated seconds per wall second, per CPU second of this process, last trace); best of ``repeats``
    each, metrics included, after a warm-up. The CPU figure hardly moves when other processes share the
    cores; the wall figure is the one a user sees."""
    trace = run_scenario(scenario)
    trace.metrics()
    best, best_cpu = math.inf, math.inf
    for _ in range(repeats):
        start, cpu = time.perf_counter(), time.process_time()
        trace = run_scenario(scenario)
        trace.metrics()
        best = min(best, time.perf_counter() - start)
        best_cpu = min(best_cpu, time.process_time() - cpu)
    return scenario.timing.duration / best, scenario.timing.duration / max(best_cpu, 1e-9), trace


def wholebody_step_budget(repeats: int = 5, duration: float = 10.0) -> dict[str, float]:
    """CPU nanoseconds per 1 ms step of :func:`wholebody_ctp_scenario` and of its parts, each part by a run with
    it switched off (the difference to the whole): ``sensor`` (ideal instead of the encoder), ``reference``
    (held instead of the minimum-jerk moves), ``control_law`` (no controller); ``plant_rate`` the four RK4
    stages of the plant (a run with two RK4 sub-steps per period less one with one, all three parts off);
    ``recording_and_rest`` what is left: recording, the loop itself, building the run and its metrics."""
    base = wholebody_ctp_scenario(duration).model_dump()

    def ns_per_step(**changes: Any) -> float:
        data = {**base, **changes}
        _, cpu_factor, _ = realtime_factors(Scenario.model_validate(data), repeats)
        return 1e9 / cpu_factor / 1000.0  # rate 1 kHz: 1000 steps per simulated second

    bare = {"sensor": {"kind": "ideal"}, "reference": {}, "controller": {"kind": "none"}}
    total = ns_per_step()
    parts = {
        "sensor": total - ns_per_step(sensor=bare["sensor"]),
        "reference": total - ns_per_step(reference=bare["reference"]),
        "control_law": total - ns_per_step(controller=bare["controller"]),
    }
    rest = ns_per_step(**bare)
    plant = ns_per_step(**bare, timing={**base["timing"], "substeps": 2}) - rest
    return {"total": total, "plant_rate": plant, **parts, "recording_and_rest": rest - plant}


def _toolbox_arm():
    """The same 3-DOF arm as a DHRobot (thesis table 2.1, rods, friction, armature)."""
    from roboticstoolbox import DHRobot, RevoluteDH

    a = load_params().arm
    rods = [
        dict(d=a.d1, a=0.0, alpha=math.pi / 2, m=a.m1, r=[0.0, -a.d1 / 2, 0.0],
             I=[a.m1 * a.d1**2 / 12, 0.0, a.m1 * a.d1**2 / 12, 0, 0, 0]),
        dict(d=0.0, a=a.a2, alpha=0.0, m=a.m2, r=[-a.a2 / 2, 0.0, 0.0], I=[0.0, a.m2 * a.a2**2 / 12, a.m2 * a.a2**2 / 12, 0, 0, 0]),
        dict(d=0.0, a=a.a3, alpha=0.0, m=a.m3, r=[-a.a3 / 2, 0.0, 0.0], I=[0.0, a.m3 * a.a3**2 / 12, a.m3 * a.a3**2 / 12, 0, 0, 0]),
    ]
    links = [RevoluteDH(**rod, B=b, G=1.0, Jm=jm) for rod, b, jm in zip(rods, a.friction, a.armature, strict=True)]
    return DHRobot(links, name="katana3")


def toolbox_arm_pd(scenario: Scenario, duration: float) -> tuple[float, np.ndarray]:
    """The arm PD scenario (ideal sensors) simulated with the toolbox's ``accel``:
    same 1 kHz zero-order hold, same RK4 step. Returns (real-time factor, final state)."""
    from sim.build import encode_references
    from sim.kernel.signals import reference

    robot = _toolbox_arm()
    kp = np.array([scenario.controller.gains[a].kp for a in ARM_AXES])
    kd = np.array([scenario.controller.gains[a].kd for a in ARM_AXES])
    kinds, params = encode_references(scenario, np.zeros(3))
    r, rd, rdd = np.zeros(3), np.zeros(3), np.zeros(3)
    dt = scenario.timing.dt
    q, qd = np.zeros(3), np.zeros(3)

    def f(qq: np.ndarray, vv: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return np.asarray(robot.accel(qq, vv, tau), dtype=float).reshape(3)

    steps = int(round(duration / dt))
    start = time.perf_counter()
    for k in range(steps):
        reference(kinds, params, k * dt, r, rd, rdd)
        tau = kp * (r - q) + kd * (rd - qd)
        a1 = f(q, qd, tau)
        q2, v2 = q + 0.5 * dt * qd, qd + 0.5 * dt * a1
        a2 = f(q2, v2, tau)
        q3, v3 = q + 0.5 * dt * v2, qd + 0.5 * dt * a2
        a3 = f(q3, v3, tau)
        q4, v4 = q + dt * v3, qd + dt * a3
        a4 = f(q4, v4, tau)
        q = q + dt / 6 * (qd + 2 * v2 + 2 * v3 + v4)
        qd = qd + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    wall = time.perf_counter() - start
    return duration / wall, np.concatenate((q, qd))


def run_benchmark(toolbox_seconds: float = 2.0, repeats: int = 5, peers: bool = True,
                  peer_seconds: float = 20.0) -> dict[str, Any]:
    """All figures in one dict. ``machine_baseline_s``: a fixed compiled workload's time in the same run
    (:mod:`experiments.machine_baseline`, best of before and after the runs; it grows with the machine's
    load, not with the code). ``cpu_realtime_factor_*``: the same runs per CPU second. ``peers``
    (with ``peers``): mmlab, MuJoCo and Drake on one CTP arm run of ``peer_seconds`` s
    (:func:`experiments.peer_bench.run_peers`, ``repeats`` interleaved rounds)."""
    from experiments.machine_baseline import machine_baseline

    baseline = machine_baseline(1)
    if peers:
        from experiments.peer_bench import run_peers

        peer_figures = run_peers(duration=peer_seconds, rounds=repeats)
    rtf_wb, cpu_wb, wb_trace = realtime_factors(wholebody_ctp_scenario(), repeats)
    rtf_slip, cpu_slip, slip_trace = realtime_factors(wholebody_ctp_scenario(base_model="slip"), repeats)
    rtf_spin, cpu_spin, spin_trace = realtime_factors(wholebody_ctp_scenario(base_model="slip", spinning_wheels=True), repeats)
    rtf_arm, cpu_arm, arm_trace = realtime_factors(arm_pd_scenario(), repeats)
    rtf_custom, cpu_custom, custom_trace = realtime_factors(custom_ctp_scenario(), repeats)
    result: dict[str, Any] = {
        "realtime_factor_custom_ctp": rtf_custom,
        "cpu_realtime_factor_custom_ctp": cpu_custom,
        "custom_ctp_vs_builtin": cpu_custom / cpu_wb,
        "status_custom_ctp": custom_trace.status,
        "custom_law_compile_s": law_compile_seconds(),
        "realtime_factor_wholebody_ctp": rtf_wb,
        "realtime_factor_wholebody_ctp_slip": rtf_slip,
        "realtime_factor_wholebody_ctp_slip_longitudinal": rtf_spin,
        "realtime_factor_arm_pd": rtf_arm,
        "cpu_realtime_factor_wholebody_ctp": cpu_wb,
        "cpu_realtime_factor_wholebody_ctp_slip": cpu_slip,
        "cpu_realtime_factor_wholebody_ctp_slip_longitudinal": cpu_spin,
        "cpu_realtime_factor_arm_pd": cpu_arm,
        "speedup_vs_roboticstoolbox": None,
        "status_wholebody_ctp": wb_trace.status,
        "status_wholebody_ctp_slip": slip_trace.status,
        "status_wholebody_ctp_slip_longitudinal": spin_trace.status,
        "status_arm_pd": arm_trace.status,
        "wholebody_ctp_step_budget_ns": wholebody_step_budget(repeats),
        "machine_baseline_s": min(baseline, machine_baseline(1)),
    }
    if peers:
        result["peers"] = peer_figures
    try:
        import roboticstoolbox  # noqa: F401
    except ImportError:
        result["roboticstoolbox"] = "not installed (pip install -e '.[bench]')"
        return result
    ideal = arm_pd_scenario(duration=toolbox_seconds, noise=False)
    rtf_ours, trace = realtime_factor(ideal, repeats)
    rtf_tb, final_tb = toolbox_arm_pd(ideal, toolbox_seconds)
    ours_final = np.concatenate((trace.position[-1], trace.velocity[-1]))
    result.update({
        "realtime_factor_arm_pd_ideal": rtf_ours,
        "realtime_factor_roboticstoolbox_arm_pd_ideal": rtf_tb,
        "speedup_vs_roboticstoolbox": rtf_ours / rtf_tb,
        "max_state_difference_vs_roboticstoolbox": float(np.max(np.abs(ours_final - final_tb))),
        "toolbox_simulated_seconds": toolbox_seconds,
    })
    return result

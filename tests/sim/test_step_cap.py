"""The adaptive ROS2 loop's step cap per call: a bounded call, resumed exactly where one call would be."""

from __future__ import annotations

import numpy as np

from sim.scenario import Scenario
from sim.simulation import Simulation


def _arm(kp: float = 100.0, **timing: object) -> Scenario:
    return Scenario.model_validate({
        "name": "cap", "model": "arm",
        "controller": {"kind": "pd", "gains": {"shoulder": {"kp": kp, "kd": kp / 20}, "elbow": {"kp": kp / 2, "kd": kp / 50}}},
        "reference": {"shoulder": {"kind": "step", "target": 0.5, "t0": 0.05}},
        "timing": {"duration": 0.3, "rate_hz": 1000.0, "control": "continuous", "integrator": "ros2", **timing}})


def test_capped_calls_resume_to_the_same_run_bit_for_bit() -> None:
    scenario = _arm()
    whole = Simulation(scenario)
    reference = whole.advance(scenario.timing.n_steps)
    capped = Simulation(scenario)
    rows, calls, cap = [], 0, 25
    while capped.step_index < scenario.timing.n_steps and calls < 10_000:
        before = capped.step_index
        out = capped.advance(scenario.timing.n_steps - capped.step_index, max_steps=cap)
        calls += 1
        assert capped.status == "running"
        assert capped.step_index - before == out["t"].shape[0] - 1  # the last row written is the new state
        cap = 25 if capped.step_index > before else 2 * cap  # a period needing more steps than the cap: more
        rows.append(out["y"][1:] if rows else out["y"])
    y = np.concatenate(rows)
    assert calls > 5  # the cap did cut the run
    assert y.shape == reference["y"].shape
    assert np.array_equal(y, reference["y"])
    assert capped.t == whole.t and np.array_equal(capped.y, whole.y)


def test_a_period_longer_than_the_cap_makes_no_progress_and_keeps_the_state() -> None:
    scenario = _arm(kp=1e7, rtol=1e-10, atol=1e-14)  # stiff and tight: thousands of steps per 1 ms period
    sim = Simulation(scenario)
    y0 = sim.y.copy()
    out = sim.advance(10, max_steps=1)
    assert out["t"].shape[0] == 1 and sim.step_index == 0 and sim.t == 0.0
    assert np.array_equal(sim.y, y0) and sim.status == "running"
    assert sim._stats[1] + sim._stats[2] >= 1  # the work it did is counted

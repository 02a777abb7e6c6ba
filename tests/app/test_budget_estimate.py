"""The up-front CPU estimate of a run, branch by branch, from numbers counted here: integrator steps are
periods x substeps for the discrete loop and for Radau, one per period for the adaptive ROS2 (whatever the
sub-steps), each costed at its integrator's cheapest step."""

from __future__ import annotations

import pytest

from app.lab.budget import STEP_CPU_S, OverBudgetError, check_up_front, estimate_cpu_s, integrator_steps
from sim.scenario import Scenario

PERIODS, SUBSTEPS = 1000, 7
"""2 s at 500 Hz."""


def _scenario(control: str, integrator: str) -> Scenario:
    return Scenario.model_validate({"name": "budget", "model": "arm", "timing": {
        "duration": 2.0, "rate_hz": 500.0, "substeps": SUBSTEPS, "control": control, "integrator": integrator}})


@pytest.mark.parametrize(("control", "integrator", "steps", "cost"), [
    ("discrete", "radau", PERIODS * SUBSTEPS, STEP_CPU_S["discrete"]),
    ("discrete", "ros2", PERIODS * SUBSTEPS, STEP_CPU_S["discrete"]),  # the integrator field is unused when discrete
    ("continuous", "radau", PERIODS * SUBSTEPS, STEP_CPU_S["radau"]),
    ("continuous", "ros2", PERIODS, STEP_CPU_S["ros2"]),
])
def test_each_branch_counts_its_steps_and_costs_them(control: str, integrator: str, steps: int, cost: float) -> None:
    scenario = _scenario(control, integrator)
    assert integrator_steps(scenario) == steps
    assert estimate_cpu_s(scenario) == pytest.approx(steps * cost, rel=1e-12)
    assert estimate_cpu_s(scenario, simulated_s=0.5) == pytest.approx(steps * cost / 4, rel=1e-3)


def test_the_check_refuses_over_the_limit_and_passes_under_it() -> None:
    scenario = _scenario("continuous", "radau")  # 7000 Radau steps, at least 0.056 CPU s
    check_up_front(scenario, 0.06)  # the answer that must pass
    with pytest.raises(OverBudgetError, match=r"timing\.duration"):
        check_up_front(scenario, 0.05)
    check_up_front(_scenario("continuous", "ros2"), 0.004)  # 1000 ROS2 steps: at least 0.003 CPU s
    with pytest.raises(OverBudgetError):
        check_up_front(_scenario("continuous", "ros2"), 0.002)

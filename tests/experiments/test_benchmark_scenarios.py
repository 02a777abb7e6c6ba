"""The benchmark's scenarios are sane runs, and the toolbox comparison simulates the same arm."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.benchmark import arm_pd_scenario, toolbox_arm_pd, wholebody_ctp_scenario
from sim.simulation import run_scenario


def _spinning(duration: float):  # the slip figure's plant with spinning wheels
    return wholebody_ctp_scenario(duration, base_model="slip", spinning_wheels=True)


@pytest.mark.parametrize("make", [wholebody_ctp_scenario, arm_pd_scenario, _spinning])
def test_benchmark_scenarios_track_without_diverging(make) -> None:
    trace = run_scenario(make(duration=5.0))
    assert trace.status == "finished"
    # min-jerk moves of 0.5 end at t = 3 s; two seconds later every axis is near its target
    assert float(np.max(np.abs(trace.error[-1]))) < 0.05


def test_toolbox_simulates_the_same_arm() -> None:
    """roboticstoolbox-python (in the test extra) is a second implementation of the arm's dynamics."""
    scenario = arm_pd_scenario(duration=1.0, noise=False)
    _, final = toolbox_arm_pd(scenario, 1.0)
    trace = run_scenario(scenario)
    ours = np.concatenate((trace.position[-1], trace.velocity[-1]))
    assert np.max(np.abs(ours - final)) < 1e-9

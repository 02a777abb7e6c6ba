"""The batch tuner runs the same scheme as the full simulator: same ITAE to 1e-9 relative."""

from __future__ import annotations

import numpy as np
import pytest

from sim.batch import AxisTuningProblem, evaluate_gains
from sim.scenario import ReferenceSpec, Scenario
from sim.simulation import run_scenario

ARM = ("waist", "shoulder", "elbow")
BASE = ("base_linear", "base_angular")
REFS = {"pd": ReferenceSpec(kind="step", target=1.0, t0=1.0), "ctp": ReferenceSpec(kind="exponential", target=1.0, t0=1.0, tau=0.1)}


def _scalar_itae(model: str, axis: str, controller: str, kp: float, kd: float, noise: bool, duration: float) -> float:
    axes = ARM if model == "arm" else BASE
    scenario = Scenario.model_validate({
        "model": model,
        "controller": {"kind": "pd" if controller == "pd" else "ctp_decoupled", "gains": {axis: {"kp": kp, "kd": kd}}},
        "reference": {axis: REFS[controller].model_dump()},
        "locked": [a for a in axes if a != axis],
        "sensor": {"kind": "encoder" if noise else "ideal", "noise_counts": 3, "seed": 11},
        "timing": {"duration": duration, "control": "continuous", "rate_hz": 1000.0},
    })
    trace = run_scenario(scenario)
    assert trace.status == "finished"
    return trace.metrics()["axes"][axis]["itae"]


@pytest.mark.parametrize(("model", "axis"), [("arm", "waist"), ("arm", "shoulder"), ("arm", "elbow"), ("base", "base_angular"),
                                             ("base", "base_linear")])
@pytest.mark.parametrize("controller", ["pd", "ctp"])
def test_batch_itae_equals_the_scalar_simulator(model: str, axis: str, controller: str) -> None:
    rng = np.random.default_rng(hash((axis, controller)) % 2**32)
    kp = rng.uniform(10.0, 100_000.0, size=3)
    kd = rng.uniform(1.0, 100_000.0, size=3)
    duration = 3.0
    for noise in (False, True):
        problem = AxisTuningProblem(model, axis, controller, REFS[controller], duration=duration,
                                    noise_counts=3 if noise else 0, seed=11)
        batch = evaluate_gains(problem, kp, kd)
        for j in range(3):
            scalar = _scalar_itae(model, axis, controller, float(kp[j]), float(kd[j]), noise, duration)
            assert batch[j, 4] == 0.0
            assert abs(batch[j, 0] - scalar) <= 1e-9 * abs(scalar), (noise, kp[j], kd[j], batch[j, 0], scalar)

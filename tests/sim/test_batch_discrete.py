"""The discrete batch simulator (the fair protocol's tuner) against the full simulator, run by run."""

from __future__ import annotations

import numpy as np
import pytest

from sim.batch import AxisTuningProblem, evaluate_gains
from sim.scenario import ReferenceSpec, Scenario
from sim.simulation import run_scenario

EXP = {"kind": "exponential", "start": 0.0, "target": 1.0, "t0": 1.0, "tau": 0.1}
CASES = [  # axis, model, controller, reading, noise counts, kp, kd, relative tolerance
    ("shoulder", "arm", "pd", "ideal", 0, 2000.0, 60.0, 1e-9),
    ("waist", "arm", "ctp", "difference_quotient", 3, 400.0, 40.0, 1e-9),
    ("shoulder", "arm", "pd", "position_only", 3, 200.0, 10.0, 1e-9),
    ("base_angular", "base", "ctp", "robot", 3, 100.0, 20.0, 1e-9),
    ("base_linear", "base", "pd", "position_only", 3, 300.0, 50.0, 1e-9),
    # sampled arm readings: equal until a quantised sample rounds one count the other way
    ("elbow", "arm", "ctp", "robot", 3, 2000.0, 60.0, 5e-3),
]


@pytest.mark.parametrize(("axis", "model", "controller", "reading", "counts", "kp", "kd", "rtol"), CASES)
def test_discrete_batch_equals_the_full_simulator(axis, model, controller, reading, counts, kp, kd, rtol) -> None:
    axes = ("waist", "shoulder", "elbow") if model == "arm" else ("base_linear", "base_angular")
    sensor = {"kind": "ideal"} if reading == "ideal" else {"kind": "encoder", "noise_counts": counts, "seed": 7,
                                                          "reading": reading}
    tr = run_scenario(Scenario.model_validate({
        "model": model, "controller": {"kind": "pd" if controller == "pd" else "ctp_decoupled",
                                       "gains": {axis: {"kp": kp, "kd": kd}}, "robot_torque_limits": True},
        "reference": {axis: EXP}, "locked": [a for a in axes if a != axis], "sensor": sensor,
        "timing": {"duration": 5.0, "control": "discrete", "rate_hz": 1000.0},
    }))
    problem = AxisTuningProblem(model, axis, controller, ReferenceSpec.model_validate(EXP), duration=5.0,
                                noise_counts=counts, seed=7, control="discrete", robot_torque_limits=True,
                                reading=reading)
    row = evaluate_gains(problem, np.array([kp]), np.array([kd]))[0]
    m = tr.metrics()["axes"][axis]
    assert row[4] == 0.0 and tr.status == "finished"
    assert row[0] == pytest.approx(m["itae"], rel=rtol)
    assert row[1] == pytest.approx(m["iae"], rel=rtol)

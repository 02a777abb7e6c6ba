"""Tuning runs of a custom control law: one axis's (Kp, Kd) candidates, each a whole-model discrete run.

The batch simulator (:mod:`sim.batch`) knows the built-in PD and CTP only; a custom law
(:mod:`sim.custom_law`) is run by the full simulator instead: the axis's model with the other axes
locked at zero (the batch's tuning configuration), the law's ``kp``, ``kd`` of the tuned axis set to
the candidate, the same reference, rate, sensor reading, noise and torque limits as the problem says.
Rows have :func:`sim.batch.evaluate_gains`'s layout, so the tuner (:mod:`experiments.tuning`) treats
both alike. One run per candidate: about a hundred times the batch's cost (the sweep limits say so).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from robot.model.axes import AXES
from sim.scenario import Scenario

if TYPE_CHECKING:
    from sim.batch import AxisTuningProblem


def law_scenario(problem: AxisTuningProblem, kp: float, kd: float) -> Scenario:
    """The run of one candidate: ``problem``'s axis alone under its custom law (``problem.law``)."""
    if problem.law is None:
        raise ValueError("law: a custom-law tuning problem needs the law's text")
    if problem.locked is not None and any(problem.locked):
        raise ValueError("locked: a custom law is tuned with the other axes held at zero")
    model = problem.model_name
    sensor: dict[str, Any] = {"kind": "ideal"}
    if problem.reading != "ideal":
        sensor = {"kind": "encoder", "noise_counts": problem.noise_counts, "seed": problem.seed,
                  "reading": problem.reading}
    return Scenario.model_validate({
        "name": f"tune_{problem.axis}_custom", "model": model,
        "controller": {"kind": "custom", "law": problem.law, "gains": {problem.axis: {"kp": kp, "kd": kd}},
                       "robot_torque_limits": problem.robot_torque_limits, "model_scale": problem.model_scale},
        "reference": {problem.axis: problem.reference.model_dump()},
        "locked": [a for a in AXES[model] if a != problem.axis], "sensor": sensor,
        "timing": {"duration": problem.duration, "control": "discrete", "rate_hz": problem.rate_hz}})


def evaluate_law_gains(problem: AxisTuningProblem, kp: np.ndarray, kd: np.ndarray) -> np.ndarray:
    """Rows ``[itae, iae, ise, final_error, diverged, t_fail, late_peak]`` (see
    :func:`sim.batch.evaluate_gains`) of each candidate under ``problem.law``: ``diverged`` 1.0 when the
    run diverged or the law gave a non-finite torque, :data:`sim.batch.REJECTED` when the axis's commanded
    generalized force broke ``problem.command_bound`` times its limit at t >= ``problem.settled_after``."""
    from sim.batch import REJECTED, ROWS, axis_force_limit
    from sim.build import model_and_tree
    from sim.simulation import run_scenario

    model, tree = model_and_tree(problem.model_name)
    i = AXES[problem.model_name].index(problem.axis)
    bound = np.inf
    if problem.robot_torque_limits and np.isfinite(problem.command_bound):
        bound = problem.command_bound * axis_force_limit(problem.model_name, problem.axis, model)
    B_row = tree.input_matrix[i]
    out = np.zeros((kp.shape[0], ROWS))
    for c in range(kp.shape[0]):
        trace = run_scenario(law_scenario(problem, float(kp[c]), float(kd[c])))
        if trace.status != "finished":
            out[c] = (np.inf, np.inf, np.inf, np.nan, 1.0, trace.t_fail or 0.0, 0.0)
            continue
        m = trace.metrics()["axes"][problem.axis]
        late = trace.t >= problem.settled_after
        commanded = trace.commanded @ B_row if trace.commanded is not None else trace.generalized_force[:, i]
        peak = float(np.max(np.abs(commanded[late]))) if late.any() else 0.0
        out[c] = (m["itae"], m["iae"], m["ise"], m["final_error"], REJECTED if peak > bound else 0.0, 0.0, peak)
    return out

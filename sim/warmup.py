"""Compile (or load from numba's disk cache) every simulation entry point before the first request.

A cold cache takes about a minute per entry point on a small machine (the discrete loop the most);
a request that triggered that compile would hang for as long. :func:`compile_kernel` runs one tiny
case through each entry point — discrete, the two continuous integrators, both one-axis batches, the
discrete loop of custom laws, the control law called from Python (the hardware loop, a custom run's
agreement with the built-in laws) —
so the server starts with all of them ready. With a warm cache it takes about a second.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from sim.scenario import ReferenceSpec, Scenario

TINY: dict[str, dict[str, object]] = {
    "discrete": {"control": "discrete"},
    "continuous radau": {"control": "continuous", "integrator": "radau"},
    "continuous ros2": {"control": "continuous", "integrator": "ros2"},
}
"""The timing of each whole-robot entry point's tiny case (10 ms of the arm)."""


def _run(timing: dict[str, object], controller: dict[str, object] | None = None) -> None:
    from sim.simulation import run_scenario

    run_scenario(Scenario.model_validate({"name": "warm-up", "model": "arm", "timing": {"duration": 0.01, **timing},
                                          "controller": controller or {}}))


def _batch(control: str) -> None:
    from sim.batch import AxisTuningProblem, evaluate_gains

    problem = AxisTuningProblem("arm", "elbow", "pd", ReferenceSpec(kind="step", target=0.1), duration=0.01,
                                control=control)
    evaluate_gains(problem, np.array([10.0]), np.array([1.0]))


def entry_points() -> dict[str, Callable[[], None]]:
    """Name -> a call that runs that entry point once (tiny)."""
    calls: dict[str, Callable[[], None]] = {name: (lambda t=timing: _run(t)) for name, timing in TINY.items()}
    calls["axis batch continuous"] = lambda: _batch("continuous")
    calls["axis batch discrete"] = lambda: _batch("discrete")
    calls["discrete custom law"] = lambda: _run({"control": "discrete"}, {"kind": "custom", "law": "tau = kp*e"})
    calls["control law from Python"] = _law_from_python
    return calls


def _law_from_python() -> None:
    """:func:`sim.kernel.control_call.control_once` with a custom law and with the built-in ones."""
    from sim.custom_law.agreement import law_agreement
    from sim.simulation import run_scenario

    scenario = Scenario.model_validate({"name": "warm-up", "model": "arm", "timing": {"duration": 0.01},
                                        "controller": {"kind": "custom", "law": "tau = kp*e"}})
    law_agreement(scenario, run_scenario(scenario), samples=2)


def compile_kernel(report: Callable[[str], None] | None = None) -> dict[str, float]:
    """Run every entry point once; returns the seconds each took (compile or cache load included)."""
    seconds: dict[str, float] = {}
    for name, call in entry_points().items():
        started = time.perf_counter()
        call()
        seconds[name] = time.perf_counter() - started
        if report is not None:
            report(f"{name}: {seconds[name]:.1f} s")
    return seconds

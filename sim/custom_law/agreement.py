"""How far a custom law's torque is from a built-in law's on the states of a run.

For states sampled from a finished run of a custom law (the run's positions, velocities and references at
evenly spaced samples), both laws are evaluated by the kernel's own control function
(:func:`sim.kernel.control_call.control_once`) with the run's gains, controller model and limits; the
measure is the largest difference of their commanded actuator torques over the largest built-in torque
(at least 1 N*m). A law written to be the built-in gives round-off (about 1e-15); any other law does not.
"""

from __future__ import annotations

import numpy as np

from sim.build import controller_arrays, encode_references, plant_model_and_tree
from sim.custom_law.compiler import compile_law
from sim.kernel.control_call import ControlSignals, control_once
from sim.kernel.signals import reference_axis
from sim.scenario import Scenario
from sim.trace import Trace

SAMPLES = 64
"""States sampled from a run."""
BUILT_IN = ("pd", "ctp_decoupled", "ctp_wholebody")
"""The built-in laws a custom law is compared with."""


def sample_rows(n_rows: int, samples: int = SAMPLES) -> np.ndarray:
    """Indices of ``samples`` evenly spaced rows of a run of ``n_rows`` (all of them when fewer)."""
    return np.unique(np.linspace(0, n_rows - 1, min(samples, n_rows)).round().astype(int))


def law_agreement(scenario: Scenario, trace: Trace, against: tuple[str, ...] = BUILT_IN,
                  samples: int = SAMPLES) -> dict[str, float | None]:
    """Per built-in kind of ``against``: max |u_law - u_builtin| / max(1, max |u_builtin|) (commanded actuator
    torques, before saturation) over ``samples`` states of ``trace``, a run of ``scenario``'s custom law;
    None when the law's torque was not finite at one of them (nothing to compare)."""
    spec = scenario.controller
    if spec.kind != "custom" or spec.law is None:
        raise ValueError("controller: the agreement is measured for a custom law's run")
    n, nu = len(trace.axes), len(trace.actuators)
    law = compile_law(spec.law, n)
    _, plant = plant_model_and_tree(scenario)
    rows = sample_rows(trace.t.size, samples)
    kinds, params = encode_references(scenario, trace.position[0])
    buffers = ControlSignals(n, nu)
    ctrls = {"custom": controller_arrays(scenario, plant, spec)}
    for kind in against:
        ctrls[kind] = controller_arrays(scenario, plant, spec.model_copy(update={"kind": kind, "law": None}))
    packed = {kind: (c.as_tuple(), c.workspaces()) for kind, c in ctrls.items()}
    worst: dict[str, float | None] = dict.fromkeys(against, 0.0)
    for k in rows:
        t = float(trace.t[k])
        rdd = np.array([reference_axis(int(kinds[i]), params[i], t)[2] for i in range(n)])
        state = (t, trace.position[k], trace.velocity[k], trace.reference[k], trace.reference_velocity[k], rdd)
        _, _, mine, ok = control_once(*packed["custom"], buffers, *state, law.function, law.needs)
        if not ok:
            return dict.fromkeys(against, None)
        for kind in against:
            _, _, theirs, _ = control_once(*packed[kind], buffers, *state)
            scale = max(1.0, float(np.max(np.abs(theirs))))
            worst[kind] = max(float(worst[kind] or 0.0), float(np.max(np.abs(mine - theirs))) / scale)
    return worst

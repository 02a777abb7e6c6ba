"""A scenario's discrete sensor applied to a given state series: what the controller would have measured.

For checks of a velocity estimator (``SensorSpec.velocity_filter_hz``): the same compiled code as the
loop (:func:`sim.kernel.sensors.measure_series`), the same noise draws as a run of the scenario.
"""

from __future__ import annotations

import numpy as np

from sim.build import plant_model_and_tree, sensor_memory, sensor_setup
from sim.kernel.sensors import measure_series
from sim.scenario import Scenario
from sim.simulation import Simulation


def sensor_readings(scenario: Scenario, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(measured positions, measured velocities), each (N, nv), of the state rows ``states`` (N, >= 2 nv:
    positions then velocities, one row per control period from t = 0) under ``scenario``'s sensor
    (discrete control)."""
    if scenario.timing.control != "discrete":
        raise ValueError("timing.control: sensor readings of a state series need 'discrete' control")
    model, tree = plant_model_and_tree(scenario)
    params = model.params
    mode, quantum = sensor_setup(scenario, params)
    nv = quantum.shape[0]
    states = np.ascontiguousarray(states, dtype=float)
    if states.ndim != 2 or states.shape[1] < 2 * nv:
        raise ValueError(f"states: need rows of at least {2 * nv} entries (positions, velocities)")
    noise = np.ascontiguousarray(Simulation(scenario)._noise_rows(0, states.shape[0]))
    memory = sensor_memory(scenario, params)
    pm = np.zeros((states.shape[0], nv))
    vm = np.zeros((states.shape[0], nv))
    measure_series(mode, quantum, noise, scenario.timing.dt, int(tree.has_base), memory, states, pm, vm)
    return pm, vm

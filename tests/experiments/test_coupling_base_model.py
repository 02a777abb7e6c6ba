"""The arm-base coupling studies on either base model: reproduce's coupled manoeuvre takes the plant's base."""

from __future__ import annotations

import numpy as np

from experiments.reproduce import coupled_scenario
from sim.simulation import Simulation


def test_the_coupled_manoeuvre_runs_on_either_base() -> None:
    """On the no-slip plant the base never slides sideways; on the slipping one its turn slides the wheels
    (the lateral velocity, the slip plant's extra state, is non-zero); the CTP keeps the no-slip model."""
    lateral = {}
    for name in ("no_slip", "slip"):
        scenario = coupled_scenario("ctp_decoupled", duration=3.0, base_model=name)
        assert scenario.base_model == name and scenario.controller.kind == "ctp_decoupled"
        sim = Simulation(scenario)
        out = sim.advance(scenario.timing.n_steps)
        n = len(scenario.axes())
        y = out["y"]
        lateral[name] = float(np.max(np.abs(y[:, 2 * n + 2]))) if y.shape[1] > 2 * n + 2 else 0.0
    assert lateral["no_slip"] == 0.0 and lateral["slip"] > 1e-3
    assert coupled_scenario("pd").base_model is None  # default: the parameter file's base

"""A student's control law on a coupled manoeuvre, against the built-in PD on equal terms.

The run is the coupling study's (:func:`experiments.coupling_study.scenario`, sensor case ``ideal``): the
manoeuvre's references, initial pose, payload and duration, discrete control at 1 kHz, every actuator
saturating at the robot's limits (:func:`sim.build.robot_torque_limits` of the params file, read at run
time). The law runs with the study's CTP gains on every axis (Kp, Kd = :data:`CTP_POLES`); PD runs with the
study's PD gains (the same poles on each axis's own inertia, :func:`experiments.coupling_study.pd_gains`),
and with the law's own gains; the better of the two is PD's bar (:func:`pd_baseline`), so neither gains meant
for the other nor a law that is PD with other gains passes for a better law. Lab 5's last step compares the
runs' ITAE summed over the axes.
"""

from __future__ import annotations

import json
from functools import lru_cache
from typing import Any

from experiments.coupling_manoeuvres import manoeuvres
from experiments.coupling_study import scenario as study_scenario
from robot.params import load_params
from sim.scenario import Scenario
from sim.simulation import run_scenario

LAB_MANOEUVRE = "turn_traction_arm_swing"
"""The manoeuvre of lab 5's last step: the base turning at the traction limit in the middle of a shoulder swing,
a payload aboard (the study's largest coupling)."""


def manoeuvre_names() -> list[str]:
    """The coupling manoeuvres a lab step may name."""
    return list(manoeuvres())


def manoeuvre_scenario(name: str, controller: str = "pd", law: str | None = None) -> Scenario:
    """The coupling study's run of manoeuvre ``name`` (ideal sensor, the robot's limits) under ``controller``
    (``custom``: ``law`` with the CTP gains); ValueError naming an unknown manoeuvre."""
    found = manoeuvres()
    if name not in found:
        raise ValueError(f"manoeuvre: no coupling manoeuvre '{name}'; choose from {', '.join(found)}")
    if controller == "custom":
        base = study_scenario(found[name], "ctp_wholebody", "ideal", 0, None)
        spec = base.controller.model_copy(update={"kind": "custom", "law": law})
        return Scenario.model_validate({**base.model_dump(), "name": f"lab_{name}_custom",
                                        "controller": spec.model_dump()})
    return study_scenario(found[name], controller, "ideal", 0, None)


def total_itae(metrics: dict[str, dict[str, Any]]) -> float:
    """ITAE summed over the axes (rad*s^2 and m*s^2 added, as the coupling study's totals)."""
    return float(sum(float(m["itae"]) for m in metrics.values()))


def pd_at_law_gains(name: str) -> Scenario:
    """PD on manoeuvre ``name`` with the law's gains (the CTP poles as PD gains, N*m/rad and N*m*s/rad)."""
    law_run = manoeuvre_scenario(name, "custom", "tau = kp*e")
    spec = law_run.controller.model_copy(update={"kind": "pd", "law": None})
    return Scenario.model_validate({**law_run.model_dump(), "name": f"lab_{name}_pd_law_gains",
                                    "controller": spec.model_dump()})


def _total(scenario: Scenario) -> float:
    trace = run_scenario(scenario)
    if trace.status != "finished":
        raise RuntimeError(f"the run {scenario.name} {trace.status}")
    return total_itae(trace.metrics()["axes"])


@lru_cache(maxsize=16)
def _pd_baseline(name: str, params_key: str) -> dict[str, float]:
    study, law_gains = _total(manoeuvre_scenario(name, "pd")), _total(pd_at_law_gains(name))
    return {"study_gains": study, "law_gains": law_gains, "best": min(study, law_gains)}


def pd_baseline(name: str) -> dict[str, float]:
    """PD's total ITAE on manoeuvre ``name``: with the coupling study's PD gains (``study_gains``), with the
    law's gains (``law_gains``; so PD written as a law ties it) and the better of the two (``best``), the bar a
    student's law must beat. Two runs, kept per params file."""
    return _pd_baseline(name, json.dumps(load_params().model_dump(), sort_keys=True))

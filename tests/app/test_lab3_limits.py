"""Lab 3's actuator-limits step on a live session: under the robot's own peak torques (params file) every
arm actuator saturates at the step; with the elbow's light damping (Kp 50, Kd 2) decoupled CTP does not
recover and the step's check fails; with the elbow critically damped (Kd 14) it passes, and its bound is
PD's ITAE under the same limits (PD run here, not typed)."""

from __future__ import annotations

from typing import Any

import pytest

from app.lab.labs import apply_setup, evaluate, shipped_labs
from app.lab.session import LiveSession
from app.lab.session_manager import SessionManager
from robot.params import load_params
from sim.simulation import run_scenario

LAB = shipped_labs()["pd-vs-ctp"]
STEP = LAB.steps[-1]


@pytest.fixture
def session() -> LiveSession:
    return SessionManager(None).create(owner="lab3")


def _run(session: LiveSession, elbow_kd: float, controller: str = "ctp_decoupled") -> dict[str, Any]:
    apply_setup(session, STEP.setup)
    scenario = session.scenario.model_copy(deep=True)
    scenario.controller.kind = controller
    scenario.controller.gains["elbow"] = scenario.controller.gains["elbow"].model_copy(update={"kd": elbow_kd})
    session.load(scenario)
    session.advance_now(scenario.timing.duration)
    return session.results[-1]


def test_the_setup_saturates_at_the_robot_limits(session: LiveSession) -> None:
    apply_setup(session, STEP.setup)
    sc = session.scenario
    assert sc.controller.robot_torque_limits and sc.controller.kind == "ctp_decoupled" and sc.sensor.kind == "ideal"
    assert sc.controller.gains["elbow"].kd == 2.0  # the session's default the step starts from
    peaks = run_scenario(sc).peak_torques()
    limits = load_params().arm.torque_limits
    for actuator, limit in zip(("tau1", "tau2", "tau3"), limits, strict=True):
        assert peaks[actuator]["applied"] <= limit * (1 + 1e-12), actuator
    assert peaks["tau2"]["saturated"] and peaks["tau2"]["commanded"] > 2 * limits[1]  # "about 12 N*m, twice"


def test_the_check_fails_lightly_damped_and_passes_damped(session: LiveSession) -> None:
    light = _run(session, 2.0)
    assert not evaluate(STEP.check, light)[0]
    assert light["metrics"]["shoulder"]["itae"] > 50.0  # the elbow swings away, the shoulder never settles
    damped = _run(session, 14.0)
    assert evaluate(STEP.check, damped)[0], damped["metrics"]["shoulder"]
    pd = _run(session, 2.0, controller="pd")
    assert pd["metrics"]["shoulder"]["itae"] > STEP.check.at_most  # the bound: PD under the same limits
    assert damped["metrics"]["shoulder"]["itae"] < pd["metrics"]["shoulder"]["itae"]

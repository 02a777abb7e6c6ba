"""The live snapshot and the console's Torques tab: commanded vs applied torque and the saturation mark."""

from __future__ import annotations

from app.console.torque_panel import torque_html
from app.lab.session import LiveSession
from sim.scenario import Scenario

ARM_LIMITED = {
    "name": "limited", "model": "arm",
    "controller": {"kind": "pd", "gains": {"shoulder": {"kp": 400.0, "kd": 20.0}},
                   "torque_limits": {"tau2": 1.0}},
    "reference": {"shoulder": {"kind": "step", "target": 1.0, "t0": 0.0}},
    "timing": {"duration": 1.0},
}


def test_a_saturated_actuator_shows_its_commanded_and_applied_torque_and_the_mark() -> None:
    session = LiveSession("s", "x", scenario=Scenario.model_validate(ARM_LIMITED))
    session.advance_now(0.05)  # 1 rad of error x Kp 400 asks ~400 N*m of a 1 N*m shoulder
    snap = session.snapshot()
    commanded, applied = snap["actuator_commanded"], snap["applied_torque"]
    assert abs(applied[1]) == 1.0 and abs(commanded[1]) > 10.0  # held at the limit, asked far more
    assert snap["saturated"] == [False, True, False]  # waist and elbow: no limit, applied = commanded
    assert applied[0] == commanded[0] and applied[2] == commanded[2]
    page = torque_html("arm", snap)
    assert page.count("saturated") == 1 and "+1.00" in page


def test_without_limits_nothing_is_marked() -> None:
    spec = {**ARM_LIMITED, "controller": {**ARM_LIMITED["controller"], "torque_limits": {}}}
    session = LiveSession("s", "x", scenario=Scenario.model_validate(spec))
    session.advance_now(0.05)
    snap = session.snapshot()
    assert snap["saturated"] == [False, False, False]
    assert snap["applied_torque"] == snap["actuator_commanded"]
    assert "saturated" not in torque_html("arm", snap)

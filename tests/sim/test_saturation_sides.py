"""Saturation on both sides, and which limit wins: an actuator asked for more than its limit in either
direction applies exactly the limit with the command's sign; an explicit ``torque_limits`` entry overrides the
robot's own peak torque (params file: arm 3.0, 5.6, 4.8 N*m; wheels 2.16 N*m), the others keep the robot's."""

from __future__ import annotations

import numpy as np
import pytest

from sim.scenario import Scenario
from sim.simulation import run_scenario

ROBOT_ARM_LIMITS = {"tau1": 3.0, "tau2": 5.6, "tau3": 4.8}
"""N*m, typed here from robot/params/mobile_manipulator.yaml (arm.torque_limits)."""


def _open_loop(torques: dict[str, float], **controller: object) -> Scenario:
    return Scenario.model_validate({
        "name": "saturation", "model": "arm",
        "controller": {"kind": "none", "open_loop_torques": torques, **controller},
        "timing": {"duration": 0.05, "control": "discrete", "rate_hz": 1000.0}})


@pytest.mark.parametrize(("asked", "limit"), [(5.0, 1.0), (-5.0, 1.0), (0.4, 1.0), (-0.4, 1.0)])
def test_each_side_saturates_at_the_limit_with_the_commands_sign(asked: float, limit: float) -> None:
    trace = run_scenario(_open_loop({"tau1": asked, "tau2": -asked, "tau3": 0.0},
                                    torque_limits={"tau1": limit, "tau2": limit}))
    expected = float(np.clip(asked, -limit, limit))
    np.testing.assert_array_equal(trace.actuator[1:, 0], expected)
    np.testing.assert_array_equal(trace.actuator[1:, 1], -expected)
    np.testing.assert_array_equal(trace.commanded[1:, :2], np.tile([asked, -asked], (trace.t.size - 1, 1)))
    peaks = trace.peak_torques()
    assert peaks["tau1"]["saturated"] is (abs(asked) > limit) and peaks["tau2"]["saturated"] is (abs(asked) > limit)


def test_an_explicit_limit_overrides_the_robots_and_the_others_keep_theirs() -> None:
    asked = {"tau1": -10.0, "tau2": 10.0, "tau3": -10.0}
    trace = run_scenario(_open_loop(asked, robot_torque_limits=True, torque_limits={"tau2": 1.5}))
    applied = trace.actuator[1:]
    np.testing.assert_array_equal(applied[:, 0], -ROBOT_ARM_LIMITS["tau1"])
    np.testing.assert_array_equal(applied[:, 1], 1.5)  # the explicit limit, lower than the robot's 5.6
    np.testing.assert_array_equal(applied[:, 2], -ROBOT_ARM_LIMITS["tau3"])
    looser = run_scenario(_open_loop(asked, robot_torque_limits=True, torque_limits={"tau2": 8.0}))
    np.testing.assert_array_equal(looser.actuator[1:, 1], 8.0)  # higher than the robot's: still the explicit one

"""The emulated robots' own motion profiles against their closed forms, in simulated time.

Katana: a motor driven to a position target follows a trapezoidal speed profile at the KNI
configuration file's limits (30 counts/10 ms on motor 1, 25 on motor 2, 1 count/(10 ms)^2),
so a move of D >= v^2/a takes T = D/v + v/a. Pioneer: VEL/RVEL setpoints are ramped at the
ARCOS default accelerations (300 mm/s^2, 100 deg/s^2) when no SETA/SETRA was sent.
The expected numbers are worked out here from the encoder resolutions, not read from the code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.hardware.clock import SimClock
from robot.hardware.connect import open_drivers
from robot.hardware.motion_sim import EmulatedRobots

SIMULATED_TIME = True
"""Deterministic: not retried (see conftest)."""

WAIST_SPEED = 30 * 100 * 2 * math.pi / 51200
"""rad/s: 30 counts per 10 ms, 51200 counts per turn (motor 1)"""
WAIST_ACCEL = 1 * 100**2 * 2 * math.pi / 51200
"""rad/s^2: 1 count per (10 ms)^2"""
SHOULDER_SPEED = 25 * 100 * 2 * math.pi / 94976
"""rad/s: 25 counts per 10 ms, 94976 counts per turn (motor 2)"""


def _clock(robots: EmulatedRobots) -> SimClock:
    assert isinstance(robots.clock, SimClock)
    return robots.clock


def test_the_katana_reaches_a_target_in_the_trapezoid_time(sim_robots: EmulatedRobots) -> None:
    clock = _clock(sim_robots)
    arm, base = open_drivers(sim_robots.arm_url, None, base_baud=9600)
    assert arm is not None and base is None
    try:
        arm.motors_on([1, 2, 3])  # nothing set: the controller's power-on limits
        start = sim_robots.plant.arm_angles
        goal = start + np.array([1.0, -0.5, 0.0])
        t0 = clock.now()
        arm.set_joint_targets(goal.tolist())
        times, q = [], []
        while clock.now() - t0 < 5.0:
            clock.sleep(0.01)
            times.append(clock.now() - t0)
            q.append(sim_robots.plant.arm_angles)
    finally:
        arm.close()
    t, q = np.array(times), np.array(q)
    # waist: 1 rad is more than v^2/a = 0.11 rad, so it cruises: T = D/v + v/a = 3.02 s
    expected = 1.0 / WAIST_SPEED + WAIST_SPEED / WAIST_ACCEL
    arrived = t[np.flatnonzero(np.abs(q[:, 0] - goal[0]) < 0.005)[0]]
    assert arrived == pytest.approx(expected, abs=0.1)
    cruise = (t > 0.5) & (t < 2.5)
    speed = np.polyfit(t[cruise], q[cruise, 0], 1)[0]
    assert speed == pytest.approx(WAIST_SPEED, rel=0.02)
    # the first 0.2 s: constant acceleration from rest, q - q0 = a t^2 / 2
    early = (t > 0.05) & (t < 0.25)
    accel = 2.0 * np.polyfit(t[early] ** 2, q[early, 0] - start[0], 1)[0]
    assert accel == pytest.approx(WAIST_ACCEL, rel=0.1)
    # shoulder (against gravity, held by the motor's servo): cruises at its own limit
    cruise = (t > 1.0) & (t < 2.5)
    assert abs(np.polyfit(t[cruise], q[cruise, 1], 1)[0]) == pytest.approx(SHOULDER_SPEED, rel=0.03)


@pytest.mark.parametrize(("v", "omega", "slope"), [(0.5, 0.0, 0.3), (0.0, 1.5, math.radians(100.0))])
def test_the_pioneer_ramps_its_velocity_at_the_arcos_default_acceleration(sim_robots: EmulatedRobots, v: float,
                                                                          omega: float, slope: float) -> None:
    clock = _clock(sim_robots)
    arm, base = open_drivers(None, sim_robots.base_url, base_baud=9600)
    assert base is not None and arm is None
    try:
        base.enable_motors(True)
        t0 = clock.now()
        base.set_velocity(v, omega)  # no SETA / SETRA: the robot's own accelerations
        times, speeds = [], []
        while clock.now() - t0 < 2.5:
            clock.sleep(0.02)
            s = sim_robots.plant.base_state
            times.append(clock.now() - t0)
            speeds.append(s.v if v else s.omega)
        final = base.wait_for_state().v if v else base.wait_for_state().omega
    finally:
        base.close()
    t, w = np.array(times), np.array(speeds)
    top = v or omega
    ramp = (w > 0.2 * top) & (w < 0.8 * top)
    assert ramp.sum() >= 5
    assert np.polyfit(t[ramp], w[ramp], 1)[0] == pytest.approx(slope, rel=0.05)
    assert final == pytest.approx(top, rel=0.02)  # the SIP reports the setpoint reached

"""The emulated Pioneer on the slipping skid-steer base (``base_model="slip"``): its physics against
closed forms, and what its odometry reports against what a camera sees."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.hardware.emulators import PioneerEmulator
from robot.hardware.emulators.motion import BaseCommand
from robot.hardware.motion_sim import EmulatedRobot, SimBase
from robot.params import load_params

HANGING = (0.0, -math.pi / 2, 0.0)
"""rad: the arm hanging on the base axis (equal front and rear wheel loads)"""


def test_straight_driving_is_the_no_slip_base() -> None:
    """No turn, no lateral force: the slipping base drives exactly as the unicycle, and its odometry is the truth."""
    plants = [EmulatedRobot(arm=HANGING, base_model=name) for name in ("no_slip", "slip")]
    for p in plants:
        p.command_base(0.4, 0.0)
        p.advance_to(3.0)
    rigid, slip = (p.base_state for p in plants)
    assert slip == pytest.approx(rigid, abs=1e-12)
    assert plants[1].wheel_odometry == pytest.approx(slip, abs=1e-12) and plants[1].lateral_velocity == 0.0


def test_turning_in_place_the_servo_holds_the_four_wheels_coulomb_moment() -> None:
    """Steady turn in place at omega: the base servo's moment = mu m g (wheelbase/2) + Cw omega (the four
    contacts slide at omega * wheelbase/2 >> the slip speed, so the tanh law is at its Coulomb limit)."""
    p = load_params()
    b = p.base
    omega = 0.5
    plant = EmulatedRobot(arm=HANGING, base_model="slip")
    plant.command_base(0.0, omega)
    plant.advance_to(6.0)
    mass = b.mass + p.arm.m1 + p.arm.m2 + p.arm.m3
    moment = b.tyre_friction * mass * p.gravity * b.wheelbase / 2.0 + b.angular_friction * omega
    assert plant.base_state.omega == pytest.approx(omega, rel=1e-4)
    assert plant.base_servo_hold[1] == pytest.approx(moment, rel=2e-3)
    rigid = EmulatedRobot(arm=HANGING)
    rigid.command_base(0.0, omega)
    rigid.advance_to(6.0)
    assert rigid.base_servo_hold[1] == pytest.approx(b.angular_friction * omega, rel=2e-3)


def test_odometry_misses_the_sideways_slide_the_camera_sees() -> None:
    """On a curve the body slides sideways (v_lat); the wheel odometry integrates only (v, omega), so the
    true pose minus the odometry's is the integral of v_lat along the heading's normal, summed here step by step."""
    plant = EmulatedRobot(arm=HANGING, base_model="slip")
    plant.command_base(0.3, 0.8)
    slid = np.zeros(2)
    h = plant.substep
    for k in range(1, 1501):
        plant.advance_to(k * h)
        th = plant.base_state.theta
        slid += h * plant.lateral_velocity * np.array([-math.sin(th), math.cos(th)])
    true, odo = plant.base_state, plant.wheel_odometry
    assert true.theta == pytest.approx(odo.theta, abs=1e-12)  # no longitudinal slip: the yaw rate is the wheels'
    gap = np.array([true.x - odo.x, true.y - odo.y])
    assert np.linalg.norm(gap) > 0.05  # it slid by centimetres
    assert gap == pytest.approx(slid, rel=0.02, abs=1e-3)


def test_the_pioneer_reports_its_wheel_odometry_not_the_true_pose() -> None:
    plant = EmulatedRobot(arm=HANGING, base_model="slip")
    emulator = PioneerEmulator("pty", motion=SimBase(plant))
    motion = emulator.motion
    for _ in range(300):  # 3 s of the firmware's physics steps on a curve
        motion.step(0.01, BaseCommand(0.3, 0.8))
    odo, true = emulator.odometry, plant.base_state
    assert (odo.x, odo.y) == pytest.approx((plant.wheel_odometry.x, plant.wheel_odometry.y), abs=1e-12)
    assert math.hypot(odo.x - true.x, odo.y - true.y) > 0.05


def test_bad_base_model_is_refused_naming_the_field() -> None:
    with pytest.raises(ValueError, match="base_model"):
        EmulatedRobot(base_model="skid")
    with pytest.raises(ValueError, match="base_model: 'slip' needs a model with a base"):
        EmulatedRobot("arm", base_model="slip")

"""The emulated Katana's own controller (robot/hardware/firmware.py) against independent numbers.

Closed form: with the integral off and the PWM and current limits not reached, the cascade
``pwm = Ks (Kp (q_set - q) - q')`` on a DC motor (torque ``a pwm - b q'``) driving the waist, whose inertia
does not change as it turns, is ``J q'' + (a Ks + b + f) q' + a Ks Kp q = a Ks Kp q_set``: a linear
second-order system with the step response of the textbook. Its coefficients are computed here from the
fact sheet's definitions (counts per tick, 70 PWM = full duty, i = (duty V - k_E N w) / R), not from the
module's helpers.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.hardware import katana_protocol as kp
from robot.hardware.clock import SimClock
from robot.hardware.emulators.katana_emulator import KatanaEmulator
from robot.hardware.firmware import FirmwareParams, MotorGains, drive_torque, gear_ratio, load_firmware_params
from robot.hardware.katana_protocol import katana300_6m180
from robot.hardware.motion_sim import EmulatedRobot, SimArm
from robot.model import load_arm

TICK = 0.001
"""s: a fast tick, so the discrete loop is close to its continuous form (the closed form's premise)"""


def _waist_step(step: float, gains: MotorGains, fw: FirmwareParams, duration: float = 1.5,
                vmax: float = 1e6, amax: float = 1e9) -> tuple[np.ndarray, np.ndarray, list[float], EmulatedRobot]:
    plant = EmulatedRobot("arm", arm=(0.0, 0.0, 0.0), arm_servo="firmware", firmware=fw, substep=TICK / 4)
    cfg = katana300_6m180()
    other = [MotorGains.of(cfg[1]), MotorGains.of(cfg[2])]
    plant.command_arm((step, 0.0, 0.0), (True, False, False), (vmax, 1.0, 1.0), (amax, 1.0, 1.0), [gains, *other])
    t, q, pwm = [], [], []
    k = 0
    while plant.t < duration:
        k += 1
        plant.advance_to(k * TICK)
        t.append(plant.t)
        q.append(plant.arm_angles[0])
        pwm.append(plant.controllers[0].pwm)
    return np.array(t), np.array(q), pwm, plant


def test_p_cascade_step_is_the_second_order_closed_form() -> None:
    fw = load_firmware_params(overrides={"tick": TICK})
    m1 = katana300_6m180()[0]
    gains = MotorGains(kspeed=m1.kspeed, kpos=m1.kpos, ki=0, pwm_pos=m1.pwm_pos, pwm_neg=m1.pwm_neg)
    step = 0.1  # rad: 815 counts, PWM peak 24 < 33 where the 3 A current limit starts
    t, q, pwm, _ = _waist_step(step, gains, fw)
    assert max(abs(p) for p in pwm) < 0.475 * 70  # neither the PWM nor the current limit reached
    cpr = 51200 / (2 * math.pi)  # counts per rad, motor 1
    kp = 2 / (16.0 * TICK)  # 1/s: kpos counts/tick per position_scale counts
    ks = 15 * cpr * TICK / 64.0  # PWM per rad/s: kspeed per speed_scale, speeds in counts per tick
    per_amp = 3.0 / 3.0  # N*m/A: the waist's torque limit over the current limit
    a = per_amp * 12.0 / (70 * 1.9)  # N*m per PWM unit
    b = per_amp * 0.0134 * 100.0 / 1.9  # N*m*s/rad: back-EMF through the 100:1 gear
    J = float(load_arm().mass_matrix(np.zeros(3))[0, 0])
    c, k = a * ks + b + 0.42, a * ks * kp
    wn, zeta = math.sqrt(k / J), c / (2 * math.sqrt(k * J))
    assert 0.2 < zeta < 0.9
    wd = wn * math.sqrt(1 - zeta**2)
    tt = t - TICK  # the first tick acts at t = 0
    closed = step * (1 - np.exp(-zeta * wn * tt) * (np.cos(wd * tt) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * tt)))
    assert np.max(np.abs(q - closed)) < 0.02 * step
    overshoot = (q.max() - step) / step
    assert abs(overshoot - math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))) < 0.02


def test_limits_are_respected() -> None:
    """A 1.5 rad step without a profile: the PWM stays within its limits (reached, never passed) and the
    integral brings the motor to its target; the setpoint keeps the profile's speed and acceleration; the
    torque the current limit's."""
    fw = load_firmware_params()
    m1 = katana300_6m180()[0]
    vmax, amax = m1.counts_to_speed(30), m1.counts_to_accel(1)
    tight = MotorGains(m1.kspeed, m1.kpos, m1.ki, 40, 25)
    _, q, pwm, plant = _waist_step(1.5, tight, fw, duration=8.0)
    assert min(pwm) >= -25 and max(pwm) <= 40
    assert max(pwm) == 40  # the limit is reached, never passed
    assert abs(q[-1] - 1.5) < 2e-3
    # the setpoint: a trapezoid at the limits (checked on its own run, every tick)
    ctl = plant.controllers[0]
    ctl.reset(0.0)
    rates = []
    for _ in range(800):
        ctl.update(1.5 + math.pi, math.pi, vmax, amax, tight)
        rates.append(ctl.set_rate)
    acc = np.diff(rates) / fw.tick
    assert max(rates) <= vmax * (1 + 1e-12) and max(rates) == pytest.approx(vmax)
    assert np.max(np.abs(acc)) <= amax * (1 + 1e-9)
    # the torque never exceeds the current limit's, at any duty and speed
    gear = gear_ratio(m1, fw)
    for p in np.linspace(-127, 127, 11):
        for w in (-5.0, 0.0, 5.0):
            drive, damping = drive_torque(p, w, gear, 3.0, fw)
            assert abs(drive - damping * w) <= 3.0 + 1e-12


def test_host_gains_reach_the_controller() -> None:
    """S 1 / S 2 sent to the emulator set the firmware controller's kspeed, kpos, kI and PWM limits."""
    plant = EmulatedRobot("arm", arm_servo="firmware")
    clock = SimClock()
    try:
        emu = KatanaEmulator("sim", throttle=False, calibrated=True, motion=SimArm(plant), clock=clock)
        for request in (kp.cmd_set_param(2, kp.SetParam.GAINS, 30, 4, 50),
                        kp.cmd_set_param(2, kp.SetParam.PWM_LIMITS, 90, 80)):
            with emu._lock:
                emu._on_bytes(kp.frame_request(request), 0.0)
        emu._physics(0.01)
    finally:
        clock.detach()
    assert plant.arm_gains[1] == MotorGains(30, 4, 50, 90, 80)
    assert plant.arm_gains[0] == MotorGains(15, 2, 100, 100, 100)  # motor 1 keeps the file's


def test_unknown_firmware_parameter_is_refused(tmp_path) -> None:
    with pytest.raises(ValueError, match="'kspeed_gain'"):
        load_firmware_params(overrides={"kspeed_gain": 2.0})
    with pytest.raises(ValueError, match="'tick_s'"):
        FirmwareParams().scaled(tick_s=2.0)
    with pytest.raises(ValueError, match="arm_servo"):
        EmulatedRobot("arm", arm_servo="pid")

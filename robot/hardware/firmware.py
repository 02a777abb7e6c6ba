"""The Katana 300's own position controller, per motor, in firmware units.

What the KNI configuration sets (katana-serial.md, section 5, "The motor's own controller"): a move
profile (trapezoid at the ``S`` 3 speed and ``S`` 4 acceleration limits) makes a setpoint; a position
compensator (``kpos``) turns the setpoint's error into a speed command; a speed compensator
(``kspeed``) turns the speed error into a PWM duty, to which the integral term (the sum of the
output divided by ``kI``) is added; the PWM is clipped at the ``S`` 2 limits. Every tick (10 ms)::

    p_set, v_set <- trapezoid towards the target                  (counts, counts/tick)
    v_cmd = kpos (p_set - p) / position_scale                       (counts/tick)
    u     = kspeed (v_cmd - (p - p_prev)) / speed_scale             (PWM units)
    acc   = clip(acc + u, +-kI * pwm_limit);  pwm = clip(u + acc / kI, -maxnpwm, maxppwm)

and the motor's current, ``i = (pwm / 70 * V - k_E N w) / R`` clipped at the current limit, gives the
joint torque (:func:`drive_torque`). The scalings, the tick and the motor's constants are estimates,
each with its evidence in ``robot/params/katana_firmware.yaml`` (:func:`load_firmware_params`).
SI inside except where a name says counts or PWM.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from robot.hardware.emulators.motion import trapezoid_step
from robot.hardware.katana_protocol import MotorConfig

FIRMWARE_FILE = Path(__file__).resolve().parents[1] / "params" / "katana_firmware.yaml"


@dataclass(frozen=True)
class FirmwareParams:
    """Scalings, tick and motor constants of the emulated controller (see the YAML for the evidence)."""

    tick: float = 0.01
    """s, the slave boards' control period"""
    pwm_full_scale: float = 70.0
    """PWM byte of 100 % duty"""
    position_scale: float = 16.0
    """counts of position error per count/tick of speed command, per unit of kpos"""
    speed_scale: float = 64.0
    """counts/tick of speed error per PWM unit, per unit of kspeed"""
    supply_voltage: float = 12.0
    """V"""
    terminal_resistance: float = 1.9
    """ohm"""
    back_emf_constant: float = 0.0134
    """V s/rad (motor side)"""
    current_limit: float = 3.0
    """A"""
    motor_counts_per_turn: int = 512

    def scaled(self, **factors: float) -> FirmwareParams:
        """A copy with some fields multiplied (sensitivity studies: ``scaled(position_scale=2.0)``)."""
        bad = [k for k in factors if k not in self.__dataclass_fields__]
        if bad:
            raise ValueError(f"firmware parameter {bad[0]!r}: not one of {', '.join(self.__dataclass_fields__)}")
        return replace(self, **{k: getattr(self, k) * f for k, f in factors.items()})


def load_firmware_params(path: str | Path = FIRMWARE_FILE, overrides: dict[str, Any] | None = None) -> FirmwareParams:
    """The emulated controller's constants from ``katana_firmware.yaml`` (``overrides`` by field name)."""
    with open(path) as fh:
        data = yaml.safe_load(fh) or {}
    data.update(overrides or {})
    fields = FirmwareParams.__dataclass_fields__
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"{path}: unknown firmware parameter {unknown[0]!r}")
    return FirmwareParams(**{k: (int(v) if k == "motor_counts_per_turn" else float(v)) for k, v in data.items()})


@dataclass(frozen=True)
class MotorGains:
    """One motor's controller settings in firmware units (``S`` 1 and ``S`` 2 bytes)."""

    kspeed: int
    kpos: int
    ki: int
    pwm_pos: int
    pwm_neg: int

    @classmethod
    def of(cls, config: MotorConfig) -> MotorGains:
        return cls(config.kspeed, config.kpos, config.ki, config.pwm_pos, config.pwm_neg)


class MotorController:
    """One motor's profile, position and speed compensators (state in counts), ticked every ``params.tick``."""

    def __init__(self, config: MotorConfig, params: FirmwareParams, position: float) -> None:
        self.config = config
        self.params = params
        self.reset(position)

    def reset(self, position: float) -> None:
        """At rest at ``position`` (rad, KNI motor angle): setpoint there, integral empty."""
        self.set_angle = position
        self.set_rate = 0.0
        self.last_counts: int | None = None
        self.integral = 0.0
        self.pwm = 0.0

    def counts(self, angle: float) -> int:
        """Encoder counts of a KNI angle (rad), as the quadrature counter holds them (whole counts)."""
        return math.floor(angle * self.config.counts_per_rad + 0.5)

    def update(self, target: float, angle: float, vmax: float, amax: float, gains: MotorGains) -> float:
        """One tick: the new PWM (firmware units, within the PWM limits) from the target and the measured
        angle (rad); ``vmax``, ``amax`` the profile's limits (rad/s, rad/s^2)."""
        h = self.params.tick
        self.set_angle, self.set_rate = trapezoid_step(self.set_angle, self.set_rate, target, vmax, amax, h)
        c = self.counts(angle)
        speed = 0.0 if self.last_counts is None else float(c - self.last_counts)
        self.last_counts = c
        error = self.set_angle * self.config.counts_per_rad - c
        v_cmd = gains.kpos * error / self.params.position_scale
        u = gains.kspeed * (v_cmd - speed) / self.params.speed_scale
        hi, lo = float(gains.pwm_pos), -float(gains.pwm_neg)
        if gains.ki > 0:
            bound = gains.ki * max(hi, -lo)
            self.integral = min(max(self.integral + u, -bound), bound)
            u += self.integral / gains.ki
        self.pwm = min(max(u, lo), hi)
        return self.pwm


def gear_ratio(config: MotorConfig, params: FirmwareParams) -> float:
    """Motor turns per joint turn: encoder counts per joint turn over counts per motor turn."""
    return config.encoders_per_cycle / params.motor_counts_per_turn


def drive_torque(pwm: float, rate: float, gear: float, torque_limit: float, params: FirmwareParams) -> tuple[float, float]:
    """(drive term N*m, back-EMF damping N*m*s/rad) of the joint torque ``drive - damping * rate``
    while the current is within its limit; beyond it, (the limit with the current's sign, 0).

    ``pwm`` (firmware units, duty = pwm / pwm_full_scale, clipped to 100 %), ``rate`` the joint's
    rate (rad/s, motor side = gear * rate), ``torque_limit`` the joint torque at the current limit."""
    p = params
    duty = min(max(pwm / p.pwm_full_scale, -1.0), 1.0)
    per_amp = torque_limit / p.current_limit
    current = (duty * p.supply_voltage - p.back_emf_constant * gear * rate) / p.terminal_resistance
    if abs(current) > p.current_limit:
        return math.copysign(torque_limit, current), 0.0
    return per_amp * duty * p.supply_voltage / p.terminal_resistance, per_amp * p.back_emf_constant * gear / p.terminal_resistance


def speed_per_pwm(params: FirmwareParams) -> float:
    """No-load motor speed per PWM unit in encoder counts per tick (the same for every gear)."""
    p = params
    return p.supply_voltage / p.pwm_full_scale / p.back_emf_constant / (2.0 * math.pi) * p.motor_counts_per_turn * p.tick


__all__ = ["FIRMWARE_FILE", "FirmwareParams", "MotorController", "MotorGains", "drive_torque",
           "gear_ratio", "load_firmware_params", "speed_per_pwm"]

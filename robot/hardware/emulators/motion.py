"""Pluggable motion of the emulated robots.

An emulator runs the robot's *firmware* (protocol, limits, ramps, watchdog)
and asks a :class:`MotionModel` for the *physics*: once per physics step it
calls ``step(dt, command)`` and reports the returned state on the wire.
Anything with a ``state`` attribute and that ``step`` method fits, e.g. an
adapter around the project's dynamics simulator.

Base (Pioneer): command :class:`BaseCommand` (the firmware's ramped body
velocity setpoint), state :class:`BaseState` (planar pose and body velocity).

Arm (Katana): command :class:`ArmCommand`, state :class:`ArmState`, one entry
per motor (1..6) in *KNI motor angles* (rad, the convention of the KNI
configuration files: see ``robot.hardware.katana_protocol.MotorConfig``),
so the model never sees encoder offsets or calibration.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

CommandT = TypeVar("CommandT", contravariant=True)
StateT = TypeVar("StateT", covariant=True)


class MotionModel(Protocol, Generic[CommandT, StateT]):
    """Physics of an emulated robot."""

    @property
    def state(self) -> StateT:
        """Current state (before the first step: the initial state)."""
        ...

    def step(self, dt: float, command: CommandT) -> StateT:
        """Advance by ``dt`` s under ``command`` held constant; return the new state."""
        ...


# ---------------------------------------------------------------------------
# Mobile base


@dataclass(frozen=True)
class BaseCommand:
    """Body velocity setpoint of a differential/skid-steer base."""

    v: float
    """m/s, + forward"""
    omega: float
    """rad/s, + counter-clockwise"""


@dataclass(frozen=True)
class BaseState:
    """Planar pose and body velocity in the odometry frame."""

    x: float = 0.0
    """m"""
    y: float = 0.0
    """m"""
    theta: float = 0.0
    """rad"""
    v: float = 0.0
    """m/s"""
    omega: float = 0.0
    """rad/s"""


class KinematicBase:
    """Unicycle whose body velocities follow the setpoint through a first-order lag.

    ``tau`` (s) is the lag time constant; 0 makes the velocities equal to the
    setpoint at every step. The pose is integrated exactly along arcs.
    """

    def __init__(self, tau: float = 0.05, initial: BaseState | None = None) -> None:
        self.tau = tau
        self._state = initial or BaseState()

    @property
    def state(self) -> BaseState:
        return self._state

    def step(self, dt: float, command: BaseCommand) -> BaseState:
        s = self._state
        if dt <= 0.0:
            return s
        k = 1.0 if self.tau <= 0.0 else 1.0 - math.exp(-dt / self.tau)
        v = s.v + k * (command.v - s.v)
        w = s.omega + k * (command.omega - s.omega)
        vm, wm = 0.5 * (s.v + v), 0.5 * (s.omega + w)
        dth = wm * dt
        if abs(dth) < 1e-9:
            dx, dy = vm * dt * math.cos(s.theta + 0.5 * dth), vm * dt * math.sin(s.theta + 0.5 * dth)
        else:
            r = vm / wm
            dx = r * (math.sin(s.theta + dth) - math.sin(s.theta))
            dy = -r * (math.cos(s.theta + dth) - math.cos(s.theta))
        self._state = BaseState(s.x + dx, s.y + dy, s.theta + dth, v, w)
        return self._state


# ---------------------------------------------------------------------------
# Arm


@dataclass(frozen=True)
class ArmCommand:
    """Per-motor setpoints, motor 1 first."""

    target: tuple[float, ...]
    """rad, KNI motor angles"""
    powered: tuple[bool, ...]
    """False = motor off (no torque)"""
    max_speed: tuple[float, ...]
    """rad/s, > 0"""
    max_accel: tuple[float, ...]
    """rad/s^2, > 0"""
    gains: tuple[tuple[int, int, int, int, int], ...] | None = None
    """per motor the controller's ``S`` 1 / ``S`` 2 bytes (kspeed, kpos, kI, max +PWM, max -PWM); None:
    the model's own servo (models that emulate the firmware's controller read them)"""


@dataclass(frozen=True)
class ArmState:
    """Per-motor angles and velocities, motor 1 first."""

    position: tuple[float, ...]
    """rad, KNI motor angles"""
    velocity: tuple[float, ...]
    """rad/s"""


def trapezoid_step(p: float, v: float, target: float, vmax: float, amax: float, dt: float) -> tuple[float, float]:
    """One step of a time-optimal trapezoidal profile towards ``target``; returns (p, v).

    The speed is limited to ``vmax`` and to the speed from which ``amax`` can
    still stop at the target; the target is taken exactly when the step would
    cross it at a speed a single step of deceleration can cancel.
    """
    e = target - p
    if abs(e) <= 1e-12 and abs(v) <= amax * dt:
        return target, 0.0
    v_des = math.copysign(min(vmax, math.sqrt(2.0 * amax * abs(e))), e)
    v_new = v + max(-amax * dt, min(amax * dt, v_des - v))
    p_new = p + v_new * dt
    if (target - p_new) * e <= 0.0 and abs(v_new) <= 2.0 * amax * dt + 1e-12:
        return target, 0.0
    return p_new, v_new


class TrapezoidArm:
    """Each powered motor follows a trapezoidal speed profile to its target.

    Motion stops at the mechanical stoppers ``limits`` (rad, one (lo, hi) per
    motor). Unpowered motors stay where they are (no gravity in this model).
    """

    def __init__(self, limits: Sequence[tuple[float, float]], initial: Sequence[float] | None = None) -> None:
        self.limits = tuple((float(lo), float(hi)) for lo, hi in limits)
        n = len(self.limits)
        pos = tuple(initial) if initial is not None else tuple(0.5 * (lo + hi) for lo, hi in self.limits)
        if len(pos) != n:
            raise ValueError("initial positions and limits differ in length")
        self._state = ArmState(tuple(float(p) for p in pos), (0.0,) * n)

    @property
    def state(self) -> ArmState:
        return self._state

    def step(self, dt: float, command: ArmCommand) -> ArmState:
        pos, vel = list(self._state.position), list(self._state.velocity)
        for i, (lo, hi) in enumerate(self.limits):
            if not command.powered[i]:
                vel[i] = 0.0
                continue
            p, v = trapezoid_step(pos[i], vel[i], command.target[i], command.max_speed[i], command.max_accel[i], dt)
            if p <= lo:
                p, v = lo, max(0.0, v)
            elif p >= hi:
                p, v = hi, min(0.0, v)
            pos[i], vel[i] = p, v
        self._state = ArmState(tuple(pos), tuple(vel))
        return self._state

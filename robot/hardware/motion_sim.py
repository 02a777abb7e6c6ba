"""Emulator physics from the project's own dynamics model.

:class:`EmulatedRobot` integrates ``robot.model`` (the mobile manipulator, or
the arm or base alone) under the *firmware servos* of the real robots, and
two :class:`~robot.hardware.emulators.motion.MotionModel` adapters plug it
into the emulators:

* :class:`SimArm` (Katana): each motor's controller turns the position
  target into a trapezoidal setpoint (the speed/acceleration limits the
  host set, as ``TrapezoidArm``), and one of two servos (``arm_servo``) tracks it:
  ``"profile"`` (default), a stiff PD on the joint torque,
  ``tau_i = kp (p_set - q_i) + kd (v_set - v_i)``, so the arm follows the profile
  almost exactly; ``"firmware"``, the Katana's own controller as its configuration
  sets it (:mod:`robot.hardware.firmware`: position and speed compensators and the
  integral term on a 10 ms tick, the PWM limits, the motor's current and back-EMF).
  Motors 4-6 (not in the model) follow the setpoint kinematically. An unpowered
  joint is held by default (``sag_when_off=True`` lets it fall under gravity).
* :class:`SimBase` (Pioneer): the firmware's ramped (v, omega) setpoint is
  tracked by a stiff PI velocity servo producing the generalized base
  force ``[F, tau]`` (the wheel torques follow from the model's ``B``).

The base is the no-side-slip unicycle, or with ``base_model="slip"`` the
skid-steer of :mod:`robot.model.slip_base` (planar joint with the lateral
velocity free, Coulomb tyre friction at the four wheels, regularised by
``tanh``): the servo still tracks the wheels' (v, omega), and the turn must
overcome the wheels' lateral friction moment. On either model the Pioneer
reports the *wheel odometry* of the nominal track (the wheel speeds, integrated
along the odometry's own heading; a slipping base's lateral sliding never
reaches it), while :attr:`EmulatedRobot.base_state` is the true pose a camera sees.

When both adapters share one plant the arm and base are coupled through the
whole-body model (the falling arm pushes the base, the accelerating base
swings the arm). Integration: fixed substeps (2 ms), linearly implicit in
the servo and friction terms (stable for any servo stiffness, also where the
waist inertia is tiny) and in the tyre forces (their Jacobian in the
velocities: the ``tanh`` law is stiff near zero sliding speed), gravity and
Coriolis explicit; joints stop at the Katana's mechanical stoppers.
"""

from __future__ import annotations

import contextlib
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robot.hardware.clock import Clock
from robot.hardware.emulators.motion import ArmCommand, ArmState, BaseCommand, BaseState, trapezoid_step
from robot.hardware.firmware import FirmwareParams, MotorController, MotorGains, drive_torque, gear_ratio, load_firmware_params
from robot.hardware.katana import JOINT_MAP, JointMapping, arm_joint_limits
from robot.hardware.katana_protocol import MotorConfig, katana300_6m180
from robot.model import DynamicsModel, SlipBaseModel, load_model, slip_model
from robot.model.slip_base import lateral_forces
from robot.params import load_params

BASE_MODELS = ("no_slip", "slip")
"""The emulated base's dynamics (as ``Scenario.base_model``)."""
ARM_SERVOS = ("profile", "firmware")
"""The emulated Katana's servo: a stiff PD on the profile (the arm follows its setpoint), or its own controller."""


@dataclass(frozen=True)
class ServoGains:
    """Firmware servo gains.

    Arm: PD per joint (N*m/rad, N*m*s/rad). Base: PI velocity loop as a
    bandwidth (1/s, times the model's inertia on that axis) and an integral
    rate (1/s).
    """

    arm_kp: float = 300.0
    arm_kd: float = 12.0
    base_bandwidth: float = 15.0
    base_integral: float = 5.0


class EmulatedRobot:
    """The simulated robot behind one or both emulators (thread-safe).

    Args:
        model: ``"mobile_manipulator"``, ``"arm"`` or ``"base"``.
        params: parameter overrides (dotted keys).
        arm: initial project joint angles th1..th3, rad.
        pose: initial base pose (x, y, phi), m and rad.
        gains: firmware servo gains.
        substep: integration step, s.
        sag_when_off: unpowered arm joints fall under gravity instead of being held.
        base_model: ``"no_slip"`` (unicycle) or ``"slip"`` (skid-steer with lateral tyre sliding; the
            tyre loads are the static loads at each :meth:`reset`'s arm pose).
        arm_servo: ``"profile"`` (a stiff PD on the trapezoidal setpoint) or ``"firmware"`` (the Katana's
            own controller, :mod:`robot.hardware.firmware`).
        firmware: the firmware's constants (default ``robot/params/katana_firmware.yaml``).
    """

    def __init__(self, model: str = "mobile_manipulator", *, params: dict | None = None,
                 arm: Sequence[float] = (0.0, 0.0, 0.0), pose: Sequence[float] = (0.0, 0.0, 0.0),
                 gains: ServoGains | None = None, substep: float = 0.002, sag_when_off: bool = False,
                 base_model: str = "no_slip", arm_servo: str = "profile", firmware: FirmwareParams | None = None) -> None:
        if base_model not in BASE_MODELS:
            raise ValueError(f"base_model: must be one of {', '.join(BASE_MODELS)}, not {base_model!r}")
        if arm_servo not in ARM_SERVOS:
            raise ValueError(f"arm_servo: must be one of {', '.join(ARM_SERVOS)}, not {arm_servo!r}")
        self.model: DynamicsModel = load_model(model, overrides=params or None)
        self.arm_servo = arm_servo
        self.firmware = firmware or load_firmware_params()
        self._torque_limits = tuple(load_params(params or None).arm.torque_limits)
        self._motor_configs = {c.motor: c for c in katana300_6m180()}
        if base_model == "slip" and not self.model.has_base:
            raise ValueError("base_model: 'slip' needs a model with a base")
        self.base_model = base_model
        self.slip: SlipBaseModel | None = None
        """The slipping base's model (None on the no-slip base)."""
        self.gains = gains or ServoGains()
        self.substep = substep
        self.sag_when_off = sag_when_off
        self.limits = arm_joint_limits()
        self.lock = threading.RLock()
        m = self.model
        self._qa = slice(m.nq - 3, m.nq) if m.has_arm else slice(0, 0)
        self._va = m.arm_slice() if m.has_arm else slice(0, 0)
        self._friction = m.friction_coefficients()
        self.t = 0.0
        self.reset(arm, pose)

    # -- state ---------------------------------------------------------------
    def reset(self, arm: Sequence[float] = (0.0, 0.0, 0.0), pose: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Put the robot at rest at ``arm`` (rad) and base ``pose`` (m, m, rad); setpoints follow.

        The plant clock keeps running (the emulators' clocks do too).
        """
        with self.lock:
            m = self.model
            self.q = np.zeros(m.nq)
            if m.has_base:
                self.q[:3] = pose
            if m.has_arm:
                self.q[self._qa] = arm
            if self.base_model == "slip":
                self.slip = slip_model(m, self.q)
            self.v = np.zeros(m.nv + (1 if self.slip is not None else 0))
            self.odometry_pose = self.q[:3].copy()
            n = 3 if m.has_arm else 0
            self.arm_target = self.q[self._qa].copy()
            self.arm_set = self.arm_target.copy()
            self.arm_set_v = np.zeros(n)
            self.arm_powered = np.ones(n, dtype=bool)
            self.arm_vmax = np.full(n, 1.0)
            self.arm_amax = np.full(n, 2.0)
            self.base_cmd = np.zeros(2)
            self._base_int = np.zeros(2)
            self.arm_gains = [MotorGains.of(self._motor_configs[jm.motor]) for jm in JOINT_MAP] if n else []
            self.controllers = [MotorController(self._motor_configs[jm.motor], self.firmware, jm.to_kni(float(a)))
                                for jm, a in zip(JOINT_MAP, self.q[self._qa], strict=True)] if n else []
            self._next_tick = self.t
            self.ticks: deque[float] = deque(maxlen=10000)
            """plant times of the firmware's control ticks (the last 10000)"""

    @property
    def arm_angles(self) -> np.ndarray:
        """Project joint angles th1..th3, rad."""
        with self.lock:
            return self.q[self._qa].copy()

    @property
    def arm_velocities(self) -> np.ndarray:
        """Joint rates, rad/s."""
        with self.lock:
            return self.v[self._va].copy()

    @property
    def base_state(self) -> BaseState:
        """World pose and body velocity of the base."""
        with self.lock:
            if not self.model.has_base:
                return BaseState()
            return BaseState(float(self.q[0]), float(self.q[1]), float(self.q[2]), float(self.v[0]), float(self.v[1]))

    @property
    def wheel_odometry(self) -> BaseState:
        """What the Pioneer's encoders give: the wheel speeds' (v, omega) on the nominal track, integrated
        along the odometry's heading (the true pose on the no-slip base, where nothing slides)."""
        with self.lock:
            if self.slip is None:
                return self.base_state
            x, y, th = self.odometry_pose
            return BaseState(float(x), float(y), float(th), float(self.v[0]), float(self.v[1]))

    @property
    def base_servo_hold(self) -> np.ndarray:
        """The base servo's integral term ``[F (N), tau (N*m)]``: in a steady motion, the generalized force
        it holds against the losses (and on the slipping base the tyres' friction)."""
        with self.lock:
            return self._base_int.copy()

    @property
    def lateral_velocity(self) -> float:
        """Sideways sliding speed of the base origin, m/s (0 on the no-slip base)."""
        with self.lock:
            return float(self.v[-1]) if self.slip is not None else 0.0
    # -- commands ------------------------------------------------------------
    def command_arm(self, target: Sequence[float], powered: Sequence[bool], vmax: Sequence[float],
                    amax: Sequence[float], gains: Sequence[MotorGains] | None = None) -> None:
        """Per-joint position targets (rad), the limits of the setpoint profile (rad/s, rad/s^2) and
        (firmware servo) the controllers' ``S`` 1 / ``S`` 2 settings."""
        with self.lock:
            self.arm_target = np.asarray(target, dtype=float)
            self.arm_powered = np.asarray(powered, dtype=bool)
            self.arm_vmax = np.asarray(vmax, dtype=float)
            self.arm_amax = np.asarray(amax, dtype=float)
            if gains is not None:
                self.arm_gains = list(gains)

    def command_base(self, v: float, omega: float) -> None:
        """Body velocity setpoint of the base servo, m/s and rad/s."""
        with self.lock:
            self.base_cmd = np.array([v, omega])

    # -- integration -----------------------------------------------------------
    def advance_to(self, t: float) -> None:
        """Integrate until plant time ``t`` (s); no-op if already there."""
        with self.lock:
            h = self.substep
            while self.t + 0.5 * h < t:
                self._substep(h)
                self.t += h

    def _substep(self, h: float) -> None:
        m, g = self.model, self.gains
        q, v = self.q, self.v
        slip = self.slip
        if slip is None:
            nv = m.nv
            M = m.mass_matrix(q)
            rhs = -m.bias(q, v) - self._friction * v
            D = self._friction.copy()
            tyres = np.zeros((nv, nv))
        else:
            nv = slip.nv
            M = slip.mass_matrix(q)
            rhs = slip.tyre_forces(v) - slip.bias(q, v) - slip.viscous(v)
            D = np.append(self._friction, 0.0)
            tyres = tyre_damping(slip, v)
        K = np.zeros(nv)
        locked = np.zeros(nv, dtype=bool)
        if m.has_base:
            bw = g.base_bandwidth * np.array([M[0, 0], M[1, 1]])
            err = self.base_cmd - v[:2]
            self._base_int += g.base_integral * bw * err * h
            rhs[:2] += bw * err + self._base_int
            D[:2] += bw
        if m.has_arm and self.arm_servo == "firmware":
            self._firmware_servo(q, v, h, rhs, D, locked)
        elif m.has_arm:
            ia = np.arange(nv)[self._va]
            qa = q[self._qa]
            for k, i in enumerate(ia):
                if not self.arm_powered[k]:
                    self.arm_set[k], self.arm_set_v[k] = qa[k], 0.0
                    locked[i] = not self.sag_when_off
                    continue
                p, w = trapezoid_step(self.arm_set[k], self.arm_set_v[k], self.arm_target[k],
                                      self.arm_vmax[k], self.arm_amax[k], h)
                lo, hi = self.limits[k]
                self.arm_set[k], self.arm_set_v[k] = min(max(p, lo), hi), w
                rhs[i] += g.arm_kp * (self.arm_set[k] - qa[k] - h * v[i]) + g.arm_kd * (self.arm_set_v[k] - v[i])
                K[i] += g.arm_kp
                D[i] += g.arm_kd
        A = M + np.diag(h * D + h * h * K) + h * tyres
        if locked.any():
            A[locked, :] = 0.0
            A[:, locked] = 0.0
            A[locked, locked] = 1.0
            rhs[locked] = 0.0
            v[locked] = 0.0
        a = np.linalg.solve(A, rhs)
        v += h * a
        if slip is None:
            q += h * m.configuration_rate(q, v)
        else:
            q += h * slip.configuration_rate(q, v)
            th = self.odometry_pose[2]
            self.odometry_pose += h * np.array([v[0] * np.cos(th), v[0] * np.sin(th), v[1]])
        if m.has_arm:
            ia = np.arange(nv)[self._va]
            qa = q[self._qa]
            for k, i in enumerate(ia):
                lo, hi = self.limits[k]
                if qa[k] < lo or qa[k] > hi:
                    qa[k] = min(max(qa[k], lo), hi)
                    v[i] = 0.0
            q[self._qa] = qa


    def _firmware_servo(self, q: np.ndarray, v: np.ndarray, h: float, rhs: np.ndarray, D: np.ndarray,
                        locked: np.ndarray) -> None:
        """The Katana's own controllers: a tick every ``firmware.tick`` (PWM held between), the motors'
        torque from the held PWM and the joint rate (back-EMF damping implicit, as the friction)."""
        ia = np.arange(len(v))[self._va]
        qa = q[self._qa]
        if self.t + 0.5 * h >= self._next_tick:
            for k, (jm, ctl) in enumerate(zip(JOINT_MAP, self.controllers, strict=True)):
                if not self.arm_powered[k]:
                    ctl.reset(jm.to_kni(float(qa[k])))
                    continue
                lo, hi = self.limits[k]
                target = jm.to_kni(min(max(float(self.arm_target[k]), lo), hi))
                ctl.update(target, jm.to_kni(float(qa[k])), float(self.arm_vmax[k]), float(self.arm_amax[k]),
                           self.arm_gains[k])
                self.arm_set[k], self.arm_set_v[k] = jm.to_project(ctl.set_angle), jm.sign * ctl.set_rate
            self.ticks.append(self.t)
            self._next_tick += self.firmware.tick
        for k, (jm, ctl, i) in enumerate(zip(JOINT_MAP, self.controllers, ia, strict=True)):
            if not self.arm_powered[k]:
                locked[i] = not self.sag_when_off
                continue
            drive, damping = drive_torque(ctl.pwm, float(v[i]) / jm.sign, gear_ratio(ctl.config, self.firmware),
                                          self._torque_limits[k], self.firmware)
            rhs[i] += jm.sign * drive - damping * v[i]
            D[i] += damping


def tyre_damping(slip: SlipBaseModel, v: np.ndarray) -> np.ndarray:
    """``-d(tyre forces)/dv`` (nv x nv, positive semi-definite): the linearisation of the ``tanh`` law,
    ``dF_i/ds_i = -mu N_i sech^2(s_i/v_eps)/v_eps``, on (omega, v_lat) through ``s_i = v_lat + omega x_i``."""
    slide, _ = lateral_forces(v[0], v[1], v[-1], slip.contacts, slip.loads, slip.mu, slip.v_eps)
    k = slip.mu * slip.loads / (slip.v_eps * np.cosh(slide / slip.v_eps) ** 2)
    x = slip.contacts[:, 0]
    out = np.zeros((slip.nv, slip.nv))
    out[1, 1], out[1, -1] = np.sum(k * x * x), np.sum(k * x)
    out[-1, 1], out[-1, -1] = out[1, -1], np.sum(k)
    return out


class SimArm:
    """Katana motion model over a :class:`EmulatedRobot`: motors 1-3 are the plant's joints.

    Works in KNI motor angles, like every Katana motion model; motors 4-6 follow
    their trapezoidal setpoints exactly.
    """

    def __init__(self, plant: EmulatedRobot, configs: Sequence[MotorConfig] | None = None,
                 joint_map: Sequence[JointMapping] = JOINT_MAP) -> None:
        if not plant.model.has_arm:
            raise ValueError("the plant has no arm")
        self.plant = plant
        self.configs = tuple(configs or katana300_6m180())
        self.joint_map = tuple(joint_map)
        self._mapped = {jm.motor: (i, jm) for i, jm in enumerate(self.joint_map)}
        self._t = plant.t
        angles = plant.arm_angles
        self._extra = {c.motor: [0.5 * sum(c.angle_limits), 0.0] for c in self.configs if c.motor not in self._mapped}
        self._state = self._compose(angles, plant.arm_velocities)

    def _compose(self, angles: np.ndarray, rates: np.ndarray) -> ArmState:
        pos, vel = [], []
        for c in self.configs:
            if c.motor in self._mapped:
                i, jm = self._mapped[c.motor]
                pos.append(jm.to_kni(float(angles[i])))
                vel.append(float(rates[i]) / jm.sign)
            else:
                p, w = self._extra[c.motor]
                pos.append(p)
                vel.append(w)
        return ArmState(tuple(pos), tuple(vel))

    @property
    def state(self) -> ArmState:
        return self._state

    def step(self, dt: float, command: ArmCommand) -> ArmState:
        n = len(self.joint_map)
        target, powered, vmax, amax = [0.0] * n, [True] * n, [1.0] * n, [1.0] * n
        for k, c in enumerate(self.configs):
            if c.motor in self._mapped:
                i, jm = self._mapped[c.motor]
                target[i] = jm.to_project(command.target[k])
                powered[i] = command.powered[k]
                vmax[i], amax[i] = command.max_speed[k], command.max_accel[k]
            elif command.powered[k]:
                p, w = self._extra[c.motor]
                lo, hi = c.angle_limits
                p, w = trapezoid_step(p, w, command.target[k], command.max_speed[k], command.max_accel[k], dt)
                self._extra[c.motor] = [min(max(p, lo), hi), w]
        gains = None
        if command.gains is not None:
            gains = [MotorGains(*command.gains[k]) for k, c in enumerate(self.configs) if c.motor in self._mapped]
        self.plant.command_arm(target, powered, vmax, amax, gains)
        self._t += dt
        self.plant.advance_to(self._t)
        self._state = self._compose(self.plant.arm_angles, self.plant.arm_velocities)
        return self._state


class SimBase:
    """Pioneer motion model over a :class:`EmulatedRobot`: its wheel odometry (the true pose where nothing slides)."""

    def __init__(self, plant: EmulatedRobot) -> None:
        if not plant.model.has_base:
            raise ValueError("the plant has no base")
        self.plant = plant
        self._t = plant.t
        self._state = plant.wheel_odometry

    @property
    def state(self) -> BaseState:
        return self._state

    def step(self, dt: float, command: BaseCommand) -> BaseState:
        self.plant.command_base(command.v, command.omega)
        self._t += dt
        self.plant.advance_to(self._t)
        self._state = self.plant.wheel_odometry
        return self._state


def kni_angles(project: Sequence[float], joint_map: Sequence[JointMapping] = JOINT_MAP) -> list[float]:
    """Project angles th1..th3 (rad) -> KNI angles of motors 1..6 (motors 4..6 mid-range)."""
    out = [0.5 * sum(c.angle_limits) for c in katana300_6m180()]
    for jm, a in zip(joint_map, project, strict=True):
        out[jm.motor - 1] = jm.to_kni(a)
    return out


class EmulatedRobots:
    """Both emulators at the real baud rates, moved by one shared :class:`EmulatedRobot`.

    ``arm_url`` / ``base_url`` are the ports the drivers open: pty paths, or
    ``sim://`` links with ``transport="sim"``, where everything (firmware, wire,
    physics) runs on ``clock``, a :class:`~robot.hardware.clock.SimClock`, and the
    links time the bytes (the emulators do not throttle on top). Use as a context
    manager; :meth:`place` puts the robot somewhere at rest (between repeats of an
    experiment).

    Args:
        arm, pose: initial joint angles (rad) and base pose (m, m, rad).
        base_baud: the Pioneer's power-on baud (9600; a driver may switch to 38400).
        throttle: pace the emulators' output at their baud rates (pty, tcp).
        transport: ``"pty"``, ``"tcp"`` or ``"sim"``.
        clock: the emulators' clock (default real time; required for ``"sim"``).
        plant_kwargs: passed to :class:`EmulatedRobot`.
    """

    def __init__(self, arm: Sequence[float] = (0.0, 0.0, 0.0), pose: Sequence[float] = (0.0, 0.0, 0.0), *,
                 base_baud: int = 9600, throttle: bool = True, transport: str = "pty", clock: Clock | None = None,
                 **plant_kwargs: object) -> None:
        from robot.hardware.emulators import KatanaEmulator, PioneerEmulator

        throttle = throttle and transport != "sim"
        self.clock = clock
        self.plant = EmulatedRobot("mobile_manipulator", arm=arm, pose=pose, **plant_kwargs)  # type: ignore[arg-type]
        self.arm = KatanaEmulator(transport, baud=57600, throttle=throttle, calibrated=True, motion=SimArm(self.plant),
                                  clock=clock)
        self.base = PioneerEmulator(transport, baud=base_baud, throttle=throttle, motion=SimBase(self.plant), clock=clock)

    @property
    def arm_url(self) -> str:
        return self.arm.url

    @property
    def base_url(self) -> str:
        return self.base.url

    def start(self) -> EmulatedRobots:
        self.arm.start()
        self.base.start()
        return self

    def stop(self) -> None:
        self.base.stop()
        self.arm.stop()

    def place(self, arm: Sequence[float], pose: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Teleport the robot to rest at ``arm`` / ``pose``; the Katana's targets follow."""
        with self.arm._lock, self.plant.lock:
            self.plant.reset(arm, pose)
            kni = kni_angles(arm)
            for cfg, st, a in zip(self.arm.configs, self.arm.motors, kni, strict=True):
                st.target = round(cfg.angle_to_encoder_exact(a) + st.offset)

    def __enter__(self) -> EmulatedRobots:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _client_main(address: str, key_hex: str, kwargs_json: str) -> None:
    """Entry point of the child process of :class:`EmulatorProcess`."""
    import json
    from multiprocessing.connection import Client

    conn = Client(address, "AF_UNIX", authkey=bytes.fromhex(key_hex))
    kwargs = json.loads(kwargs_json)
    _serve(conn, {"arm": tuple(kwargs["arm"]), "pose": tuple(kwargs["pose"]), "base_baud": kwargs["base_baud"],
                  "base_model": kwargs.get("base_model", "no_slip"), "arm_servo": kwargs.get("arm_servo", "profile")})


def _serve(conn: object, kwargs: dict) -> None:
    """Child process: run :class:`EmulatedRobots` and answer :class:`EmulatorProcess` requests."""
    emu = EmulatedRobots(**kwargs).start()
    conn.send(("ready", emu.arm_url, emu.base_url))  # type: ignore[attr-defined]
    try:
        while True:
            msg = conn.recv()  # type: ignore[attr-defined]
            op, args = msg[0], msg[1:]
            if op == "stop":
                conn.send(None)  # type: ignore[attr-defined]
                return
            conn.send(_answer(emu, op, args))  # type: ignore[attr-defined]
    except (EOFError, OSError):
        return
    finally:
        emu.stop()


def _answer(emu: EmulatedRobots, op: str, args: tuple) -> object:
    if op == "place":
        emu.place(args[0], args[1])
        return None
    if op == "state":
        s = emu.plant.base_state
        return {"pose": (s.x, s.y, s.theta), "base_velocity": (s.v, s.omega), "arm": emu.plant.arm_angles.tolist(),
                "arm_set": emu.plant.arm_set.tolist(), "arm_modes": [m.mode.value for m in emu.arm.motors[:3]],
                "base_motors_enabled": emu.base.motors_enabled, "t": emu.plant.t}
    robot = emu.arm if args and args[0] == "arm" else emu.base
    if op == "drop_link":
        robot.drop_link()
        return None
    if op == "restore_link":
        robot.restore_link()
        return None
    if op == "received":
        with robot._lock:
            if robot is emu.arm:
                return [(t, bytes(c)) for t, c in emu.arm.requests]
            return [(t, c.number, c.arg if isinstance(c.arg, int) else None) for t, c in emu.base.commands]
    raise ValueError(f"unknown request {op!r}")


class EmulatorProcess:
    """:class:`EmulatedRobots` in a child process (its own interpreter, so the emulators keep
    their timing whatever the host loop does). Same pty URLs; faults and state by request.

    Times in :meth:`received` are ``time.monotonic()`` of the child (the same clock on Linux).
    """

    def __init__(self, arm: Sequence[float] = (0.0, 0.0, 0.0), pose: Sequence[float] = (0.0, 0.0, 0.0), *,
                 base_baud: int = 9600, startup_timeout: float = 90.0, base_model: str = "no_slip",
                 arm_servo: str = "profile") -> None:
        import json
        import os
        import secrets
        import subprocess
        import sys
        import tempfile
        from multiprocessing.connection import Listener

        self._dir = tempfile.mkdtemp(prefix="mmlab-emu-")
        address = os.path.join(self._dir, "ctl")
        key = secrets.token_bytes(16)
        listener = Listener(address, "AF_UNIX", authkey=key)
        self._lock = threading.Lock()
        kwargs = json.dumps({"arm": list(arm), "pose": list(pose), "base_baud": base_baud, "base_model": base_model,
                             "arm_servo": arm_servo})
        code = f"from robot.hardware.motion_sim import _client_main; _client_main({address!r}, {key.hex()!r}, {kwargs!r})"
        self.process = subprocess.Popen([sys.executable, "-c", code])
        try:
            listener._listener._socket.settimeout(startup_timeout)  # type: ignore[attr-defined]
            self._conn = listener.accept()
        except OSError as exc:
            self.process.kill()
            raise TimeoutError(f"the emulator process did not start: {exc}") from exc
        finally:
            listener.close()
        _, self.arm_url, self.base_url = self._conn.recv()

    def _call(self, *msg: object) -> object:
        with self._lock:
            self._conn.send(msg)
            return self._conn.recv()

    def place(self, arm: Sequence[float], pose: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Teleport the robot to rest."""
        self._call("place", tuple(arm), tuple(pose))

    def state(self) -> dict:
        """True plant state: base pose/velocity, arm angles, motor modes."""
        return self._call("state")  # type: ignore[return-value]

    def drop_link(self, robot: str) -> None:
        """``"arm"`` or ``"base"`` goes silent (pulled cable)."""
        self._call("drop_link", robot)

    def restore_link(self, robot: str) -> None:
        self._call("restore_link", robot)

    def received(self, robot: str) -> list:
        """Arm: (time, request bytes); base: (time, command number, int argument)."""
        return self._call("received", robot)  # type: ignore[return-value]

    def stop(self) -> None:
        """End the child process."""
        import shutil

        if self.process.poll() is None:
            with contextlib.suppress(EOFError, OSError):
                self._call("stop")
            try:
                self.process.wait(5.0)
            except Exception:
                self.process.kill()
                self.process.wait(2.0)
        with contextlib.suppress(OSError):
            self._conn.close()
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> EmulatorProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

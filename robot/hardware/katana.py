"""Katana 6M180 driver over pyserial (a device path or a ``socket://host:port`` URL).

Units at the API: project joint angles in rad, speeds in rad/s, accelerations
in rad/s^2, times in s. Raw motor-level methods take encoder counts.

Every exchange is one request and one fixed-length reply. A reply that is
short or fails its CRC is retried (``retries`` times); silence for
``link_timeout`` or a port error raises :class:`~robot.hardware.errors.LinkLostError`
and marks the link lost until :meth:`KatanaDriver.connect` is called again.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import TracebackType

import numpy as np
import serial

from robot.hardware import katana_protocol as kp
from robot.hardware.clock import Clock
from robot.hardware.errors import CollisionError, HardwareError, JointLimitError, LinkLostError, ProtocolError
from robot.hardware.katana_protocol import MotorConfig, MotorFlag, MotorReading, SlaveFirmware
from robot.hardware.simlink import open_port, port_clock


@dataclass(frozen=True)
class JointMapping:
    """Affine map between a KNI motor angle and a project joint angle: ``project = sign * kni + offset``."""

    joint: str
    motor: int
    sign: int
    offset: float
    """rad"""

    def to_project(self, kni_angle: float) -> float:
        """KNI motor angle (rad) -> project joint angle (rad)."""
        return self.sign * kni_angle + self.offset

    def to_kni(self, angle: float) -> float:
        """Project joint angle (rad) -> KNI motor angle (rad)."""
        return (angle - self.offset) / self.sign


JOINT_MAP: tuple[JointMapping, ...] = (
    JointMapping("waist", 1, +1, -math.pi),
    JointMapping("shoulder", 2, +1, 0.0),
    JointMapping("elbow", 3, +1, -math.pi),
)
"""Project joints th1..th3 <-> Katana motors 1..3.

Project convention (the thesis's DH table): th1 = waist about the vertical
axis (+ counter-clockwise seen from above), th2 = shoulder elevation from the
horizontal (+ up), th3 = elbow relative to link 2 in the same sense; all
zero = arm stretched out horizontally.

KNI angles (those of the configuration file, :class:`MotorConfig`) follow
KNI's 6M180 direct kinematics: link 2 makes ``theta2 - pi/2`` with the
vertical and link 3 a further ``theta3 - pi``, both leaning towards azimuth
``theta1``. So KNI theta2 = 0 is link 2 horizontal pointing towards azimuth
``theta1 + pi``, theta2 = 90 deg is straight up, and theta3 = 180 deg is
link 3 in line with link 2. Taking the project's forward direction as
azimuth ``theta1 + pi`` gives (the offsets the ROS katana_driver also applies
to motors 1 and 3):

* waist: th1 = theta1 - pi (KNI 180 deg is the middle of the waist range);
* shoulder: th2 = theta2 (KNI 0 = horizontal, 90 deg = straight up);
* elbow: th3 = theta3 - pi (KNI 180 deg = link 3 in line with link 2).

Resulting project ranges (Katana 300 config): waist -173.35..173.35 deg,
shoulder -18.75..124.25 deg, elbow -127.3..122.7 deg.
"""


def arm_joint_limits(configs: Sequence[MotorConfig] | None = None,
                     joint_map: Sequence[JointMapping] = JOINT_MAP) -> tuple[tuple[float, float], ...]:
    """(min, max) project angle of each mapped joint, rad (the motors' valid KNI angle ranges of the
    Katana 300 configuration; ``arm.joint_limits`` in the params file are these, rounded inwards)."""
    cfgs = {c.motor: c for c in (configs or kp.katana300_6m180())}
    out = []
    for jm in joint_map:
        a, b = (jm.to_project(x) for x in cfgs[jm.motor].angle_limits)
        out.append((min(a, b), max(a, b)))
    return tuple(out)


@dataclass(frozen=True)
class KatanaStats:
    """Exchange counters since connect."""

    transactions: int
    retries: int
    crc_errors: int
    short_replies: int
    timeouts: int


@dataclass(frozen=True)
class KatanaInfo:
    """What connect() learned about the controller."""

    master_firmware: tuple[int, int]
    slave_firmware: tuple[SlaveFirmware | None, ...]


class KatanaDriver:
    """KNI-protocol client for a Katana 300 6M180, joints 1-3 mapped to the project's th1..th3.

    Args:
        port: device path or pyserial URL (``socket://host:5566``).
        baudrate: 57600.
        address: controller address (24).
        motor3_encoders_per_cycle: 81408 (Katana 300), 94976 (slave firmware 1.xx).
        configs: full motor table (overrides ``motor3_encoders_per_cycle``).
        joint_map: project joint <-> motor table.
        reply_timeout: s to wait for one complete reply (KNI/ROS use 0.3 s; the default keeps
            loss detection under 0.2 s, raise it if a real arm answers slowly).
        retries: re-sends after a short or corrupt reply.
        link_timeout: s of silence after which the link is declared lost (checked between attempts).
        tolerance: counts within which a target counts as reached.
        clock: what time and waits mean (default: the port's, i.e. real time unless a ``sim://`` link).
    """

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = 57600,
        address: int = kp.DEFAULT_ADDRESS,
        motor3_encoders_per_cycle: int = kp.MOTOR3_ENCODERS_K300,
        configs: Sequence[MotorConfig] | None = None,
        joint_map: Sequence[JointMapping] = JOINT_MAP,
        reply_timeout: float = 0.07,
        retries: int = 3,
        link_timeout: float = 0.15,
        tolerance: int = 100,
        clock: Clock | None = None,
    ) -> None:
        self.port = port
        self.clock: Clock = clock or port_clock(port)
        self.baudrate = baudrate
        self.address = address
        self.configs: tuple[MotorConfig, ...] = tuple(configs) if configs is not None else kp.katana300_6m180(motor3_encoders_per_cycle)
        self.joint_map = tuple(joint_map)
        self.reply_timeout = reply_timeout
        self.retries = retries
        self.link_timeout = link_timeout
        self.tolerance = tolerance
        self.info: KatanaInfo | None = None
        self.calibrated = False
        self._ser: serial.SerialBase | None = None
        self._link_error: LinkLostError | None = None
        self._counts = dict.fromkeys(("transactions", "retries", "crc_errors", "short_replies", "timeouts"), 0)

    # -- lifecycle -------------------------------------------------------------------

    def connect(self, *, check_firmware: bool = True) -> KatanaInfo:
        """Open the port, read every motor's slave firmware (V) and the master firmware (B).

        With ``check_firmware`` a master version below 3 (not a Katana 300) raises ProtocolError.
        """
        self.close()
        self._link_error = None
        self._counts = dict.fromkeys(self._counts, 0)
        try:
            self._ser = open_port(self.port, baudrate=self.baudrate, timeout=self.reply_timeout)  # type: ignore[assignment]
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkLostError(f"cannot open {self.port}: {exc}") from exc
        try:
            slaves: list[SlaveFirmware | None] = []
            for cfg in self.configs:
                try:
                    slaves.append(self.slave_firmware(cfg.motor))
                except kp.FrameError:
                    slaves.append(None)
            master = self.master_firmware()
            if check_firmware and master[0] < 3:
                raise ProtocolError(f"master firmware {master[0]}.{master[1]} is not a Katana 300 (needs version >= 3)")
        except BaseException:
            self.close()
            raise
        self.info = KatanaInfo(master, tuple(slaves))
        return self.info

    def close(self) -> None:
        """Release the port (motors keep their last mode)."""
        ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()

    def __enter__(self) -> KatanaDriver:
        if self._ser is None:
            self.connect()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    @property
    def link_error(self) -> LinkLostError | None:
        """Why the link was declared lost, or None."""
        return self._link_error

    @property
    def stats(self) -> KatanaStats:
        """Exchange counters."""
        return KatanaStats(**self._counts)

    # -- transport -----------------------------------------------------------------------

    def _lost(self, reason: str) -> LinkLostError:
        if self._link_error is None:
            self._link_error = LinkLostError(f"Katana link lost: {reason}")
        return self._link_error

    def transact(self, command: bytes) -> bytes:
        """Send one request and return the checked reply body (retries on short/corrupt replies)."""
        if self._link_error is not None:
            raise self._link_error
        ser = self._ser
        if ser is None:
            raise LinkLostError("Katana not connected")
        request = kp.frame_request(command, self.address)
        size = kp.reply_size(command)
        start = self.clock.now()
        heard = False
        problem = "no reply"
        self._counts["transactions"] += 1
        for attempt in range(self.retries + 1):
            if attempt:
                self._counts["retries"] += 1
            try:
                ser.reset_input_buffer()
                ser.write(request)
                data = ser.read(size)
            except (serial.SerialException, OSError) as exc:
                raise self._lost(f"I/O error on {self.port}: {exc}") from exc
            if len(data) == size:
                try:
                    return kp.check_reply(data, command)
                except kp.FrameError as exc:
                    heard = True
                    problem = str(exc)
                    self._counts["crc_errors"] += 1
            elif data:
                heard = True
                problem = f"short reply ({len(data)} of {size} bytes)"
                self._counts["short_replies"] += 1
            else:
                self._counts["timeouts"] += 1
                elapsed = self.clock.now() - start
                if not heard and elapsed + self.reply_timeout > self.link_timeout:
                    raise self._lost(f"no reply to {command[:1]!r} for {elapsed:.3f} s")
        if not heard:
            raise self._lost(f"no reply to {command[:1]!r} after {self.retries + 1} attempts")
        raise ProtocolError(f"no valid reply to {command[:1]!r} after {self.retries + 1} attempts: {problem}")

    # -- identification ------------------------------------------------------------------

    def ping(self) -> float:
        """``Z`` echo; returns the round-trip time, s."""
        t = self.clock.now()
        self.transact(kp.cmd_echo())
        return self.clock.now() - t

    def master_firmware(self) -> tuple[int, int]:
        """``B``: (version, revision)."""
        return kp.decode_master_firmware(self.transact(kp.cmd_master_firmware()))

    def slave_firmware(self, motor: int) -> SlaveFirmware:
        """``V m 32``."""
        return kp.decode_slave_firmware(self.transact(kp.cmd_slave_firmware(motor)))

    def identification(self) -> str:
        """``Y``: identification text."""
        return kp.decode_identification(self.transact(kp.cmd_identification()))

    # -- motor level (encoder counts) ------------------------------------------------------

    def config(self, motor: int) -> MotorConfig:
        """Configuration of motor 1..6."""
        return self.configs[motor - 1]

    def read_motor(self, motor: int) -> MotorReading:
        """``D m``: status, position (counts), velocity (counts/10 ms), PWM."""
        return kp.decode_motor_reading(self.transact(kp.cmd_read_motor(motor)))

    def read_positions(self) -> tuple[int, ...]:
        """All six positions in one ``N 3 0`` request, counts."""
        return kp.decode_all_positions(self.transact(kp.cmd_read_all(kp.READ_ALL_POSITIONS)))

    def read_statuses(self) -> tuple[int, ...]:
        """All six status bytes in one ``N 1 0`` request."""
        return kp.decode_all_status(self.transact(kp.cmd_read_all(kp.READ_ALL_STATUS)))

    def _motor_command(self, motor: int, flag: int, position: int, set_actual: bool = False) -> None:
        body = self.transact(kp.cmd_motor(motor, flag, position, set_actual))
        try:
            kp.check_ok(body)
        except kp.FrameError as exc:
            raise ProtocolError(f"motor {motor}: {exc}") from exc

    def check_motor_target(self, motor: int, counts: int, joint: str | None = None) -> None:
        """Raise JointLimitError if ``counts`` lies outside the motor's encoder range."""
        cfg = self.config(motor)
        lo, hi = cfg.encoder_range
        if not lo <= counts <= hi:
            name = joint or cfg.name
            a_lo, a_hi = self._project_limits_deg(motor)
            raise JointLimitError(
                f"{name} (motor {motor}) target {counts} counts outside the encoder range {lo}..{hi} counts"
                + (f" ({a_lo:.2f}..{a_hi:.2f} deg)" if a_lo is not None else "")
            )

    def _project_limits_deg(self, motor: int) -> tuple[float | None, float | None]:
        for jm in self.joint_map:
            if jm.motor == motor:
                lo, hi = self.joint_limits(jm.joint)
                return math.degrees(lo), math.degrees(hi)
        return None, None

    def set_motor_target(self, motor: int, counts: int) -> None:
        """``C m 24 counts``: move motor to an encoder target (range-checked)."""
        self.check_motor_target(motor, counts)
        self._motor_command(motor, MotorFlag.ON, counts)

    def set_motor_targets(self, targets: Mapping[int, int]) -> None:
        """Several ``C m 24`` requests; all targets are checked before any is sent."""
        for motor, counts in targets.items():
            self.check_motor_target(motor, counts)
        for motor, counts in targets.items():
            self._motor_command(motor, MotorFlag.ON, counts)

    def set_actual_position(self, motor: int, counts: int, flag: int = MotorFlag.FREEZE) -> None:
        """``C m+128 flag counts``: overwrite the encoder counter."""
        self._motor_command(motor, flag, counts, set_actual=True)

    def freeze_motor(self, motor: int, counts: int | None = None) -> None:
        """``C m 8 pos``: hold ``counts`` (default: the current position)."""
        pos = self.read_motor(motor).position if counts is None else counts
        self._motor_command(motor, MotorFlag.FREEZE, pos)

    def motor_off(self, motor: int) -> None:
        """``C m 0 pos``: unpower the motor (the arm may sag)."""
        self._motor_command(motor, MotorFlag.OFF, self.read_motor(motor).position)

    def motors_on(self, motors: Iterable[int] | None = None) -> None:
        """Switch motors on safely: read each position, then FREEZE there (KNI ``switchRobotOn``)."""
        for m in self._motors(motors):
            self.freeze_motor(m)

    def motors_off(self, motors: Iterable[int] | None = None) -> None:
        """Unpower motors."""
        for m in self._motors(motors):
            self.motor_off(m)

    freeze = motors_on

    def unblock(self, motor: int) -> None:
        """Clear a collision (status 40): FREEZE at the current position."""
        self.freeze_motor(motor)

    def _motors(self, motors: Iterable[int] | None) -> list[int]:
        return [c.motor for c in self.configs] if motors is None else list(motors)

    def set_speed_limit(self, motor: int, positive: int, negative: int | None = None) -> None:
        """``S m 3``: speed limits, counts per 10 ms (1..255)."""
        neg = positive if negative is None else negative
        for v in (positive, neg):
            if not 1 <= v <= 255:
                raise ValueError(f"speed limit {v} outside 1..255 counts/10 ms")
        self.transact(kp.cmd_speed_limits(motor, positive, neg))

    def set_accel_limit(self, motor: int, accel: int) -> None:
        """``S m 4``: acceleration limit, counts per (10 ms)^2 (1..255; 1 or 2 in practice)."""
        if not 1 <= accel <= 255:
            raise ValueError(f"acceleration limit {accel} outside 1..255")
        self.transact(kp.cmd_accel_limit(motor, accel))

    def set_crash_limit(self, motor: int, counts: int, linear: bool = False) -> None:
        """``S m 5`` (or 6 for linear moves): position-collision limit, counts."""
        self.transact(kp.cmd_crash_limit(motor, counts, linear))

    def set_crash_limits_enabled(self, enabled: bool) -> None:
        """``A 0 1`` / ``A 0 0``: collision detection on all motors."""
        self.transact(kp.cmd_crash_limits_enable(enabled))

    def wait_for_motors(
        self,
        targets: Mapping[int, int],
        *,
        timeout: float = 10.0,
        poll_interval: float = 0.02,
        tolerance: int | None = None,
    ) -> tuple[int, ...]:
        """Poll ``N 3 0`` and ``N 1 0`` until every motor is within ``tolerance`` counts of its target.

        Raises CollisionError on status 40, TimeoutError after ``timeout`` s.
        """
        tol = self.tolerance if tolerance is None else tolerance
        deadline = self.clock.now() + timeout
        while True:
            positions = self.read_positions()
            status = self.read_statuses()
            crashed = [m for m in targets if status[m - 1] == kp.MotorStatus.CRASHED]
            if crashed:
                raise CollisionError(f"collision on motor(s) {crashed}; unblock before moving again")
            if all(abs(positions[m - 1] - t) <= tol for m, t in targets.items()):
                return positions
            if self.clock.now() > deadline:
                errors = {m: positions[m - 1] - t for m, t in targets.items()}
                raise TimeoutError(f"motors did not reach their targets within {timeout} s (errors in counts: {errors})")
            self.clock.sleep(poll_interval)

    # -- joint level (project angles, rad) -------------------------------------------------

    def _joint(self, joint: int | str) -> JointMapping:
        if isinstance(joint, str):
            for jm in self.joint_map:
                if jm.joint == joint:
                    return jm
            raise KeyError(f"unknown joint {joint!r}; joints are {[j.joint for j in self.joint_map]}")
        return self.joint_map[joint]

    def joint_limits(self, joint: int | str) -> tuple[float, float]:
        """(min, max) project angle reachable within the encoder range, rad."""
        jm = self._joint(joint)
        cfg = self.config(jm.motor)
        a, b = (jm.to_project(cfg.encoder_to_angle(c)) for c in cfg.encoder_range)
        return (min(a, b), max(a, b))

    def joint_to_counts(self, joint: int | str, angle: float) -> int:
        """Project angle (rad) -> encoder target, range-checked (JointLimitError names joint and limit)."""
        jm = self._joint(joint)
        cfg = self.config(jm.motor)
        counts = cfg.angle_to_encoder(jm.to_kni(angle))
        lo, hi = cfg.encoder_range
        if not lo <= counts <= hi:
            a_lo, a_hi = self.joint_limits(joint)
            raise JointLimitError(
                f"{jm.joint} target {math.degrees(angle):.2f} deg ({counts} counts) outside its limits "
                f"{math.degrees(a_lo):.2f}..{math.degrees(a_hi):.2f} deg (motor {jm.motor} encoder range {lo}..{hi})"
            )
        return counts

    def counts_to_joint(self, joint: int | str, counts: float) -> float:
        """Encoder counts -> project angle, rad."""
        jm = self._joint(joint)
        return jm.to_project(self.config(jm.motor).encoder_to_angle(counts))

    def read_joint_angles(self) -> np.ndarray:
        """Project angles [th1, th2, th3] (rad) from a single ``N 3 0`` request."""
        positions = self.read_positions()
        return np.array([self.counts_to_joint(i, positions[jm.motor - 1]) for i, jm in enumerate(self.joint_map)])

    def set_joint_target(self, joint: int | str, angle: float) -> None:
        """Move one project joint to ``angle`` (rad)."""
        jm = self._joint(joint)
        self._motor_command(jm.motor, MotorFlag.ON, self.joint_to_counts(joint, angle))

    def set_joint_targets(self, angles: Sequence[float]) -> dict[int, int]:
        """Move all project joints (rad); every target is checked before any is sent. Returns motor -> counts."""
        if len(angles) != len(self.joint_map):
            raise ValueError(f"expected {len(self.joint_map)} joint angles, got {len(angles)}")
        targets = {jm.motor: self.joint_to_counts(i, a) for i, (jm, a) in enumerate(zip(self.joint_map, angles, strict=True))}
        for motor, counts in targets.items():
            self._motor_command(motor, MotorFlag.ON, counts)
        return targets

    def move_joints(self, angles: Sequence[float], *, timeout: float = 10.0, poll_interval: float = 0.02) -> np.ndarray:
        """set_joint_targets, then wait until reached; returns the final project angles."""
        targets = self.set_joint_targets(angles)
        positions = self.wait_for_motors(targets, timeout=timeout, poll_interval=poll_interval)
        return np.array([self.counts_to_joint(i, positions[jm.motor - 1]) for i, jm in enumerate(self.joint_map)])

    def set_joint_speed_limit(self, joint: int | str, speed: float) -> int:
        """Speed limit of a joint, rad/s (rounded to counts/10 ms, 1..255); returns the counts sent."""
        jm = self._joint(joint)
        counts = max(1, min(255, round(self.config(jm.motor).speed_to_counts(speed))))
        self.set_speed_limit(jm.motor, counts)
        return counts

    def set_joint_accel_limit(self, joint: int | str, accel: float) -> int:
        """Acceleration limit of a joint, rad/s^2 (rounded to counts/(10 ms)^2, 1..255); returns the counts sent."""
        jm = self._joint(joint)
        counts = max(1, min(255, round(self.config(jm.motor).accel_to_counts(accel))))
        self.set_accel_limit(jm.motor, counts)
        return counts

    # -- calibration ------------------------------------------------------------------------

    def calibrate(
        self,
        *,
        speed: int = 25,
        accel: int = 1,
        operating_speed: Mapping[int, int] | None = None,
        operating_accel: Mapping[int, int] | None = None,
        poll_interval: float = 0.3,
        timeout: float = 60.0,
    ) -> tuple[int, ...]:
        """Katana 300 host-driven calibration of all six motors against their stoppers.

        Sequence: crash limits off (``A 0 0``); ``C m+128 24 0`` on every motor;
        then per motor in configuration order: acceleration ``accel`` and speed
        ``speed`` (counts per 10 ms), counter set to the far extreme opposite
        the search direction (``C m+128 8 -+31000``), target beyond the stopper
        (``C m 24 +-32000``), ``D m`` polled every ``poll_interval`` s until two
        consecutive zero velocities, ``C m+128 8 0``, operating limits
        restored (default: the configuration's), counter set to the
        encoderOffset (``C m+128 24 offset``) and a move to the
        post-calibration position; finally crash limits on (``A 0 1``).
        Returns the final positions (counts).
        """
        self.calibrated = False
        self.set_crash_limits_enabled(False)
        for cfg in self.configs:
            self.set_actual_position(cfg.motor, 0, MotorFlag.ON)
        for cfg in kp.calibration_sequence(self.configs):
            m = cfg.motor
            self.set_accel_limit(m, accel)
            self.set_speed_limit(m, speed, speed)
            self.set_actual_position(m, -31000 * cfg.calibration_search, MotorFlag.FREEZE)
            self._motor_command(m, MotorFlag.ON, 32000 * cfg.calibration_search)
            self._wait_for_stopper(m, poll_interval, timeout)
            self.set_actual_position(m, 0, MotorFlag.FREEZE)
            op_speed = (operating_speed or {}).get(m, cfg.speed_limit)
            self.set_speed_limit(m, op_speed, op_speed)
            self.set_accel_limit(m, (operating_accel or {}).get(m, cfg.accel_limit))
            self.set_actual_position(m, cfg.encoder_offset, MotorFlag.ON)
            self._motor_command(m, MotorFlag.ON, cfg.encoder_position_after)
            self.wait_for_motors({m: cfg.encoder_position_after}, timeout=timeout, poll_interval=min(poll_interval, 0.05))
        self.set_crash_limits_enabled(True)
        self.calibrated = True
        return self.read_positions()

    def _wait_for_stopper(self, motor: int, poll_interval: float, timeout: float) -> None:
        deadline = self.clock.now() + timeout
        previous: int | None = None
        while True:
            self.clock.sleep(poll_interval)
            velocity = self.read_motor(motor).velocity
            if previous is not None and previous == 0 and velocity == 0:
                return
            previous = velocity
            if self.clock.now() > deadline:
                raise HardwareError(f"motor {motor} did not reach its stopper within {timeout} s")

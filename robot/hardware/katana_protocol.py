"""Katana (KNI "serial CRC") wire protocol and the 6M180 encoder configuration.

Pure functions and small data classes, no I/O.

Request (host -> arm)::

    0x01  ADDR  N  CMD[0..N-1]  CRC_hi CRC_lo

Reply (arm -> host), no header::

    R[0..M-1]  CRC_hi CRC_lo

N and M are fixed per command letter (:data:`COMMAND_SIZES`); the CRC is
CRC-16/ARC over the command (or reply) bytes only, sent high byte first.
Multi-byte values are big-endian signed 16-bit. R[0] is the command letter
in lower case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

LEAD = 0x01
DEFAULT_ADDRESS = 24
NUM_MOTORS = 6
TIME_UNIT = 0.01
"""s, the firmware's time unit for speed (counts per unit) and acceleration (counts per unit^2)."""

COMMAND_SIZES: dict[int, tuple[int, int]] = {
    ord("B"): (1, 3),
    ord("X"): (1, 181),
    ord("Y"): (1, 84),
    ord("Z"): (1, 1),
    ord("C"): (5, 3),
    ord("D"): (2, 8),
    ord("N"): (3, 13),
    ord("V"): (3, 13),
    ord("S"): (6, 6),
    ord("A"): (3, 2),
    ord("E"): (2, 18),
    ord("G"): (14, 2),
    ord("G") + 128: (3, 2),
    ord("H"): (75, 3),
    ord("T"): (5, 2),
    ord("M"): (5, 4),
    ord("I"): (2, 3),
}
"""Command byte -> (request size N incl. the letter, reply size M excl. CRC)."""


class MotorFlag(IntEnum):
    """Motor-command flags of the ``C`` command."""

    OFF = 0
    CALIB = 4
    FREEZE = 8
    ON = 24
    CLEAR_MOVEBUFFER = 32


class MotorStatus(IntEnum):
    """Motor status bytes returned by ``D`` and ``N 1 0``."""

    OFF = 0
    STOPPER = 1
    MAX_POS = 2
    MIN_POS_OR_CALIBRATING = 4
    HOLDING = 8
    FOLLOWING = 16
    ON = 24
    CRASHED = 40
    POLY_ENDED = 88
    INVALID = 128
    LINEAR_ENDED = 152


class SetParam(IntEnum):
    """Sub-commands of the ``S`` command."""

    GAINS = 1
    PWM_LIMITS = 2
    SPEED_LIMITS = 3
    ACCEL_LIMIT = 4
    CRASH_LIMIT = 5
    CRASH_LIMIT_LINEAR = 6
    SPEED_COLLISION = 7
    FORCE_LIMIT = 10


class FrameError(ValueError):
    """A request or reply that violates the framing (length, CRC, letter)."""


# ---------------------------------------------------------------------------
# CRC and framing


def crc16(data: bytes) -> int:
    """CRC-16/ARC (poly 0x8005 reflected, init 0, no final XOR)."""
    crc = 0
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def _crc_bytes(data: bytes) -> bytes:
    c = crc16(data)
    return bytes([c >> 8, c & 0xFF])


def frame_request(command: bytes, address: int = DEFAULT_ADDRESS) -> bytes:
    """Complete request: lead byte, address, length, command bytes, CRC."""
    if not command:
        raise ValueError("empty command")
    return bytes([LEAD, address & 0xFF, len(command)]) + bytes(command) + _crc_bytes(command)


def frame_reply(body: bytes) -> bytes:
    """Complete reply: body followed by its CRC."""
    return bytes(body) + _crc_bytes(body)


def reply_size(command: bytes) -> int:
    """Total reply length on the wire (M + 2) for a command."""
    return COMMAND_SIZES[command[0]][1] + 2


def check_reply(data: bytes, command: bytes) -> bytes:
    """Verify a reply to ``command`` (length, CRC, lower-case letter); return its body."""
    size = reply_size(command)
    if len(data) != size:
        raise FrameError(f"reply to {_name(command)} has {len(data)} bytes, expected {size}")
    body = data[:-2]
    if crc16(body) != (data[-2] << 8) | data[-1]:
        raise FrameError(f"CRC mismatch in reply to {_name(command)}")
    expected = command[0] | 0x20 if 0x41 <= command[0] <= 0x5A else command[0]
    if body[0] != expected:
        raise FrameError(f"reply to {_name(command)} starts with 0x{body[0]:02X}")
    return body


def _name(command: bytes) -> str:
    c = command[0]
    return f"'{chr(c)}'" if 0x41 <= c <= 0x5A else f"0x{c:02X}"


def _be16(value: int) -> bytes:
    value = int(value)
    if not -32768 <= value <= 32767:
        raise ValueError(f"{value} does not fit a signed 16-bit field")
    return (value & 0xFFFF).to_bytes(2, "big")


def _s16(data: bytes, i: int) -> int:
    return int.from_bytes(data[i : i + 2], "big", signed=True)


@dataclass
class RequestStats:
    """Counters of a request stream seen by an arm."""

    requests: int = 0
    bad_crc: int = 0
    bad_size: int = 0
    skipped_bytes: int = 0
    truncated: int = 0


class RequestFramer:
    """Incremental parser of host requests (used by the emulator).

    Yields (address, command bytes) for every request whose length matches the
    command table and whose CRC is right; anything else is skipped one byte at
    a time. A partial request idle for ``stale_after`` s is discarded.
    """

    def __init__(self, stale_after: float | None = 0.05) -> None:
        self.stale_after = stale_after
        self.stats = RequestStats()
        self._buf = bytearray()
        self._last_rx: float | None = None

    def feed(self, data: bytes, now: float | None = None) -> list[tuple[int, bytes]]:
        """Add received bytes; return complete valid requests."""
        if now is not None:
            stale = self.stale_after is not None and self._last_rx is not None and now - self._last_rx > self.stale_after
            if stale and self._buf:
                self.stats.truncated += 1
                self._buf.clear()
            if data:
                self._last_rx = now
        self._buf += data
        out: list[tuple[int, bytes]] = []
        buf = self._buf
        while True:
            i = buf.find(bytes([LEAD]))
            if i < 0:
                self.stats.skipped_bytes += len(buf)
                buf.clear()
                return out
            if i:
                self.stats.skipped_bytes += i
                del buf[:i]
            if len(buf) < 4:
                return out
            n = buf[2]
            sizes = COMMAND_SIZES.get(buf[3])
            if sizes is None or sizes[0] != n:
                self.stats.bad_size += 1
                del buf[:1]
                continue
            if len(buf) < n + 5:
                return out
            cmd = bytes(buf[3 : 3 + n])
            if crc16(cmd) != (buf[3 + n] << 8) | buf[4 + n]:
                self.stats.bad_crc += 1
                del buf[:1]
                continue
            self.stats.requests += 1
            out.append((buf[1], cmd))
            del buf[: n + 5]


# ---------------------------------------------------------------------------
# Command encoders (command bytes; wrap them with frame_request)


def cmd_echo() -> bytes:
    """``Z``: echo / ping."""
    return b"Z"


def cmd_master_firmware() -> bytes:
    """``B``: master firmware version."""
    return b"B"


def cmd_identification() -> bytes:
    """``Y``: identification text."""
    return b"Y"


def _check_motor(motor: int, allow_all: bool = False) -> None:
    lo = 0 if allow_all else 1
    if not lo <= motor <= NUM_MOTORS:
        raise ValueError(f"motor number {motor} outside {lo}..{NUM_MOTORS}")


def cmd_motor(motor: int, flag: int, position: int, set_actual: bool = False) -> bytes:
    """``C``: set target position and mode; with ``set_actual`` overwrite the encoder count instead.

    ``motor`` 0 addresses all motors (CLEAR_MOVEBUFFER, CALIB).
    """
    _check_motor(motor, allow_all=not set_actual)
    return bytes([ord("C"), motor + (128 if set_actual else 0), int(flag)]) + _be16(position)


def cmd_read_motor(motor: int) -> bytes:
    """``D m``: status, position, velocity and PWM of one motor."""
    _check_motor(motor)
    return bytes([ord("D"), motor])


READ_ALL_STATUS = 1
READ_ALL_POSITIONS = 3


def cmd_read_all(sub: int) -> bytes:
    """``N sub 0``: sub 3 = all positions, sub 1 = all status bytes."""
    return bytes([ord("N"), sub, 0])


def cmd_slave_firmware(motor: int) -> bytes:
    """``V m 32``: slave (motor controller) firmware."""
    _check_motor(motor)
    return bytes([ord("V"), motor, 32])


def cmd_set_param(motor: int, sub: int, p1: int, p2: int = 0, p3: int = 0) -> bytes:
    """``S m sub p1 p2 p3`` with raw parameter bytes."""
    _check_motor(motor)
    for p in (p1, p2, p3):
        if not 0 <= p <= 255:
            raise ValueError(f"S parameter byte {p} outside 0..255")
    return bytes([ord("S"), motor, sub, p1, p2, p3])


def cmd_speed_limits(motor: int, positive: int, negative: int | None = None) -> bytes:
    """``S m 3 pos neg 0``: speed limits, encoder counts per 10 ms (1..255)."""
    neg = positive if negative is None else negative
    return cmd_set_param(motor, SetParam.SPEED_LIMITS, positive, neg, 0)


def cmd_accel_limit(motor: int, accel: int) -> bytes:
    """``S m 4 a 0 0``: acceleration limit, counts per (10 ms)^2."""
    return cmd_set_param(motor, SetParam.ACCEL_LIMIT, accel, 0, 0)


def cmd_crash_limit(motor: int, limit: int, linear: bool = False) -> bytes:
    """``S m 5|6 hi lo 0``: position-collision limit, encoder counts."""
    hi, lo = _be16(limit)
    sub = SetParam.CRASH_LIMIT_LINEAR if linear else SetParam.CRASH_LIMIT
    return cmd_set_param(motor, sub, hi, lo, 0)


def cmd_crash_limits_enable(enabled: bool, who: int = 0) -> bytes:
    """``A who on``: collision detection on/off (KNI always sends who = 0)."""
    return bytes([ord("A"), who, 1 if enabled else 0])


# ---------------------------------------------------------------------------
# Reply decoders (bodies from check_reply)


@dataclass(frozen=True)
class MotorReading:
    """``d`` reply: raw motor state."""

    motor: int
    status: int
    position: int
    """encoder counts"""
    velocity: int
    """counts per 10 ms"""
    pwm: int


@dataclass(frozen=True)
class SlaveFirmware:
    """``v`` reply."""

    motor: int
    version: int
    subversion: int
    revision: int
    controller_type: int
    """0 = position controller, 1 = current controller"""
    subtype: int


def decode_motor_reading(body: bytes) -> MotorReading:
    """Decode a ``d`` reply body."""
    if body[1] == 0:
        raise FrameError("'d' reply reports failure (byte 1 is zero)")
    return MotorReading(body[1], body[2], _s16(body, 3), _s16(body, 5), body[7])


def decode_all_positions(body: bytes) -> tuple[int, ...]:
    """Decode an ``n`` reply to ``N 3 0``: six positions, motor 1 first."""
    return tuple(_s16(body, 1 + 2 * k) for k in range(NUM_MOTORS))


def decode_all_status(body: bytes) -> tuple[int, ...]:
    """Decode an ``n`` reply to ``N 1 0``: six status bytes, motor 1 first."""
    return tuple(body[1 : 1 + NUM_MOTORS])


def decode_master_firmware(body: bytes) -> tuple[int, int]:
    """Decode a ``b`` reply: (version, revision)."""
    return body[1], body[2]


def decode_slave_firmware(body: bytes) -> SlaveFirmware:
    """Decode a ``v`` reply."""
    if body[1] == 0:
        raise FrameError("'v' reply reports failure (byte 1 is zero)")
    return SlaveFirmware(body[1], body[3], body[4], body[5], body[6], body[7])


def decode_identification(body: bytes) -> str:
    """Decode a ``y`` reply: identification text without padding."""
    return body[1:].split(b"\x00", 1)[0].decode("latin-1").strip()


def check_ok(body: bytes) -> None:
    """Raise FrameError if byte 1 of a ``c``/``s`` reply is zero."""
    if len(body) > 1 and body[1] == 0:
        raise FrameError(f"'{chr(body[0])}' reply reports failure (byte 1 is zero)")


# ---------------------------------------------------------------------------
# Encoder configuration of the 6M180


@dataclass(frozen=True)
class MotorConfig:
    """Per-motor values of a KNI configuration file, angles in rad.

    KNI conversion (``direction`` = +1 or -1)::

        encoder = encoder_offset + direction * encoders_per_cycle * (angle_offset - angle) / 2pi

    Valid angles run from ``angle_offset`` to ``angle_offset + angle_range``;
    the encoder sits at ``encoder_offset`` at the calibration stopper.
    """

    motor: int
    name: str
    encoders_per_cycle: int
    encoder_offset: int
    angle_offset: float
    angle_range: float
    direction: int
    calibration_order: int
    calibration_search: int
    """+1 = search the stopper towards increasing counts, -1 = decreasing"""
    encoder_position_after: int
    """target after calibration, counts"""
    speed_limit: int = 25
    """counts per 10 ms"""
    accel_limit: int = 1
    """counts per (10 ms)^2"""
    crash_limit: int = 800
    """counts"""
    kspeed: int = 15
    """speed compensator's factor (``kspeed_nmp``, firmware units; :mod:`robot.hardware.firmware`)"""
    kpos: int = 2
    """position compensator's factor (``kpos_nmp``)"""
    ki: int = 100
    """integral divisor (``kI_nmp``): the output's running sum / ki is added to the output"""
    pwm_pos: int = 100
    """PWM limit, positive (``maxppwm_nmp``; 70 = 100 % duty)"""
    pwm_neg: int = 100
    """PWM limit, negative (``maxnpwm_nmp``)"""

    @property
    def counts_per_rad(self) -> float:
        """Encoder counts per radian of motor rotation."""
        return self.encoders_per_cycle / (2.0 * math.pi)

    def angle_to_encoder_exact(self, angle: float) -> float:
        """Encoder value of a KNI angle (rad), unrounded."""
        return self.encoder_offset + self.direction * self.counts_per_rad * (self.angle_offset - angle)

    def angle_to_encoder(self, angle: float) -> int:
        """Encoder value of a KNI angle (rad), rounded to the nearest count."""
        return round(self.angle_to_encoder_exact(angle))

    def encoder_to_angle(self, encoder: float) -> float:
        """KNI angle (rad) of an encoder value."""
        return self.angle_offset - (encoder - self.encoder_offset) / (self.counts_per_rad * self.direction)

    @property
    def angle_limits(self) -> tuple[float, float]:
        """(min, max) valid KNI angle, rad."""
        a, b = self.angle_offset, self.angle_offset + self.angle_range
        return (min(a, b), max(a, b))

    @property
    def encoder_range(self) -> tuple[int, int]:
        """(min, max) valid encoder counts, rounded inwards and clipped to int16."""
        a = self.angle_to_encoder_exact(self.angle_offset)
        b = self.angle_to_encoder_exact(self.angle_offset + self.angle_range)
        lo, hi = min(a, b), max(a, b)
        return (max(-32768, math.ceil(lo - 1e-9)), min(32767, math.floor(hi + 1e-9)))

    def speed_to_counts(self, speed: float) -> float:
        """rad/s -> counts per 10 ms (magnitude, no direction)."""
        return abs(speed) * self.counts_per_rad * TIME_UNIT

    def counts_to_speed(self, counts: float) -> float:
        """counts per 10 ms -> rad/s (magnitude)."""
        return abs(counts) / (self.counts_per_rad * TIME_UNIT)

    def accel_to_counts(self, accel: float) -> float:
        """rad/s^2 -> counts per (10 ms)^2 (magnitude)."""
        return abs(accel) * self.counts_per_rad * TIME_UNIT**2

    def counts_to_accel(self, counts: float) -> float:
        """counts per (10 ms)^2 -> rad/s^2 (magnitude)."""
        return abs(counts) / (self.counts_per_rad * TIME_UNIT**2)


MOTOR3_ENCODERS_K300 = 81408
"""Katana 300 motor-3 encodersPerCycle."""
MOTOR3_ENCODERS_SLAVE_FW1 = 94976
"""Motor-3 encodersPerCycle with slave firmware 1.xx."""
MOTOR3_ENCODERS_K400 = 47488
"""Katana 400/450 motor-3 encodersPerCycle."""


def katana300_6m180(motor3_encoders_per_cycle: int = MOTOR3_ENCODERS_K300) -> tuple[MotorConfig, ...]:
    """Motor table of ``configfiles300/katana6M180.cfg`` (address 24, type 300).

    Speed and acceleration limits are the file's ``maxpspeed_nmp``/``maxnspeed_nmp`` (30 counts/10 ms
    on motor 1, 25 on the others) and ``maxaccel_nmp`` (1 count/(10 ms)^2), which KNI's init sends and
    the emulated controller powers up with (katana-serial.md, section 5); the controller's
    ``kspeed_nmp``/``kpos_nmp``/``kI_nmp`` and ``maxppwm_nmp``/``maxnpwm_nmp`` of motors 1-3 from the same
    file (motors 4-6 keep motor 1's: the fact sheet tabulates 1-3 only)."""
    d = math.radians
    return (
        MotorConfig(1, "base", 51200, 31000, d(6.65), d(346.7), +1, 5, +1, 30000, speed_limit=30),  # kspeed 15, 100/100
        MotorConfig(2, "shoulder", 94976, -31000, d(124.25), d(-143.0), +1, 0, -1, -30000, kspeed=7, pwm_pos=127,
                    pwm_neg=127),
        MotorConfig(3, "elbow", motor3_encoders_per_cycle, -31000, d(52.7), d(250.0), -1, 1, -1, -30000),
        MotorConfig(4, "wrist pitch", 51200, 31000, d(63.5), d(233.0), +1, 2, +1, 30000),
        MotorConfig(5, "wrist roll", 51200, 31000, d(8.5), d(344.0), +1, 3, +1, 30000),
        MotorConfig(6, "gripper", 51200, 31000, d(-123.2), d(337.0), +1, 4, +1, 30000),
    )


def calibration_sequence(configs: tuple[MotorConfig, ...]) -> tuple[MotorConfig, ...]:
    """Motors in calibration order."""
    return tuple(sorted(configs, key=lambda c: c.calibration_order))

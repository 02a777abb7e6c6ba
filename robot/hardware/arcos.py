"""Pioneer ARCOS/P2OS client-server protocol: framing, commands, SIP and CONFIG packets.

Pure functions and small data classes, no I/O. Wire format (both directions)::

    0xFA 0xFB  N  payload (N-2 bytes)  CHK_hi CHK_lo

N counts the payload plus the two checksum bytes. Integers inside the payload
are little-endian; the checksum is sent most significant byte first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

DEFAULT_TRANS_ACCEL = 0.3
"""m/s^2: P3-AT TRANSACCEL = TRANSDECEL when the client sends no SETA (300 mm/s^2: the ARCOS/MobileSim
session default and MobileSim's p3at model; the factory FLASH value was not found, pioneer-arcos.md)"""
DEFAULT_ROT_ACCEL = math.radians(100.0)
"""rad/s^2: ROTACCEL = ROTDECEL when the client sends no SETRA (100 deg/s^2, same sources)"""

HEADER = b"\xfa\xfb"
ARGINT = 0x3B
"""Argument type byte: non-negative integer, 2 bytes LE."""
ARGNINT = 0x1B
"""Argument type byte: negative integer, absolute value as 2 bytes LE."""
ARGSTR = 0x2B
"""Argument type byte: string, one length byte then the characters."""
MAX_COUNT = 249
"""Largest byte count N the protocol allows."""
MAX_PAYLOAD = 198
"""Largest payload this module emits (keeps whole packets at or under 200 bytes)."""
INT_LIMIT = 32767
"""Magnitude limit of an integer argument."""


class Command(IntEnum):
    """Client command numbers (ARCOS)."""

    PULSE = 0
    OPEN = 1
    CLOSE = 2
    POLLING = 3
    ENABLE = 4
    SETA = 5
    SETV = 6
    SETO = 7
    MOVE = 8
    ROTATE = 9
    SETRV = 10
    VEL = 11
    HEAD = 12
    DHEAD = 13
    SAY = 15
    JOYINFO = 17
    CONFIG = 18
    ENCODER = 19
    SETRVDIR = 20
    RVEL = 21
    DCHEAD = 22
    SETRA = 23
    SONAR = 28
    STOP = 29
    DIGOUT = 30
    VEL2 = 32
    GRIPPER = 33
    ADSEL = 35
    IOREQUEST = 40
    BUMPSTALL = 44
    JOYDRIVE = 47
    HOSTBAUD = 50
    ESTOP = 55
    GYRO = 58


SYNC0 = Command.PULSE
SYNC1 = Command.OPEN
SYNC2 = Command.CLOSE


class PacketType(IntEnum):
    """Server packet type bytes (payload byte 0)."""

    SYNC0 = 0x00
    SYNC1 = 0x01
    SYNC2 = 0x02
    CONFIG = 0x20
    SIP_STOPPED = 0x32
    SIP_MOVING = 0x33
    ENCODER = 0x90


SIP_TYPES = frozenset(range(0x30, 0x35))
"""Packet types accepted as a standard motor SIP."""

BAUD_CODES: dict[int, int] = {9600: 0, 19200: 1, 38400: 2, 57600: 3, 115200: 4}
"""HOSTBAUD argument code per baud rate."""


class MalformedPacketError(ValueError):
    """A packet payload whose structure does not match its type."""


# ---------------------------------------------------------------------------
# Framing


def checksum(payload: bytes) -> int:
    """ARCOS checksum: sum of big-endian 16-bit words mod 2**16, odd last byte XORed in."""
    acc = 0
    n = len(payload) - len(payload) % 2
    for i in range(0, n, 2):
        acc = (acc + ((payload[i] << 8) | payload[i + 1])) & 0xFFFF
    if len(payload) % 2:
        acc ^= payload[-1]
    return acc


def frame(payload: bytes) -> bytes:
    """Wrap a payload into a complete packet (header, count, payload, checksum)."""
    if not 1 <= len(payload) <= MAX_COUNT - 2:
        raise ValueError(f"payload length {len(payload)} outside 1..{MAX_COUNT - 2}")
    chk = checksum(payload)
    return HEADER + bytes([len(payload) + 2]) + payload + bytes([chk >> 8, chk & 0xFF])


def unframe(packet: bytes) -> bytes:
    """Check one complete packet and return its payload; raises MalformedPacketError."""
    if len(packet) < 6 or packet[:2] != HEADER:
        raise MalformedPacketError("missing header or too short")
    n = packet[2]
    if n < 3 or n > MAX_COUNT or len(packet) != n + 3:
        raise MalformedPacketError(f"byte count {n} does not match packet length {len(packet)}")
    payload = packet[3:-2]
    if checksum(payload) != (packet[-2] << 8) | packet[-1]:
        raise MalformedPacketError("checksum mismatch")
    return payload


@dataclass
class FramerStats:
    """Counters of a packet stream (all monotonically increasing)."""

    packets: int = 0
    bad_checksum: int = 0
    bad_length: int = 0
    truncated: int = 0
    skipped_bytes: int = 0

    @property
    def dropped(self) -> int:
        """Packets dropped for any reason."""
        return self.bad_checksum + self.bad_length + self.truncated


class PacketFramer:
    """Incremental byte-stream parser yielding checked payloads.

    Resynchronises by scanning for 0xFA 0xFB. A bad checksum or impossible
    count drops only the first header byte, so a good packet hidden inside a
    broken one is still found. A partial packet is abandoned (``truncated``)
    when a complete good packet starts inside it, or when no byte has arrived
    for ``stale_after`` seconds.
    """

    def __init__(self, stale_after: float | None = 0.1) -> None:
        self.stale_after = stale_after
        self.stats = FramerStats()
        self._buf = bytearray()
        self._last_rx: float | None = None

    def reset(self) -> None:
        """Forget any buffered partial packet."""
        self._buf.clear()

    def feed(self, data: bytes, now: float | None = None) -> list[bytes]:
        """Add received bytes (``now`` in seconds, any monotonic clock); return complete payloads."""
        if now is not None:
            if self.stale_after is not None and self._buf and self._last_rx is not None and now - self._last_rx > self.stale_after:
                self._drop_partial()
            if data:
                self._last_rx = now
        self._buf += data
        return self._extract()

    def _drop_partial(self) -> None:
        if self._buf.startswith(HEADER):
            self.stats.truncated += 1
        else:
            self.stats.skipped_bytes += len(self._buf)
        self._buf.clear()

    def _valid_at(self, i: int) -> int:
        """Length of a complete, valid packet starting at ``i`` (0 if none)."""
        buf = self._buf
        if len(buf) < i + 3 or buf[i : i + 2] != HEADER:
            return 0
        n = buf[i + 2]
        if n < 3 or n > MAX_COUNT or len(buf) < i + 3 + n:
            return 0
        payload = bytes(buf[i + 3 : i + 1 + n])
        chk = (buf[i + 1 + n] << 8) | buf[i + 2 + n]
        return n + 3 if checksum(payload) == chk else 0

    def _next_valid(self, end: int) -> int:
        """Start of the first complete valid packet beginning inside ``buf[2:end]`` (0 if none)."""
        j = self._buf.find(HEADER, 2, end)
        while j > 0:
            if self._valid_at(j):
                return j
            j = self._buf.find(HEADER, j + 1, end)
        return 0

    def _extract(self) -> list[bytes]:
        out: list[bytes] = []
        buf = self._buf
        while True:
            i = buf.find(HEADER)
            if i < 0:
                keep = 1 if buf.endswith(HEADER[:1]) else 0
                self.stats.skipped_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                return out
            if i:
                self.stats.skipped_bytes += i
                del buf[:i]
            if len(buf) < 3:
                return out
            n = buf[2]
            if n < 3 or n > MAX_COUNT:
                self.stats.bad_length += 1
                del buf[:1]
                continue
            complete = len(buf) >= n + 3
            if complete and checksum(bytes(buf[3 : n + 1])) == (buf[n + 1] << 8) | buf[n + 2]:
                self.stats.packets += 1
                out.append(bytes(buf[3 : n + 1]))
                del buf[: n + 3]
                continue
            j = self._next_valid(n + 3)
            if j:
                self.stats.truncated += 1
                del buf[:j]
            elif complete:
                self.stats.bad_checksum += 1
                del buf[:1]
            else:
                return out


# ---------------------------------------------------------------------------
# Client commands


@dataclass(frozen=True)
class ClientCommand:
    """A decoded client command: number and argument (int, string bytes or None)."""

    number: int
    arg: int | bytes | None = None


def encode_int_arg(value: int) -> bytes:
    """Argument bytes of a signed integer: type byte, then |value| as uint16 LE."""
    value = int(value)
    if abs(value) > INT_LIMIT:
        raise ValueError(f"integer argument {value} outside -{INT_LIMIT}..{INT_LIMIT}")
    kind = ARGINT if value >= 0 else ARGNINT
    mag = abs(value)
    return bytes([kind, mag & 0xFF, mag >> 8])


def encode_str_arg(text: str | bytes) -> bytes:
    """Argument bytes of a string: type byte, length byte, characters (no NUL)."""
    raw = text.encode("latin-1") if isinstance(text, str) else bytes(text)
    if len(raw) > 199:
        raise ValueError("string argument longer than 199 bytes")
    return bytes([ARGSTR, len(raw)]) + raw


def command_payload(command: int, arg: int | str | bytes | None = None) -> bytes:
    """Payload of a client command (command byte plus optional argument)."""
    if not 0 <= int(command) <= 255:
        raise ValueError(f"command number {command} outside 0..255")
    head = bytes([int(command)])
    if arg is None:
        return head
    if isinstance(arg, (str, bytes)):
        return head + encode_str_arg(arg)
    return head + encode_int_arg(int(arg))


def encode_command(command: int, arg: int | str | bytes | None = None) -> bytes:
    """Complete packet of a client command."""
    return frame(command_payload(command, arg))


def decode_command(payload: bytes) -> ClientCommand:
    """Decode a client command payload.

    Tolerates a lone argument-type byte without value (p2os sends SETO as
    ``07 3B``); raises MalformedPacketError for anything else that does not fit.
    """
    if not payload:
        raise MalformedPacketError("empty payload")
    number = payload[0]
    rest = payload[1:]
    if not rest:
        return ClientCommand(number)
    kind = rest[0]
    if kind in (ARGINT, ARGNINT):
        if len(rest) == 1:
            return ClientCommand(number)
        if len(rest) != 3:
            raise MalformedPacketError(f"integer argument of command {number} has {len(rest) - 1} bytes")
        mag = rest[1] | (rest[2] << 8)
        return ClientCommand(number, mag if kind == ARGINT else -mag)
    if kind == ARGSTR:
        if len(rest) < 2 or len(rest) != 2 + rest[1]:
            raise MalformedPacketError(f"string argument of command {number} has a wrong length")
        return ClientCommand(number, bytes(rest[2:]))
    raise MalformedPacketError(f"unknown argument type 0x{kind:02X}")


def vel2_argument(left_units: int, right_units: int) -> int:
    """VEL2 integer argument: (left << 8) | right as signed 8-bit halves read as a short.

    ``left_units``/``right_units`` are in Vel2Divisor steps (-127..127).
    """
    for v in (left_units, right_units):
        if not -127 <= v <= 127:
            raise ValueError(f"VEL2 wheel value {v} outside -127..127")
    word = ((left_units & 0xFF) << 8) | (right_units & 0xFF)
    return word - 0x10000 if word >= 0x8000 else word


def split_vel2(arg: int) -> tuple[int, int]:
    """Inverse of :func:`vel2_argument`: (left, right) in Vel2Divisor steps."""
    word = arg & 0xFFFF

    def signed8(b: int) -> int:
        return b - 256 if b >= 128 else b

    return signed8(word >> 8), signed8(word & 0xFF)


# ---------------------------------------------------------------------------
# Robot parameters (conversion factors)


@dataclass(frozen=True)
class RobotParams:
    """Conversion factors of a Pioneer model (ARIA parameter file values)."""

    subclass: str
    dist_conv: float
    """mm per XPOS/YPOS unit."""
    angle_conv: float = 2.0 * math.pi / 4096.0
    """rad per THPOS unit."""
    vel_conv: float = 1.0
    """mm/s per wheel-velocity unit."""
    range_conv: float = 1.0
    """mm per sonar range unit."""
    diff_conv: float = 0.0034
    """omega = (R - L) * diff_conv / 2, with wheel speeds in mm/s and omega in rad/s."""
    vel2_divisor: float = 20.0
    """mm/s per VEL2 unit."""
    max_velocity: float = 1.2
    """Absolute translational limit, m/s."""
    max_rot_velocity: float = math.radians(300.0)
    """Absolute rotational limit, rad/s."""

    @property
    def effective_track(self) -> float:
        """Track width implied by diff_conv, m (about 0.588 m)."""
        return 2.0 / (self.diff_conv * 1000.0)


P3AT_SH = RobotParams(subclass="p3at-sh", dist_conv=1.0)
P3AT = RobotParams(subclass="p3at", dist_conv=0.465)
PARAMS_BY_SUBCLASS: dict[str, RobotParams] = {p.subclass: p for p in (P3AT_SH, P3AT)}


def params_for(subclass: str) -> RobotParams:
    """Parameters for a SYNC2 subclass string; unknown subclasses fall back to p3at-sh."""
    return PARAMS_BY_SUBCLASS.get(subclass.lower(), P3AT_SH)


# ---------------------------------------------------------------------------
# Server packets: SYNC replies


@dataclass(frozen=True)
class RobotIdentity:
    """Strings from the SYNC2 reply."""

    name: str
    robot_class: str
    subclass: str


def _split_cstrings(data: bytes, count: int) -> tuple[list[str], bytes]:
    out: list[str] = []
    for _ in range(count):
        end = data.find(b"\x00")
        if end < 0:
            raise MalformedPacketError("unterminated string")
        out.append(data[:end].decode("latin-1"))
        data = data[end + 1 :]
    return out, data


def encode_sync_reply(number: int) -> bytes:
    """Echo packet the server sends for SYNC0 or SYNC1."""
    return frame(bytes([number]))


def encode_sync2_reply(identity: RobotIdentity) -> bytes:
    """SYNC2 reply: type 0x02 then name, class, subclass as NUL-terminated strings."""
    body = b"".join(s.encode("latin-1") + b"\x00" for s in (identity.name, identity.robot_class, identity.subclass))
    return frame(bytes([PacketType.SYNC2]) + body)


def decode_sync2_reply(payload: bytes) -> RobotIdentity:
    """Decode the SYNC2 reply payload."""
    if not payload or payload[0] != PacketType.SYNC2:
        raise MalformedPacketError("not a SYNC2 reply")
    (name, cls, sub), _ = _split_cstrings(payload[1:], 3)
    return RobotIdentity(name, cls, sub)


# ---------------------------------------------------------------------------
# Server packets: standard motor SIP


def _u16(data: bytes, i: int) -> int:
    return data[i] | (data[i + 1] << 8)


def _s16(data: bytes, i: int) -> int:
    v = _u16(data, i)
    return v - 0x10000 if v >= 0x8000 else v


def _s15(raw: int) -> int:
    v = raw & 0x7FFF
    return v - 0x8000 if v >= 0x4000 else v


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _p16(v: int) -> bytes:
    v = int(v) & 0xFFFF
    return bytes([v & 0xFF, v >> 8])


def _clamp_s16(v: float) -> int:
    return max(-32768, min(32767, round(v)))


@dataclass(frozen=True)
class Sip:
    """Standard motor SIP in SI units.

    ``x`` and ``y`` are the odometer counters as sent (15-bit, wrapping every
    32768 units, read as signed), so they are only a pose while the robot
    stays within about +-16 m of the origin; drivers accumulate differences.
    Optional trailing fields are None when the packet ends before them.
    """

    x: float
    """m"""
    y: float
    """m"""
    theta: float
    """rad, in [-pi, pi), positive counter-clockwise"""
    left_velocity: float
    """m/s"""
    right_velocity: float
    """m/s"""
    battery: float
    """V (0.1 V resolution)"""
    stall_left: bool = False
    stall_right: bool = False
    rear_bumpers: int = 0
    """bits 0-6 = rear bumper inputs 1-7"""
    front_bumpers: int = 0
    """bits 0-6 = front bumper inputs 1-7"""
    control: float = 0.0
    """rad, legacy heading-servo setpoint"""
    flags: int = 0
    compass: float = 0.0
    """rad (2 degree resolution)"""
    sonar: tuple[tuple[int, float], ...] = ()
    """(sonar index, range in m) pairs"""
    gripper_state: int = 0
    analog_port: int = 0
    analog: float = 0.0
    """V, 0-5 V in 256 steps"""
    digital_in: int = 0
    digital_out: int = 0
    battery_precise: float | None = None
    """V from BATTERYX10"""
    charge_state: int | None = None
    rot_velocity: float | None = None
    """rad/s from ROTVEL (0.1 deg/s units)"""
    fault_flags: int | None = None
    lateral_velocity: float | None = None
    """m/s"""
    temperature: int | None = None
    """deg C"""
    state_of_charge: int | None = None
    """percent"""
    packet_type: int = PacketType.SIP_STOPPED

    @property
    def motors_enabled(self) -> bool:
        """FLAGS bit 0."""
        return bool(self.flags & 0x0001)

    @property
    def sonar_on(self) -> bool:
        """FLAGS bits 1-4."""
        return bool(self.flags & 0x001E)

    @property
    def estop(self) -> bool:
        """FLAGS bit 5 (e-stop pressed, ARIA meaning)."""
        return bool(self.flags & 0x0020)

    @property
    def velocity(self) -> float:
        """Body translational velocity (L + R) / 2, m/s."""
        return 0.5 * (self.left_velocity + self.right_velocity)

    def rotational_velocity(self, params: RobotParams = P3AT_SH) -> float:
        """Body rotational velocity, rad/s: ROTVEL when present, else from the wheel speeds."""
        if self.rot_velocity is not None:
            return self.rot_velocity
        return (self.right_velocity - self.left_velocity) * 1000.0 * params.diff_conv / 2.0


_SIP_OPTIONAL: tuple[tuple[str, str], ...] = (
    ("battery_precise", "u16"),
    ("charge_state", "s8"),
    ("rot_velocity", "s16"),
    ("fault_flags", "u16"),
    ("lateral_velocity", "s16"),
    ("temperature", "s8"),
    ("state_of_charge", "u8"),
)
_SIZE = {"u8": 1, "s8": 1, "u16": 2, "s16": 2}


def parse_sip(payload: bytes, params: RobotParams = P3AT_SH) -> Sip:
    """Decode a standard motor SIP payload (type byte first) into SI units."""
    if not payload or payload[0] not in SIP_TYPES:
        raise MalformedPacketError("not a motor SIP")
    if len(payload) < 20:
        raise MalformedPacketError(f"SIP too short ({len(payload)} bytes)")
    d = payload
    dist = params.dist_conv / 1000.0
    vel = params.vel_conv / 1000.0
    n_sonar = d[19]
    end = 20 + 3 * n_sonar
    if len(d) < end + 5:
        raise MalformedPacketError("SIP ends inside the sonar or I/O block")
    sonar = tuple((d[20 + 3 * k], _u16(d, 21 + 3 * k) * params.range_conv / 1000.0) for k in range(n_sonar))
    stall = _u16(d, 12)
    values: dict[str, Any] = {}
    i = end + 5
    for name, kind in _SIP_OPTIONAL:
        size = _SIZE[kind]
        if len(d) < i + size:
            break
        if kind == "u8":
            raw: int = d[i]
        elif kind == "s8":
            raw = d[i] - 256 if d[i] >= 128 else d[i]
        elif kind == "u16":
            raw = _u16(d, i)
        else:
            raw = _s16(d, i)
        values[name] = raw
        i += size
    if values.get("battery_precise") is not None:
        values["battery_precise"] = values["battery_precise"] / 10.0
    if values.get("rot_velocity") is not None:
        values["rot_velocity"] = math.radians(values["rot_velocity"] / 10.0)
    if values.get("lateral_velocity") is not None:
        values["lateral_velocity"] = values["lateral_velocity"] * vel
    return Sip(
        x=_s15(_u16(d, 1)) * dist,
        y=_s15(_u16(d, 3)) * dist,
        theta=_wrap_pi(_s16(d, 5) * params.angle_conv),
        left_velocity=_s16(d, 7) * vel,
        right_velocity=_s16(d, 9) * vel,
        battery=d[11] / 10.0,
        stall_left=bool(stall & 0x0001),
        rear_bumpers=(stall >> 1) & 0x7F,
        stall_right=bool(stall & 0x0100),
        front_bumpers=(stall >> 9) & 0x7F,
        control=_s16(d, 14) * params.angle_conv,
        flags=_u16(d, 16),
        compass=math.radians(2.0 * d[18]),
        sonar=sonar,
        gripper_state=d[end],
        analog_port=d[end + 1],
        analog=d[end + 2] * 5.0 / 255.0,
        digital_in=d[end + 3],
        digital_out=d[end + 4],
        packet_type=d[0],
        **values,
    )


def encode_sip(sip: Sip, params: RobotParams = P3AT_SH) -> bytes:
    """Complete SIP packet from SI values (type 0x32 if both wheels are at 0, else 0x33).

    Optional fields are written in order up to the first one that is None.
    """
    dist = params.dist_conv / 1000.0
    vel = params.vel_conv / 1000.0
    lv = _clamp_s16(sip.left_velocity / vel)
    rv = _clamp_s16(sip.right_velocity / vel)
    ptype = PacketType.SIP_STOPPED if lv == 0 and rv == 0 else PacketType.SIP_MOVING
    th_units = round(_wrap_pi(sip.theta) / params.angle_conv)
    th_units = ((th_units + 2048) % 4096) - 2048
    stall = int(sip.stall_left) | ((sip.rear_bumpers & 0x7F) << 1) | (int(sip.stall_right) << 8) | ((sip.front_bumpers & 0x7F) << 9)
    out = bytearray([ptype])
    out += _p16(round(sip.x / dist) & 0x7FFF)
    out += _p16(round(sip.y / dist) & 0x7FFF)
    out += _p16(th_units)
    out += _p16(lv) + _p16(rv)
    out.append(max(0, min(255, round(sip.battery * 10.0))))
    out += _p16(stall)
    out += _p16(_clamp_s16(sip.control / params.angle_conv))
    out += _p16(sip.flags)
    out.append(round(math.degrees(sip.compass) / 2.0) % 256)
    out.append(len(sip.sonar))
    for idx, rng in sip.sonar:
        out.append(idx & 0xFF)
        out += _p16(max(0, min(0xFFFF, round(rng * 1000.0 / params.range_conv))))
    out.append(sip.gripper_state & 0xFF)
    out.append(sip.analog_port & 0xFF)
    out.append(max(0, min(255, round(sip.analog * 255.0 / 5.0))))
    out.append(sip.digital_in & 0xFF)
    out.append(sip.digital_out & 0xFF)
    raw_optional = {
        "battery_precise": None if sip.battery_precise is None else round(sip.battery_precise * 10.0),
        "charge_state": sip.charge_state,
        "rot_velocity": None if sip.rot_velocity is None else _clamp_s16(math.degrees(sip.rot_velocity) * 10.0),
        "fault_flags": sip.fault_flags,
        "lateral_velocity": None if sip.lateral_velocity is None else _clamp_s16(sip.lateral_velocity / vel),
        "temperature": sip.temperature,
        "state_of_charge": sip.state_of_charge,
    }
    for name, kind in _SIP_OPTIONAL:
        value = raw_optional[name]
        if value is None:
            break
        out += bytes([int(value) & 0xFF]) if _SIZE[kind] == 1 else _p16(int(value))
    return frame(bytes(out))


# ---------------------------------------------------------------------------
# Server packets: CONFIG


_CONFIG_FIELDS: tuple[tuple[str, str], ...] = (
    ("robot_type", "str"),
    ("subtype", "str"),
    ("serial_number", "str"),
    ("unused", "u8"),
    ("rot_vel_top", "u16"),
    ("trans_vel_top", "u16"),
    ("rot_accel_top", "u16"),
    ("trans_accel_top", "u16"),
    ("pwm_max", "u16"),
    ("name", "str"),
    ("sip_cycle", "u8"),
    ("host_baud", "u8"),
    ("aux1_baud", "u8"),
    ("has_gripper", "u16"),
    ("front_sonar", "u16"),
    ("rear_sonar", "u8"),
    ("low_battery", "u16"),
    ("rev_count", "u16"),
    ("watchdog", "u16"),
    ("normal_mpacs", "u8"),
    ("stall_val", "u16"),
    ("stall_count", "u16"),
    ("joy_vel", "u16"),
    ("joy_rot_vel", "u16"),
    ("rot_vel_max", "u16"),
    ("trans_vel_max", "u16"),
    ("rot_accel", "u16"),
    ("rot_decel", "u16"),
    ("rot_kp", "u16"),
    ("rot_kv", "u16"),
    ("rot_ki", "u16"),
    ("trans_accel", "u16"),
    ("trans_decel", "u16"),
    ("trans_kp", "u16"),
    ("trans_kv", "u16"),
    ("trans_ki", "u16"),
    ("front_bumps", "u8"),
    ("rear_bumps", "u8"),
    ("has_charger", "u8"),
    ("sonar_cycle", "u8"),
    ("auto_baud", "u8"),
)


@dataclass(frozen=True)
class ConfigPacket:
    """CONFIG (0x20) packet in the firmware's own units (mm, deg, ms, 0.1 V).

    ``fields`` holds every field present, by name (see ``CONFIG_FIELD_NAMES``);
    older firmware ends the packet early, so use :meth:`get`.
    """

    fields: dict[str, int | str] = field(default_factory=dict)

    def get(self, name: str, default: int | str | None = None) -> int | str | None:
        """Field value, or ``default`` if the packet ended before it."""
        return self.fields.get(name, default)

    @property
    def watchdog_s(self) -> float | None:
        """Server watchdog, s."""
        v = self.fields.get("watchdog")
        return None if v is None else int(v) / 1000.0

    @property
    def sip_cycle_s(self) -> float | None:
        """SIP cycle, s."""
        v = self.fields.get("sip_cycle")
        return None if v is None else int(v) / 1000.0


CONFIG_FIELD_NAMES: tuple[str, ...] = tuple(n for n, _ in _CONFIG_FIELDS)


def encode_config(values: dict[str, int | str]) -> bytes:
    """Complete CONFIG packet; missing fields are sent as 0 or an empty string."""
    out = bytearray([PacketType.CONFIG])
    for name, kind in _CONFIG_FIELDS:
        value = values.get(name, "" if kind == "str" else 0)
        if kind == "str":
            out += str(value).encode("latin-1") + b"\x00"
        elif kind == "u8":
            out.append(int(value) & 0xFF)
        else:
            out += _p16(int(value))
    return frame(bytes(out))


def parse_config(payload: bytes) -> ConfigPacket:
    """Decode a CONFIG payload as far as it goes."""
    if not payload or payload[0] != PacketType.CONFIG:
        raise MalformedPacketError("not a CONFIG packet")
    data = payload[1:]
    values: dict[str, int | str] = {}
    i = 0
    for name, kind in _CONFIG_FIELDS:
        if kind == "str":
            end = data.find(b"\x00", i)
            if end < 0:
                break
            values[name] = data[i:end].decode("latin-1")
            i = end + 1
        elif kind == "u8":
            if i + 1 > len(data):
                break
            values[name] = data[i]
            i += 1
        else:
            if i + 2 > len(data):
                break
            values[name] = _u16(data, i)
            i += 2
    return ConfigPacket(values)

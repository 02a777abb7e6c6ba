"""The vendors' byte strings decoded by the test's own small parsers, both directions of both protocols.

The emulators import the drivers' protocol modules, so a bug shared by both would cancel out in
the driver tests. Here each byte string printed in /work/shared/hardware (katana-serial.md,
pioneer-arcos.md) is decoded by a parser written from those documents alone (CRC-16/ARC
bitwise; ARCOS's word-sum checksum; the field tables), and the project's modules must agree with
it: what they encode, the test's parser reads back; what they decode, the test's parser reads the same.
"""

from __future__ import annotations

import math

import pytest

from robot.hardware import arcos
from robot.hardware import katana_protocol as kp


def hx(text: str) -> bytes:
    return bytes.fromhex(text.replace(" ", ""))


# ----- Katana: 01 ADDR N CMD[N] CRC_hi CRC_lo (CRC over CMD); replies R[M] CRC_hi CRC_lo ---------------
def crc_arc(data: bytes) -> int:
    """CRC-16/ARC, bit by bit as the fact sheet describes it."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def katana_request(wire: bytes) -> tuple[int, bytes]:
    """(address, command bytes) of a request; raises on a bad lead byte, length or CRC."""
    assert wire[0] == 0x01, "lead byte"
    n = wire[2]
    assert len(wire) == 3 + n + 2, "length"
    command = wire[3:3 + n]
    assert int.from_bytes(wire[3 + n:], "big") == crc_arc(command), "CRC"
    return wire[1], command


def katana_reply(wire: bytes) -> bytes:
    """The reply bytes R[0..M-1]; raises on a bad CRC."""
    assert int.from_bytes(wire[-2:], "big") == crc_arc(wire[:-2]), "CRC"
    return wire[:-2]


def be16s(data: bytes, i: int) -> int:
    return int.from_bytes(data[i:i + 2], "big", signed=True)


def test_crc_arc_check_value() -> None:
    assert crc_arc(b"123456789") == 0xBB3D  # the fact sheet's check value


KATANA_REQUESTS = [  # fact sheet section 3: wire bytes, letter, parameters as the table states them
    ("01 18 01 5A 3B 80", "Z", ()),
    ("01 18 02 44 01 C0 F2", "D", (1,)),
    ("01 18 03 4E 03 00 E7 60", "N", (3, 0)),
    ("01 18 05 43 01 18 75 30 B0 E2", "C", (1, 24, 30000)),
    ("01 18 05 43 02 18 8A D0 8C A2", "C", (2, 24, -30000)),
    ("01 18 06 53 01 03 3C 3C 00 EB E0", "S", (1, 3, 60, 60, 0)),
]


def parse_katana_command(command: bytes) -> tuple[str, tuple[int, ...]]:
    """Letter and parameters: ``C`` carries motor, flag and a signed big-endian 16-bit target; others bytes."""
    letter = chr(command[0])
    if letter == "C":
        return letter, (command[1], command[2], be16s(command, 3))
    return letter, tuple(command[1:])


@pytest.mark.parametrize(("wire", "letter", "params"), KATANA_REQUESTS)
def test_katana_requests_of_the_fact_sheet(wire: str, letter: str, params: tuple[int, ...]) -> None:
    address, command = katana_request(hx(wire))
    assert address == 24
    assert parse_katana_command(command) == (letter, params)


def test_the_katana_module_encodes_what_the_fact_sheet_decoder_reads() -> None:
    made = {
        kp.cmd_echo(): ("Z", ()),
        kp.cmd_read_motor(4): ("D", (4,)),
        kp.cmd_read_all(kp.READ_ALL_POSITIONS): ("N", (3, 0)),
        kp.cmd_motor(3, kp.MotorFlag.ON, -12345): ("C", (3, 24, -12345)),
        kp.cmd_motor(6, kp.MotorFlag.FREEZE, 31000): ("C", (6, 8, 31000)),
        kp.cmd_speed_limits(2, 90, 45): ("S", (2, 3, 90, 45, 0)),
        kp.cmd_accel_limit(5, 1): ("S", (5, 4, 1, 0, 0)),
    }
    for command, expected in made.items():
        address, body = katana_request(kp.frame_request(command))
        assert address == 24 and parse_katana_command(body) == expected


def test_katana_replies_of_the_fact_sheet() -> None:
    assert katana_reply(hx("7A E3 81")) == b"z"
    d = katana_reply(hx("64 01 08 30 39 FF EC 00 3B 26"))  # motor 1, status 8, pos 12345, vel -20, pwm 0
    mine = (chr(d[0]), d[1], d[2], be16s(d, 3), be16s(d, 5), d[7])
    assert mine == ("d", 1, 8, 12345, -20, 0)
    reading = kp.decode_motor_reading(kp.check_reply(hx("64 01 08 30 39 FF EC 00 3B 26"), kp.cmd_read_motor(1)))
    assert (reading.motor, reading.status, reading.position, reading.velocity, reading.pwm) == mine[1:]
    c = katana_reply(hx("63 01 00 8E F1"))
    assert c[:2] == b"c\x01"
    assert kp.frame_reply(c) == hx("63 01 00 8E F1")
    with pytest.raises(AssertionError, match="CRC"):
        katana_reply(hx("64 01 08 30 39 FF EC 00 3B 27"))  # the parser itself can fail


def test_the_katana_module_reads_what_the_fact_sheet_decoder_writes() -> None:
    """A reply framed by the test's CRC: N 3 0 (read all positions) is ``n`` + six signed big-endian counts."""
    counts = (30000, -30000, -1, 0, 12345, -32768)
    body = b"n" + b"".join(c.to_bytes(2, "big", signed=True) for c in counts)
    wire = body + crc_arc(body).to_bytes(2, "big")
    decoded = kp.decode_all_positions(kp.check_reply(wire, kp.cmd_read_all(kp.READ_ALL_POSITIONS)))
    assert decoded == counts


# ----- ARCOS: FA FB N payload CHK_hi CHK_lo; checksum = 16-bit word sum (odd byte XORed), ints LE -----
def arcos_checksum(payload: bytes) -> int:
    acc = 0
    for i in range(0, len(payload) - 1, 2):
        acc = (acc + (payload[i] << 8 | payload[i + 1])) & 0xFFFF
    if len(payload) % 2:
        acc ^= payload[-1]
    return acc


def arcos_payload(wire: bytes) -> bytes:
    """The payload of a packet; raises on a bad header, count or checksum."""
    assert wire[:2] == b"\xfa\xfb", "header"
    n = wire[2]
    assert len(wire) == n + 3, "count"
    payload = wire[3:-2]
    assert int.from_bytes(wire[-2:], "big") == arcos_checksum(payload), "checksum"
    return payload


def arcos_command(payload: bytes) -> tuple[int, int | None]:
    """(command number, signed int argument or None): 0x3B positive, 0x1B negative, |v| LE."""
    if len(payload) == 1:
        return payload[0], None
    magnitude = payload[2] | payload[3] << 8
    return payload[0], {0x3B: magnitude, 0x1B: -magnitude}[payload[1]]


ARCOS_CLIENT = [  # fact sheet sections 3-4: wire bytes, command number, argument
    ("FA FB 03 00 00 00", 0, None),  # SYNC0 / PULSE
    ("FA FB 06 0B 3B C8 00 D3 3B", 11, 200),  # VEL +200 mm/s
    ("FA FB 06 0B 1B C8 00 D3 1B", 11, -200),  # VEL -200 mm/s
    ("FA FB 03 1D 00 1D", 29, None),  # STOP (odd payload)
    ("FA FB 06 15 1B 0F 00 24 1B", 21, -15),  # RVEL -15 deg/s
    ("FA FB 06 05 1B 2C 01 31 1C", 5, -300),  # SETA -300 mm/s^2
    ("FA FB 06 32 3B 02 00 34 3B", 50, 2),  # HOSTBAUD 2
    ("FA FB 06 20 3B FD 05 1D 40", 32, 0x05FD),  # VEL2, the carry case
]


@pytest.mark.parametrize(("wire", "number", "arg"), ARCOS_CLIENT)
def test_arcos_client_packets_of_the_fact_sheet(wire: str, number: int, arg: int | None) -> None:
    mine = arcos_command(arcos_payload(hx(wire)))
    assert mine == (number, arg)
    assert arcos.decode_command(arcos.unframe(hx(wire))) == arcos.ClientCommand(number, arg)
    assert arcos.encode_command(number, arg) == hx(wire)


def test_vel2_bytes_are_left_high_right_low_in_20_mm_s_units() -> None:
    _, arg = arcos_command(arcos_payload(hx("FA FB 06 20 3B FD 05 1D 40")))
    assert arg is not None
    left, right = (arg >> 8) & 0xFF, arg & 0xFF
    signed = [b - 256 if b > 127 else b for b in (left, right)]
    assert [20 * v for v in signed] == [100, -60]
    assert arcos.split_vel2(arg) == tuple(signed)


def test_the_arcos_module_encodes_what_the_fact_sheet_decoder_reads() -> None:
    for number, arg in ((arcos.Command.VEL, 350), (arcos.Command.RVEL, -45), (arcos.Command.SETRA, 100),
                        (arcos.Command.ENABLE, 1), (arcos.Command.ESTOP, None), (arcos.Command.SETO, None)):
        assert arcos_command(arcos_payload(arcos.encode_command(number, arg))) == (int(number), arg)


SIP = "FA FB 22 32 E8 03 38 7F 00 04 00 00 00 00 81 00 00 00 00 01 00 00 00 00 00 00 FF 00 81 00 00 00 00 00 00 BC 21"


def parse_sip(payload: bytes) -> dict[str, float | int]:
    """The standard SIP's fixed fields by the fact sheet's table (x, y: 15-bit counters; th: 4096 per turn)."""
    def u16(i: int) -> int:
        return payload[i] | payload[i + 1] << 8

    def s16(i: int) -> int:
        v = u16(i)
        return v - 0x10000 if v & 0x8000 else v

    def s15(v: int) -> int:
        v &= 0x7FFF
        return v - 0x8000 if v & 0x4000 else v

    return {"type": payload[0], "x_mm": s15(u16(1)), "y_mm": s15(u16(3)), "th_units": s16(5),
            "left_mm_s": s16(7), "right_mm_s": s16(9), "battery_dV": payload[11], "stall": u16(12), "flags": u16(16),
            "sonars": payload[19]}


def test_the_sip_of_the_fact_sheet() -> None:
    """x = 1000 mm, y = -200 mm (0x7F38, 15-bit wrap), heading 1024 units = 90 deg, battery 12.9 V, motors on."""
    payload = arcos_payload(hx(SIP))
    mine = parse_sip(payload)
    assert mine == {"type": 0x32, "x_mm": 1000, "y_mm": -200, "th_units": 1024, "left_mm_s": 0, "right_mm_s": 0,
                    "battery_dV": 129, "stall": 0, "flags": 1, "sonars": 0}
    sip = arcos.parse_sip(arcos.unframe(hx(SIP)))
    assert (sip.x, sip.y) == pytest.approx((mine["x_mm"] / 1000, mine["y_mm"] / 1000))
    assert sip.theta == pytest.approx(mine["th_units"] * 2 * math.pi / 4096)
    assert sip.battery == pytest.approx(12.9) and sip.motors_enabled and sip.packet_type == 0x32


def test_the_arcos_module_writes_sips_the_fact_sheet_decoder_reads() -> None:
    sent = arcos.Sip(x=-3.25, y=1.5, theta=-math.pi / 4, left_velocity=0.25, right_velocity=-0.1, battery=12.3,
                     flags=1, packet_type=0x33)
    mine = parse_sip(arcos_payload(arcos.encode_sip(sent)))
    assert (mine["type"], mine["x_mm"], mine["y_mm"]) == (0x33, -3250, 1500)
    assert mine["th_units"] in (-512, 4096 - 512)  # -45 deg
    assert (mine["left_mm_s"], mine["right_mm_s"], mine["battery_dV"], mine["flags"]) == (250, -100, 123, 1)


def test_the_sync2_reply_of_the_fact_sheet() -> None:
    wire = hx("FA FB 1A 02 4D 79 50 33 41 54 00 50 69 6F 6E 65 65 72 00 70 33 61 74 2D 73 68 00 01 34")
    payload = arcos_payload(wire)
    assert payload[0] == 0x02
    assert payload[1:].split(b"\x00")[:3] == [b"MyP3AT", b"Pioneer", b"p3at-sh"]
    assert arcos.decode_sync2_reply(arcos.unframe(wire)) == arcos.RobotIdentity("MyP3AT", "Pioneer", "p3at-sh")
    assert arcos_payload(arcos.encode_sync2_reply(arcos.RobotIdentity("MyP3AT", "Pioneer", "p3at-sh"))) == payload

"""ARCOS framing, commands and server packets against the byte strings of the Pioneer fact sheet."""

from __future__ import annotations

import math

import pytest

from robot.hardware import arcos
from robot.hardware.arcos import Command


def hx(text: str) -> bytes:
    return bytes.fromhex(text.replace(" ", ""))


# (command, argument, bytes on the wire) -- fact sheet sections 3 and 4.
CLIENT_PACKETS = [
    (Command.VEL, 200, "FA FB 06 0B 3B C8 00 D3 3B"),
    (Command.VEL, -200, "FA FB 06 0B 1B C8 00 D3 1B"),
    (Command.STOP, None, "FA FB 03 1D 00 1D"),
    (Command.PULSE, None, "FA FB 03 00 00 00"),
    (Command.OPEN, None, "FA FB 03 01 00 01"),
    (Command.CLOSE, None, "FA FB 03 02 00 02"),
    (Command.OPEN, 1, "FA FB 06 01 3B 01 00 02 3B"),
    (Command.ENABLE, 1, "FA FB 06 04 3B 01 00 05 3B"),
    (Command.ENABLE, 0, "FA FB 06 04 3B 00 00 04 3B"),
    (Command.RVEL, 30, "FA FB 06 15 3B 1E 00 33 3B"),
    (Command.RVEL, -15, "FA FB 06 15 1B 0F 00 24 1B"),
    (Command.SONAR, 0, "FA FB 06 1C 3B 00 00 1C 3B"),
    (Command.CONFIG, 1, "FA FB 06 12 3B 01 00 13 3B"),
    (Command.HOSTBAUD, 2, "FA FB 06 32 3B 02 00 34 3B"),
    (Command.SETA, 300, "FA FB 06 05 3B 2C 01 31 3C"),
    (Command.SETA, -300, "FA FB 06 05 1B 2C 01 31 1C"),
    (Command.SETRA, 100, "FA FB 06 17 3B 64 00 7B 3B"),
    (Command.BUMPSTALL, 3, "FA FB 06 2C 3B 03 00 2F 3B"),
    (Command.ESTOP, None, "FA FB 03 37 00 37"),
]

SYNC2_MYP3AT = "FA FB 1A 02 4D 79 50 33 41 54 00 50 69 6F 6E 65 65 72 00 70 33 61 74 2D 73 68 00 01 34"
SIP_EXAMPLE = "FA FB 22 32 E8 03 38 7F 00 04 00 00 00 00 81 00 00 00 00 01 00 00 00 00 00 00 FF 00 81 00 00 00 00 00 00 BC 21"


@pytest.mark.parametrize(("command", "arg", "wire"), CLIENT_PACKETS)
def test_client_command_bytes(command: int, arg: int | None, wire: str) -> None:
    assert arcos.encode_command(command, arg) == hx(wire)


@pytest.mark.parametrize(("command", "arg", "wire"), CLIENT_PACKETS)
def test_client_command_decodes(command: int, arg: int | None, wire: str) -> None:
    payload = arcos.unframe(hx(wire))
    assert arcos.decode_command(payload) == arcos.ClientCommand(command, arg)


def test_checksum_worked_examples() -> None:
    assert arcos.checksum(hx("0B 3B C8 00")) == 0xD33B
    assert arcos.checksum(hx("0B 1B C8 00")) == 0xD31B
    assert arcos.checksum(hx("1D")) == 0x001D
    assert arcos.checksum(hx("20 3B FD 05")) == 0x1D40  # carry out of 16 bits dropped


def test_vel2_left_100_right_minus_60() -> None:
    arg = arcos.vel2_argument(100 // 20, -60 // 20)
    assert arcos.encode_command(Command.VEL2, arg) == hx("FA FB 06 20 3B FD 05 1D 40")
    assert arcos.decode_command(hx("20 3B FD 05")).arg == 0x05FD
    assert arcos.split_vel2(0x05FD) == (5, -3)


def test_vel2_negative_word_uses_the_sign_rule() -> None:
    # left -1 unit, right 0: word 0xFF00 is the short -256 -> type 0x1B, |value| = 0x0100
    arg = arcos.vel2_argument(-1, 0)
    assert arg == -256
    assert arcos.command_payload(Command.VEL2, arg) == hx("20 1B 00 01")
    assert arcos.decode_command(hx("20 1B 00 01")).arg == -256
    assert arcos.split_vel2(-256) == (-1, 0)
    with pytest.raises(ValueError):
        arcos.vel2_argument(128, 0)


def test_string_argument() -> None:
    assert arcos.command_payload(Command.POLLING, "AB") == hx("03 2B 02 41 42")
    assert arcos.decode_command(hx("03 2B 02 41 42")) == arcos.ClientCommand(3, b"AB")


def test_tolerated_argument_forms() -> None:
    # p2os sends SETO as "07 3B" (type byte, no value).
    assert arcos.decode_command(hx("07 3B")) == arcos.ClientCommand(7, None)
    with pytest.raises(arcos.MalformedPacketError):
        arcos.decode_command(hx("0B 3B C8"))
    with pytest.raises(arcos.MalformedPacketError):
        arcos.decode_command(hx("0B 99 00 00"))


def test_integer_range() -> None:
    assert arcos.command_payload(Command.VEL, 32767) == hx("0B 3B FF 7F")
    assert arcos.command_payload(Command.VEL, -32767) == hx("0B 1B FF 7F")
    with pytest.raises(ValueError):
        arcos.command_payload(Command.VEL, 32768)


def test_sync_replies() -> None:
    assert arcos.encode_sync_reply(0) == hx("FA FB 03 00 00 00")
    assert arcos.encode_sync_reply(1) == hx("FA FB 03 01 00 01")
    ident = arcos.RobotIdentity("MyP3AT", "Pioneer", "p3at-sh")
    assert arcos.encode_sync2_reply(ident) == hx(SYNC2_MYP3AT)
    assert arcos.decode_sync2_reply(arcos.unframe(hx(SYNC2_MYP3AT))) == ident


def test_sip_worked_example_decodes() -> None:
    sip = arcos.parse_sip(arcos.unframe(hx(SIP_EXAMPLE)))
    assert sip.x == pytest.approx(1.000)
    assert sip.y == pytest.approx(-0.200)  # 0x7F38 is the 15-bit wrap of -200 mm
    assert sip.theta == pytest.approx(math.radians(90.0), abs=1e-4)
    assert sip.left_velocity == 0.0 and sip.right_velocity == 0.0
    assert sip.battery == pytest.approx(12.9)
    assert sip.motors_enabled
    assert not sip.stall_left and not sip.stall_right
    assert sip.digital_in == 0xFF
    assert sip.battery_precise == pytest.approx(12.9)
    assert sip.charge_state == 0
    assert sip.rot_velocity == 0.0
    assert sip.fault_flags == 0
    assert sip.temperature is None  # packet ends after FAULTFLAGS
    assert sip.packet_type == 0x32


def test_sip_worked_example_encodes() -> None:
    sip = arcos.Sip(
        x=1.0,
        y=-0.2,
        theta=math.pi / 2,
        left_velocity=0.0,
        right_velocity=0.0,
        battery=12.9,
        flags=0x0001,
        digital_in=0xFF,
        battery_precise=12.9,
        charge_state=0,
        rot_velocity=0.0,
        fault_flags=0,
    )
    assert arcos.encode_sip(sip) == hx(SIP_EXAMPLE)


def test_sip_fields_and_conversions() -> None:
    # L = -250 mm/s (0xFF06), R = +350 mm/s, both stall bits, front bumper 1, heading -1024 units = -90 deg
    payload = bytearray(arcos.unframe(hx(SIP_EXAMPLE)))
    payload[0] = 0x33
    payload[5:7] = (-1024 & 0xFFFF).to_bytes(2, "little")
    payload[7:9] = (-250 & 0xFFFF).to_bytes(2, "little")
    payload[9:11] = (350).to_bytes(2, "little")
    payload[12:14] = (0x0001 | 0x0100 | 0x0200).to_bytes(2, "little")
    sip = arcos.parse_sip(bytes(payload))
    assert sip.theta == pytest.approx(-math.pi / 2, abs=1e-4)
    assert sip.left_velocity == pytest.approx(-0.250)
    assert sip.right_velocity == pytest.approx(0.350)
    assert sip.velocity == pytest.approx(0.050)
    assert sip.stall_left and sip.stall_right
    assert sip.front_bumpers == 1
    # ROTVEL present (0) takes precedence; without it, omega = (R - L) * 0.0034 / 2 rad/s
    assert sip.rotational_velocity() == 0.0
    short = arcos.parse_sip(bytes(payload[:25]))
    assert short.rot_velocity is None
    assert short.rotational_velocity() == pytest.approx(600 * 0.0034 / 2)


def test_p3at_dist_conv_factor() -> None:
    sip = arcos.parse_sip(arcos.unframe(hx(SIP_EXAMPLE)), arcos.params_for("p3at"))
    assert sip.x == pytest.approx(1000 * 0.465 / 1000)
    assert arcos.params_for("p3at-sh").dist_conv == 1.0


def test_sip_too_short_is_malformed() -> None:
    with pytest.raises(arcos.MalformedPacketError):
        arcos.parse_sip(hx("32 E8 03"))


def test_config_round_trip_and_truncation() -> None:
    values: dict[str, int | str] = {"robot_type": "Pioneer", "subtype": "p3at-sh", "name": "MyP3AT", "sip_cycle": 100, "watchdog": 2000}
    cfg = arcos.parse_config(arcos.unframe(arcos.encode_config(values)))
    assert cfg.get("subtype") == "p3at-sh"
    assert cfg.watchdog_s == 2.0
    assert cfg.sip_cycle_s == 0.1
    # older firmware ends the packet early: fields after the cut are missing, not garbage
    payload = arcos.unframe(arcos.encode_config(values))
    early = arcos.parse_config(payload[:40])
    assert early.get("robot_type") == "Pioneer"
    assert early.get("watchdog") is None


class TestFramer:
    def test_stream_split_byte_by_byte(self) -> None:
        framer = arcos.PacketFramer()
        stream = hx("FA FB 03 00 00 00") + hx(SIP_EXAMPLE)
        got = [p for b in stream for p in framer.feed(bytes([b]))]
        assert got == [b"\x00", arcos.unframe(hx(SIP_EXAMPLE))]
        assert framer.stats.packets == 2 and framer.stats.dropped == 0

    def test_bad_checksum_dropped_and_counted(self) -> None:
        framer = arcos.PacketFramer()
        bad = bytearray(hx("FA FB 06 0B 3B C8 00 D3 3B"))
        bad[-1] ^= 0x01
        got = framer.feed(bytes(bad) + hx("FA FB 03 1D 00 1D"))
        assert got == [b"\x1d"]
        assert framer.stats.bad_checksum == 1

    def test_garbage_skipped(self) -> None:
        framer = arcos.PacketFramer()
        got = framer.feed(b"\x00\x11\xfa\x22" + hx("FA FB 03 37 00 37"))
        assert got == [b"\x37"]
        assert framer.stats.skipped_bytes == 4

    def test_impossible_count_byte(self) -> None:
        framer = arcos.PacketFramer()
        got = framer.feed(hx("FA FB 02 00 00") + hx("FA FB FF 01") + hx("FA FB 03 00 00 00"))
        assert got == [b"\x00"]
        assert framer.stats.bad_length == 2

    def test_truncated_packet_followed_by_good_one(self) -> None:
        framer = arcos.PacketFramer()
        sip = hx(SIP_EXAMPLE)
        got = framer.feed(sip[:15] + hx("FA FB 03 1D 00 1D"))
        assert got == [b"\x1d"]
        assert framer.stats.truncated == 1

    def test_truncated_packet_abandoned_when_idle(self) -> None:
        framer = arcos.PacketFramer(stale_after=0.1)
        assert framer.feed(hx(SIP_EXAMPLE)[:10], now=0.0) == []
        got = framer.feed(hx(SIP_EXAMPLE), now=0.5)
        assert got == [arcos.unframe(hx(SIP_EXAMPLE))]
        assert framer.stats.truncated == 1

    def test_good_packet_inside_a_corrupt_one_is_found(self) -> None:
        framer = arcos.PacketFramer()
        # a header with a plausible count, then a complete good packet, then the rest
        got = framer.feed(hx("FA FB 09 11") + hx("FA FB 03 00 00 00") + b"\x00\x00\x00")
        assert b"\x00" in got

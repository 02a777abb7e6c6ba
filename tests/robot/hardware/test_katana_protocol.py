"""Katana framing, CRC, commands and encoder configuration against the Katana fact sheet."""

from __future__ import annotations

import math

import pytest

from robot.hardware import katana_protocol as kp
from robot.hardware.katana import JOINT_MAP, KatanaDriver


def hx(text: str) -> bytes:
    return bytes.fromhex(text.replace(" ", ""))


REQUESTS = [
    (kp.cmd_echo(), "01 18 01 5A 3B 80"),
    (kp.cmd_master_firmware(), "01 18 01 42 31 80"),
    (kp.cmd_read_motor(1), "01 18 02 44 01 C0 F2"),
    (kp.cmd_read_all(kp.READ_ALL_POSITIONS), "01 18 03 4E 03 00 E7 60"),
    (kp.cmd_read_all(kp.READ_ALL_STATUS), "01 18 03 4E 01 00 87 61"),
    (kp.cmd_motor(1, kp.MotorFlag.ON, 30000), "01 18 05 43 01 18 75 30 B0 E2"),
    (kp.cmd_motor(2, kp.MotorFlag.ON, -30000), "01 18 05 43 02 18 8A D0 8C A2"),
    (kp.cmd_slave_firmware(1), "01 18 03 56 01 20 58 E0"),
    (kp.cmd_speed_limits(1, 60, 60), "01 18 06 53 01 03 3C 3C 00 EB E0"),
    (kp.cmd_accel_limit(1, 2), "01 18 06 53 01 04 02 00 00 53 91"),
]


def test_crc_check_value() -> None:
    assert kp.crc16(b"123456789") == 0xBB3D


@pytest.mark.parametrize(("command", "wire"), REQUESTS)
def test_request_bytes(command: bytes, wire: str) -> None:
    assert kp.frame_request(command, 24) == hx(wire)


@pytest.mark.parametrize(("command", "wire"), REQUESTS)
def test_request_framer_accepts_worked_examples(command: bytes, wire: str) -> None:
    framer = kp.RequestFramer()
    assert framer.feed(hx(wire)) == [(24, command)]


def test_reply_z() -> None:
    assert kp.frame_reply(b"z") == hx("7A E3 81")
    assert kp.check_reply(hx("7A E3 81"), kp.cmd_echo()) == b"z"


def test_reply_d_example() -> None:
    body = kp.check_reply(hx("64 01 08 30 39 FF EC 00 3B 26"), kp.cmd_read_motor(1))
    reading = kp.decode_motor_reading(body)
    assert reading == kp.MotorReading(motor=1, status=8, position=12345, velocity=-20, pwm=0)


def test_reply_c_example() -> None:
    body = kp.check_reply(hx("63 01 00 8E F1"), kp.cmd_motor(1, kp.MotorFlag.ON, 30000))
    kp.check_ok(body)
    assert kp.frame_reply(hx("63 01 00")) == hx("63 01 00 8E F1")


def test_reply_errors() -> None:
    with pytest.raises(kp.FrameError, match="CRC"):
        kp.check_reply(hx("64 01 08 30 39 FF EC 00 3B 27"), kp.cmd_read_motor(1))
    with pytest.raises(kp.FrameError, match="bytes"):
        kp.check_reply(hx("64 01 08 30 39 FF EC 00 3B"), kp.cmd_read_motor(1))
    with pytest.raises(kp.FrameError, match="starts with"):
        kp.check_reply(kp.frame_reply(b"x" + bytes(7)), kp.cmd_read_motor(1))


def test_fixed_sizes_from_the_command_table() -> None:
    sizes = {chr(k): v for k, v in kp.COMMAND_SIZES.items() if k < 128}
    assert sizes["B"] == (1, 3)
    assert sizes["Y"] == (1, 84)
    assert sizes["C"] == (5, 3)
    assert sizes["D"] == (2, 8)
    assert sizes["N"] == (3, 13)
    assert sizes["V"] == (3, 13)
    assert sizes["S"] == (6, 6)
    assert sizes["A"] == (3, 2)
    assert sizes["H"] == (75, 3)


def test_set_actual_position_and_crash_commands() -> None:
    assert kp.cmd_motor(2, kp.MotorFlag.FREEZE, 31000, set_actual=True) == bytes([0x43, 130, 8]) + (31000).to_bytes(2, "big")
    assert kp.cmd_motor(0, kp.MotorFlag.CLEAR_MOVEBUFFER, 0) == hx("43 00 20 00 00")
    assert kp.cmd_crash_limits_enable(True) == hx("41 00 01")
    assert kp.cmd_crash_limits_enable(False) == hx("41 00 00")
    assert kp.cmd_crash_limit(3, 800) == hx("53 03 05 03 20 00")
    with pytest.raises(ValueError):
        kp.cmd_motor(7, kp.MotorFlag.ON, 0)
    with pytest.raises(ValueError):
        kp.cmd_motor(1, kp.MotorFlag.ON, 40000)


def test_request_framer_rejects_bad_crc_and_resyncs() -> None:
    framer = kp.RequestFramer()
    bad = bytearray(hx("01 18 02 44 01 C0 F2"))
    bad[-1] ^= 0xFF
    got = framer.feed(b"\x55" + bytes(bad) + hx("01 18 01 5A 3B 80"))
    assert got == [(24, b"Z")]
    assert framer.stats.bad_crc == 1


# Fact sheet section 5, Katana 300 table: motor -> (derived encoder range, joint angle range in degrees)
K300_RANGES = {
    1: ((-18308, 31000), (6.65, 353.35)),
    2: ((-31000, 6726), (-18.75, 124.25)),
    3: ((-31000, 25533), (52.7, 302.7)),
    4: ((-2137, 31000), (63.5, 296.5)),
    5: ((-17924, 31000), (8.5, 352.5)),
    6: ((-16928, 31000), (-123.2, 213.8)),
}


@pytest.mark.parametrize("motor", sorted(K300_RANGES))
def test_katana300_encoder_and_angle_ranges(motor: int) -> None:
    cfg = kp.katana300_6m180()[motor - 1]
    (lo, hi), (a_lo, a_hi) = K300_RANGES[motor]
    assert cfg.encoder_range == (lo, hi)
    assert math.degrees(cfg.angle_limits[0]) == pytest.approx(a_lo)
    assert math.degrees(cfg.angle_limits[1]) == pytest.approx(a_hi)


def test_encoder_formula_at_known_points() -> None:
    cfgs = kp.katana300_6m180()
    # At the stopper (angleOffset) the encoder reads encoderOffset.
    for cfg, offset in zip(cfgs, (31000, -31000, -31000, 31000, 31000, 31000), strict=True):
        assert cfg.angle_to_encoder(cfg.angle_offset) == offset
    # Motor 2, KNI angle 0 (horizontal): -31000 + 94976 * 124.25 / 360 = 1779.9
    assert cfgs[1].angle_to_encoder(0.0) == 1780
    # Motor 3, DIR_NEGATIVE: 180 deg -> -31000 - 81408 * (52.7 - 180) / 360 = -2213.5...
    assert cfgs[2].angle_to_encoder_exact(math.pi) == pytest.approx(-31000 + 81408 * (180 - 52.7) / 360)
    # Deg per count (fact sheet): 0.00703, 0.00379, 0.00442
    assert 360 / cfgs[0].encoders_per_cycle == pytest.approx(0.00703, abs=5e-6)
    assert 360 / cfgs[1].encoders_per_cycle == pytest.approx(0.00379, abs=5e-6)
    assert 360 / cfgs[2].encoders_per_cycle == pytest.approx(0.00442, abs=5e-6)
    for cfg in cfgs:
        for counts in (-20000, 0, 12345):
            assert cfg.angle_to_encoder_exact(cfg.encoder_to_angle(counts)) == pytest.approx(counts)


def test_motor3_encoder_variants() -> None:
    # Katana 400 value 47488 gives -31000 .. 1977 (fact sheet); 94976 (slave firmware 1.xx) overflows int16
    assert kp.katana300_6m180(47488)[2].encoder_range == (-31000, 1977)
    lo, hi = kp.katana300_6m180(94976)[2].encoder_range
    assert (lo, hi) == (-31000, 32767)


def test_calibration_table() -> None:
    order = [c.motor for c in kp.calibration_sequence(kp.katana300_6m180())]
    assert order == [2, 3, 4, 5, 6, 1]
    after = {c.motor: (c.calibration_search, c.encoder_position_after) for c in kp.katana300_6m180()}
    assert after == {1: (1, 30000), 2: (-1, -30000), 3: (-1, -30000), 4: (1, 30000), 5: (1, 30000), 6: (1, 30000)}


def test_speed_units() -> None:
    cfg1, cfg2 = kp.katana300_6m180()[:2]
    # fact sheet: speed 25 ~ 17.6 deg/s, 180 ~ 127 deg/s, accel 1 ~ 70 deg/s^2 (51200 counts/turn)
    assert math.degrees(cfg1.counts_to_speed(25)) == pytest.approx(17.6, abs=0.05)
    assert math.degrees(cfg1.counts_to_speed(180)) == pytest.approx(127, abs=0.5)
    assert math.degrees(cfg1.counts_to_accel(1)) == pytest.approx(70, abs=0.5)
    # motor 2 (94976): 9.5 deg/s, 68 deg/s, 38 deg/s^2
    assert math.degrees(cfg2.counts_to_speed(25)) == pytest.approx(9.5, abs=0.05)
    assert math.degrees(cfg2.counts_to_speed(180)) == pytest.approx(68, abs=0.5)
    assert math.degrees(cfg2.counts_to_accel(1)) == pytest.approx(38, abs=0.5)


class TestJointMapping:
    def test_table(self) -> None:
        assert [(j.joint, j.motor) for j in JOINT_MAP] == [("waist", 1), ("shoulder", 2), ("elbow", 3)]

    def test_project_zero_is_arm_stretched_horizontally(self) -> None:
        driver = KatanaDriver("unused")
        # waist 0 -> KNI 180 deg: 31000 + 51200 * (6.65 - 180) / 360
        assert driver.joint_to_counts("waist", 0.0) == round(31000 + 51200 * (6.65 - 180) / 360)
        # shoulder 0 = horizontal -> KNI 0 deg: -31000 + 94976 * 124.25 / 360 = 1779.9
        assert driver.joint_to_counts("shoulder", 0.0) == 1780
        # elbow 0 = in line with link 2 -> KNI 180 deg (DIR_NEGATIVE)
        assert driver.joint_to_counts("elbow", 0.0) == round(-31000 - 81408 * (52.7 - 180) / 360)

    def test_shoulder_up_is_positive(self) -> None:
        driver = KatanaDriver("unused")
        # 90 deg up = KNI 90 deg: -31000 + 94976 * (124.25 - 90) / 360
        assert driver.joint_to_counts("shoulder", math.pi / 2) == round(-31000 + 94976 * (124.25 - 90) / 360)

    def test_project_limits(self) -> None:
        driver = KatanaDriver("unused")
        lo, hi = (math.degrees(a) for a in driver.joint_limits("waist"))
        assert lo == pytest.approx(6.65 - 180, abs=0.01) and hi == pytest.approx(353.35 - 180, abs=0.01)
        lo, hi = (math.degrees(a) for a in driver.joint_limits("shoulder"))
        assert lo == pytest.approx(-18.75, abs=0.01) and hi == pytest.approx(124.25, abs=0.01)
        lo, hi = (math.degrees(a) for a in driver.joint_limits("elbow"))
        assert lo == pytest.approx(52.7 - 180, abs=0.01) and hi == pytest.approx(302.7 - 180, abs=0.01)

    def test_out_of_range_names_joint_and_limit(self) -> None:
        driver = KatanaDriver("unused")
        from robot.hardware.errors import JointLimitError

        with pytest.raises(JointLimitError, match=r"shoulder .*-18\.75\.\.124\.25 deg"):
            driver.joint_to_counts("shoulder", math.radians(130))
        with pytest.raises(JointLimitError, match="elbow"):
            driver.joint_to_counts(2, math.radians(-130))
        with pytest.raises(JointLimitError, match=r"-31000\.\.6726"):
            driver.joint_to_counts(1, math.radians(-20))

"""KatanaDriver against the Katana 300 emulator over a pty and TCP."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import pytest
import serial

from robot.hardware.emulators import KatanaEmulator
from robot.hardware.emulators.katana_emulator import Mode
from robot.hardware.errors import CollisionError, JointLimitError, LinkLostError
from robot.hardware.katana import KatanaDriver

Factory = Callable[..., KatanaEmulator]
Closers = list[Callable[[], None]]


def hx(text: str) -> bytes:
    return bytes.fromhex(text.replace(" ", ""))


def be16(v: int) -> bytes:
    return v.to_bytes(2, "big", signed=True)


# KNI angles (deg) of a pose inside every motor's range: project (0.2, 0.3, -0.3) rad is near it.
HOME_KNI_DEG = (180.0, 20.0, 160.0, 180.0, 180.0, 0.0)


def connect(emu: KatanaEmulator, closers: Closers, **kwargs: Any) -> KatanaDriver:
    driver = KatanaDriver(emu.url, **kwargs)
    closers.append(driver.close)
    driver.connect()
    return driver


def calibrated_arm(factory: Factory, transport: str = "pty", **kwargs: Any) -> KatanaEmulator:
    return factory(transport, calibrated=True, initial_angles=[math.radians(a) for a in HOME_KNI_DEG], **kwargs)


def fast_limits(driver: KatanaDriver) -> None:
    for motor in (1, 2, 3):
        driver.set_speed_limit(motor, 180)
        driver.set_accel_limit(motor, 2)


def test_raw_exchanges_match_the_fact_sheet(katana_emulator: Factory, closers: Closers, transport: str) -> None:
    emu = katana_emulator(transport)
    port = serial.serial_for_url(emu.url, baudrate=57600, timeout=0.3)
    closers.append(port.close)
    port.write(hx("01 18 01 5A 3B 80"))  # Z
    assert port.read(3) == hx("7A E3 81")
    port.write(hx("01 18 01 42 31 80"))  # B
    reply = port.read(5)
    assert reply[:3] == bytes([ord("b"), 4, 19])  # a Katana 300 master firmware
    port.write(hx("01 18 02 44 01 C0 F2"))  # D 1
    reply = port.read(10)
    assert len(reply) == 10 and reply[:2] == hx("64 01")
    port.write(hx("01 18 03 4E 03 00 E7 60"))  # N 3 0
    assert len(port.read(15)) == 15 and emu.received("N") == [hx("4E 03 00")]
    port.write(hx("01 18 05 43 01 18 75 30 B0 E2"))  # C 1 24 +30000
    assert port.read(5)[:2] == hx("63 01")


def test_bad_crc_or_wrong_address_gets_no_reply(katana_emulator: Factory, closers: Closers) -> None:
    emu = katana_emulator("pty")
    port = serial.serial_for_url(emu.url, baudrate=57600, timeout=0.1)
    closers.append(port.close)
    port.write(hx("01 18 01 5A 3B 81"))  # Z with a wrong CRC
    assert port.read(3) == b""
    port.write(hx("01 19 01 5A 3B 80"))  # Z to address 25
    assert port.read(3) == b""
    assert emu.framer.stats.bad_crc == 1 and emu.wrong_address == 1
    port.write(hx("01 18 01 5A 3B 80"))
    assert port.read(3) == hx("7A E3 81")


def test_connect_reads_firmware(katana_emulator: Factory, closers: Closers, transport: str) -> None:
    emu = katana_emulator(transport, throttle=True)
    driver = connect(emu, closers)
    assert driver.info is not None
    assert driver.info.master_firmware == (4, 19)
    assert [s.motor for s in driver.info.slave_firmware if s] == [1, 2, 3, 4, 5, 6]
    assert all(s is not None and s.controller_type == 0 for s in driver.info.slave_firmware)
    assert [c[0] for c in emu.received()] == [ord("V")] * 6 + [ord("B")]
    assert emu.received("V")[0] == hx("56 01 20")


def test_move_and_read_back(katana_emulator: Factory, closers: Closers, transport: str) -> None:
    emu = calibrated_arm(katana_emulator, transport, throttle=True)
    driver = connect(emu, closers)
    driver.motors_on()
    fast_limits(driver)
    target = (0.2, 0.3, -0.3)
    reached = driver.move_joints(target, timeout=5.0)
    assert reached == pytest.approx(target, abs=0.02)
    # Encoder targets from the fact sheet's formula and the project convention
    # (waist = KNI - 180 deg, shoulder = KNI, elbow = KNI - 180 deg):
    waist = round(31000 + 51200 * (6.65 - (180 + math.degrees(0.2))) / 360)
    shoulder = round(-31000 + 94976 * (124.25 - math.degrees(0.3)) / 360)
    elbow = round(-31000 - 81408 * (52.7 - (180 + math.degrees(-0.3))) / 360)
    sent = emu.received("C")[-3:]
    assert sent == [
        hx("43 01 18") + be16(waist),
        hx("43 02 18") + be16(shoulder),
        hx("43 03 18") + be16(elbow),
    ]
    time.sleep(0.3)
    assert driver.read_joint_angles() == pytest.approx(target, abs=1e-3)
    true = emu.angles()
    assert math.degrees(true[0]) - 180 == pytest.approx(math.degrees(0.2), abs=0.01)
    assert math.degrees(true[1]) == pytest.approx(math.degrees(0.3), abs=0.01)
    assert math.degrees(true[2]) - 180 == pytest.approx(math.degrees(-0.3), abs=0.01)


def test_read_all_positions_is_one_request(katana_emulator: Factory, closers: Closers) -> None:
    emu = calibrated_arm(katana_emulator, "pty")
    driver = connect(emu, closers)
    n_before, d_before = len(emu.received("N")), len(emu.received("D"))
    angles = driver.read_joint_angles()
    assert len(emu.received("N")) == n_before + 1 and len(emu.received("D")) == d_before
    assert emu.received("N")[-1] == hx("4E 03 00")
    assert angles == pytest.approx([math.radians(0.0), math.radians(20.0), math.radians(-20.0)], abs=1e-3)


def test_motors_on_freeze_and_off(katana_emulator: Factory, closers: Closers) -> None:
    emu = calibrated_arm(katana_emulator, "pty")
    driver = connect(emu, closers)
    driver.motors_on()
    assert emu.modes() == (Mode.FREEZE,) * 6
    positions = emu.counters()
    # KNI switchRobotOn: D m, then C m 8 <current position>, for every motor
    c_requests = emu.received("C")
    assert c_requests == [bytes([0x43, m, 8]) + be16(positions[m - 1]) for m in range(1, 7)]
    assert driver.read_statuses() == (24,) * 6
    driver.motors_off([1, 2])
    assert emu.modes()[:2] == (Mode.OFF, Mode.OFF)
    assert driver.read_statuses()[:3] == (0, 0, 24)


def test_range_check_before_anything_is_sent(katana_emulator: Factory, closers: Closers) -> None:
    emu = calibrated_arm(katana_emulator, "pty")
    driver = connect(emu, closers)
    with pytest.raises(JointLimitError, match=r"shoulder .*124\.25"):
        driver.set_joint_targets([0.0, math.radians(125.0), 0.0])
    with pytest.raises(JointLimitError, match="waist"):
        driver.set_joint_target("waist", math.radians(175.0))
    with pytest.raises(JointLimitError, match="motor 3"):
        driver.set_motor_target(3, 26000)
    assert emu.received("C") == []


def test_speed_and_acceleration_limits(katana_emulator: Factory, closers: Closers) -> None:
    emu = calibrated_arm(katana_emulator, "pty")
    driver = connect(emu, closers)
    driver.set_speed_limit(1, 60)
    driver.set_accel_limit(1, 2)
    assert emu.received("S")[-2:] == [hx("53 01 03 3C 3C 00"), hx("53 01 04 02 00 00")]
    # 17.6 deg/s on motor 1 is 25 counts per 10 ms (fact sheet)
    assert driver.set_joint_speed_limit("waist", math.radians(17.6)) == 25
    assert emu.motors[0].speed_pos == 25 and emu.motors[0].speed_neg == 25
    with pytest.raises(ValueError):
        driver.set_speed_limit(1, 300)


def test_collision_is_reported_and_unblocked(katana_emulator: Factory, closers: Closers) -> None:
    emu = calibrated_arm(katana_emulator, "pty")
    driver = connect(emu, closers)
    driver.motors_on()
    fast_limits(driver)
    emu.inject_collision(2)
    with pytest.raises(CollisionError, match=r"\[2\]"):
        driver.move_joints([0.0, 0.4, -0.35], timeout=2.0)
    assert driver.read_statuses()[1] == 40
    driver.unblock(2)
    assert driver.read_statuses()[1] == 24
    assert driver.move_joints([0.0, 0.4, -0.35], timeout=3.0) == pytest.approx([0.0, 0.4, -0.35], abs=0.02)


def test_pushing_a_stopper_with_crash_limits_on_is_a_collision(katana_emulator: Factory, closers: Closers) -> None:
    start = [math.radians(a) for a in HOME_KNI_DEG]
    start[1] = math.radians(120.0)  # shoulder 4.25 deg (1121 counts) from its stopper at 124.25 deg
    emu = katana_emulator("pty", calibrated=True, initial_angles=start)
    driver = connect(emu, closers)
    driver.motors_on()
    fast_limits(driver)
    driver.set_crash_limits_enabled(True)
    assert emu.received("A")[-1] == hx("41 00 01")
    driver.set_actual_position(2, -28000)  # a wrong counter: the stopper now lies at about -29121
    driver.set_motor_target(2, -31000)  # so this target is ~1900 counts past it (crash limit 800)
    with pytest.raises(CollisionError):
        driver.wait_for_motors({2: -31000}, timeout=2.0)
    assert math.degrees(emu.angles()[1]) == pytest.approx(124.25)


def test_corrupt_reply_is_retried_and_counted(katana_emulator: Factory, closers: Closers) -> None:
    emu = calibrated_arm(katana_emulator, "pty")
    driver = connect(emu, closers)
    emu.corrupt_next(1)
    positions = driver.read_positions()
    assert positions == emu.counters()
    assert driver.stats.crc_errors == 1 and driver.stats.retries == 1


def test_calibration_sequence(katana_emulator: Factory, closers: Closers) -> None:
    # start 1.5 degrees inside each calibration stopper; the counters start at 0 (uncalibrated)
    from robot.hardware.katana_protocol import katana300_6m180

    start = [c.angle_offset + math.copysign(math.radians(1.5), c.angle_range) for c in katana300_6m180()]
    emu = katana_emulator("pty", initial_angles=start)
    assert emu.counters() == (0,) * 6
    driver = connect(emu, closers)
    fast = dict.fromkeys(range(1, 7), 200)
    final = driver.calibrate(speed=120, accel=2, poll_interval=0.03, operating_speed=fast, operating_accel=dict.fromkeys(fast, 2))
    # encoderPositionAfter per motor (fact sheet): 30000, -30000, -30000, 30000, 30000, 30000
    expected = (30000, -30000, -30000, 30000, 30000, 30000)
    assert all(abs(p - e) <= 100 for p, e in zip(final, expected, strict=True))
    assert driver.calibrated
    time.sleep(0.3)
    assert driver.read_positions() == pytest.approx(expected, abs=1)
    # the true angle now agrees with the counter: motor 2 at -30000 is 124.25 - 1000 * 360 / 94976 deg
    assert math.degrees(emu.angles()[1]) == pytest.approx(124.25 - 1000 * 360 / 94976, abs=0.01)
    assert math.degrees(emu.angles()[0]) == pytest.approx(6.65 + 1000 * 360 / 51200, abs=0.01)

    c = emu.received("C")
    assert c[:6] == [bytes([0x43, 128 + m, 24, 0, 0]) for m in range(1, 7)]  # C m+128 24 0 0
    searches = [r for r in c if r[2] == 24 and r[1] < 128 and abs(int.from_bytes(r[3:5], "big", signed=True)) == 32000]
    # calibration order 2, 3, 4, 5, 6, 1; motors 2 and 3 search negative
    assert [(r[1], int.from_bytes(r[3:5], "big", signed=True)) for r in searches] == [
        (2, -32000),
        (3, -32000),
        (4, 32000),
        (5, 32000),
        (6, 32000),
        (1, 32000),
    ]
    # before each search the counter is set to the far extreme opposite the search direction
    assert hx("43 82 08") + be16(31000) in c and hx("43 81 08") + be16(-31000) in c
    # then the counter is set to encoderOffset at the stopper: -31000 for motor 2, +31000 for motor 1
    assert hx("43 82 18") + be16(-31000) in c and hx("43 81 18") + be16(31000) in c
    a = emu.received("A")
    assert a[0] == hx("41 00 00") and a[-1] == hx("41 00 01")


def _detect_pty_disconnect(factory: Factory, closers: Closers) -> tuple[float, float]:
    """Cut the pty under a connected driver: (s to the LinkLostError, s for a later call to fail)."""
    emu = calibrated_arm(factory, "pty", throttle=True)
    driver = connect(emu, closers)
    driver.read_joint_angles()
    emu.drop_link()
    t0 = time.monotonic()
    with pytest.raises(LinkLostError, match="Katana link lost"):
        while time.monotonic() - t0 < 10.0:
            driver.read_joint_angles()
    detected = time.monotonic() - t0
    t1 = time.monotonic()
    with pytest.raises(LinkLostError):
        driver.read_positions()
    return detected, time.monotonic() - t1


def _detect_tcp_disconnect(factory: Factory, closers: Closers) -> float:
    """Close the TCP client under a connected driver: s to the LinkLostError; then reconnect."""
    emu = calibrated_arm(factory, "tcp")
    driver = connect(emu, closers)
    driver.read_joint_angles()
    emu.disconnect_client()
    t0 = time.monotonic()
    with pytest.raises(LinkLostError):
        while time.monotonic() - t0 < 10.0:
            driver.read_joint_angles()
    detected = time.monotonic() - t0
    assert driver.link_error is not None
    driver.connect()  # reconnecting clears the flag
    assert driver.read_positions() == emu.counters()
    return detected


def test_disconnect_pty_is_detected_and_flagged(katana_emulator: Factory, closers: Closers) -> None:
    _detect_pty_disconnect(katana_emulator, closers)


def test_disconnect_tcp_is_detected_and_reconnect_clears_it(katana_emulator: Factory, closers: Closers) -> None:
    _detect_tcp_disconnect(katana_emulator, closers)


# ----- deadlines in wall-clock time (make test-realtime): a loaded machine's stalls would trip them -----
@pytest.mark.realtime
def test_disconnect_pty_detected_within_200ms(katana_emulator: Factory, closers: Closers) -> None:
    detected, later = _detect_pty_disconnect(katana_emulator, closers)
    assert detected < 0.2
    assert later < 0.01  # flagged: later calls fail at once


@pytest.mark.realtime
def test_disconnect_tcp_detected_within_200ms(katana_emulator: Factory, closers: Closers) -> None:
    assert _detect_tcp_disconnect(katana_emulator, closers) < 0.2


@pytest.mark.realtime
def test_tcp_read_rate(katana_emulator: Factory, closers: Closers) -> None:
    emu = calibrated_arm(katana_emulator, "tcp")
    driver = connect(emu, closers)
    t0 = time.monotonic()
    for _ in range(50):
        driver.read_joint_angles()
    assert (time.monotonic() - t0) / 50 < 0.02

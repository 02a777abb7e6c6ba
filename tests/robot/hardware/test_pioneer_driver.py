"""PioneerDriver against the ARCOS emulator over a pty and TCP."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest
import serial

from robot.hardware import arcos
from robot.hardware.arcos import Command
from robot.hardware.emulators import BaseCommand, BaseState, PioneerEmulator
from robot.hardware.emulators.pioneer_emulator import Phase
from robot.hardware.errors import HandshakeError, LinkLostError
from robot.hardware.pioneer import DEFAULT_BAUD_CYCLE, Odometry, PioneerDriver, PioneerState

Factory = Callable[..., PioneerEmulator]
Closers = list[Callable[[], None]]


def hx(text: str) -> bytes:
    return bytes.fromhex(text.replace(" ", ""))


def connect(
    emu: PioneerEmulator, closers: Closers, request_config: bool = True, default_timeouts: bool = False, **kwargs: Any
) -> PioneerDriver:
    """Connected driver. Unless ``default_timeouts``, the link timeout is relaxed to 0.5 s: the
    emulator shares this process's threads, and the tests not about link loss must not trip on
    scheduling hiccups."""
    kwargs.setdefault("sync_timeout", 0.3)
    if not default_timeouts:
        kwargs.setdefault("link_timeout", 0.5)
    driver = PioneerDriver(emu.url, **kwargs)
    closers.append(driver.close)
    driver.connect(request_config=request_config)
    return driver


def latest(driver: PioneerDriver) -> PioneerState:
    state = driver.state
    assert state is not None
    return state


def wait_until(predicate: Callable[[], bool], timeout: float, step: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return predicate()


def read_exact(port: serial.SerialBase, n: int, timeout: float = 1.0) -> bytes:
    deadline = time.monotonic() + timeout
    out = b""
    while len(out) < n and time.monotonic() < deadline:
        out += port.read(n - len(out))
    return out


def test_handshake_bytes_match_the_fact_sheet(pioneer_emulator: Factory, closers: Closers, transport: str) -> None:
    emu = pioneer_emulator(transport, name="MyP3AT")
    port = serial.serial_for_url(emu.url, baudrate=9600, timeout=0.05)
    closers.append(port.close)
    time.sleep(0.05)
    port.write(hx("FA FB 03 00 00 00"))
    assert read_exact(port, 6) == hx("FA FB 03 00 00 00")
    port.write(hx("FA FB 03 01 00 01"))
    assert read_exact(port, 6) == hx("FA FB 03 01 00 01")
    port.write(hx("FA FB 03 02 00 02"))
    sync2 = "FA FB 1A 02 4D 79 50 33 41 54 00 50 69 6F 6E 65 65 72 00 70 33 61 74 2D 73 68 00 01 34"
    assert read_exact(port, 29) == hx(sync2)
    time.sleep(0.25)
    assert port.read(100) == b"", "no SIP may be sent before OPEN"
    port.write(hx("FA FB 06 01 3B 01 00 02 3B"))  # ARIA-style OPEN with int 1
    first = read_exact(port, 3)
    assert first[:2] == hx("FA FB")
    body = read_exact(port, first[2])
    assert body[0] == 0x32  # stopped SIP
    port.write(hx("FA FB 03 02 00 02"))  # CLOSE
    assert wait_until(lambda: emu.phase is Phase.WAIT_SYNC0, 1.0)


def test_out_of_order_sync_restarts_handshake(pioneer_emulator: Factory, closers: Closers) -> None:
    emu = pioneer_emulator("pty")
    port = serial.serial_for_url(emu.url, baudrate=9600, timeout=0.05)
    closers.append(port.close)
    port.write(hx("FA FB 03 00 00 00"))
    assert read_exact(port, 6) == hx("FA FB 03 00 00 00")
    port.write(hx("FA FB 03 02 00 02"))  # SYNC2 before SYNC1: back to the start, no reply
    assert port.read(50) == b""
    assert wait_until(lambda: emu.phase is Phase.WAIT_SYNC0, 0.5)


def test_connect_reports_identity_config_and_disabled_motors(pioneer_emulator: Factory, closers: Closers, transport: str) -> None:
    emu = pioneer_emulator(transport, name="MyP3AT", throttle=True)
    driver = connect(emu, closers)
    assert driver.identity == arcos.RobotIdentity("MyP3AT", "Pioneer", "p3at-sh")
    assert driver.params.dist_conv == 1.0
    assert driver.config is not None and driver.config.watchdog_s == 2.0
    assert driver.config.sip_cycle_s == 0.1
    state = driver.wait_for_state()
    assert not state.motors_enabled  # always disabled after a new connection
    assert state.battery == pytest.approx(12.9)
    driver.enable_motors()
    assert wait_until(lambda: latest(driver).motors_enabled, 1.0)
    assert arcos.ClientCommand(Command.ENABLE, 1) in emu.received()
    numbers = [c.number for c in emu.received()]
    assert numbers[:5] == [0, 1, 2, 1, 0]  # SYNC0, SYNC1, SYNC2, OPEN, PULSE


@pytest.mark.realtime  # a rate in wall-clock time: a stalled machine sends fewer SIPs in 0.6 s
def test_sip_stream_runs_at_the_sip_cycle(pioneer_emulator: Factory, closers: Closers) -> None:
    emu = pioneer_emulator("pty", throttle=True)
    driver = connect(emu, closers, request_config=False)
    start = driver.wait_for_state().seq
    time.sleep(0.6)
    assert 5 <= latest(driver).seq - start <= 7  # 100 ms cycle


def test_velocity_command_moves_the_robot(pioneer_emulator: Factory, closers: Closers, transport: str) -> None:
    emu = pioneer_emulator(transport)
    driver = connect(emu, closers)
    driver.enable_motors()
    driver.set_accelerations(4.0, 4.0, math.radians(600), math.radians(600))
    driver.set_velocity(0.4, 0.0)
    assert wait_until(lambda: abs(latest(driver).v - 0.4) < 0.01, 2.0)
    s0 = driver.wait_for_state()
    s = driver.wait_for_state(newer_than=s0.seq + 4)  # five SIP cycles on
    assert (s.x - s0.x) / (s.stamp - s0.stamp) == pytest.approx(0.4, abs=0.05)
    assert s.left_velocity == pytest.approx(0.4, abs=0.01) and s.right_velocity == pytest.approx(0.4, abs=0.01)
    assert s.sip.packet_type == 0x33  # moving
    assert arcos.ClientCommand(Command.VEL, 400) in emu.received()

    driver.set_velocity(0.0, math.radians(30))
    assert wait_until(lambda: abs(latest(driver).omega - math.radians(30)) < 0.01 and abs(latest(driver).v) < 0.005, 2.0)
    s = driver.wait_for_state()
    # omega = (R - L) * 0.0034 / 2 with wheels in mm/s: R = -L = 0.5236 / 0.0034 mm/s
    assert s.right_velocity == pytest.approx(math.radians(30) / 0.0034 / 1000, abs=0.003)
    assert s.left_velocity == pytest.approx(-math.radians(30) / 0.0034 / 1000, abs=0.003)
    assert arcos.ClientCommand(Command.RVEL, 30) in emu.received()
    s1 = driver.wait_for_state(newer_than=s.seq + 4)
    dth = (s1.theta - s.theta + math.pi) % (2 * math.pi) - math.pi
    assert dth / (s1.stamp - s.stamp) == pytest.approx(math.radians(30), abs=math.radians(5))

    driver.stop()
    assert wait_until(lambda: latest(driver).v == 0.0 and latest(driver).omega == 0.0, 2.0)
    assert wait_until(lambda: latest(driver).sip.packet_type == 0x32, 1.0)


def test_vel2_wheel_velocities(pioneer_emulator: Factory, closers: Closers) -> None:
    emu = pioneer_emulator("tcp")
    driver = connect(emu, closers)
    driver.enable_motors()
    driver.set_accelerations(2.0, 2.0, math.radians(500), math.radians(500))
    driver.set_wheel_velocities(0.100, -0.060)
    # the fact sheet's VEL2 left +100 / right -60 mm/s packet
    assert wait_until(lambda: emu.received(Command.VEL2) == [arcos.decode_command(hx("20 3B FD 05"))], 1.0)
    assert wait_until(lambda: abs(latest(driver).left_velocity - 0.100) < 0.003, 2.0)
    assert latest(driver).right_velocity == pytest.approx(-0.060, abs=0.003)


def test_motion_ignored_until_enabled(pioneer_emulator: Factory, closers: Closers) -> None:
    emu = pioneer_emulator("pty")
    driver = connect(emu, closers)
    driver.set_velocity(0.3, 0.0)
    time.sleep(0.3)
    assert latest(driver).v == 0.0
    assert emu.world_state.x == 0.0


def test_watchdog_stops_and_resumes(pioneer_emulator: Factory, closers: Closers) -> None:
    emu = pioneer_emulator("pty", watchdog=0.3)
    driver = connect(emu, closers, pulse_interval=None)
    driver.enable_motors()
    driver.set_accelerations(2.0, 2.0)
    driver.set_velocity(0.3, 0.0)

    def pulsing_until_at_speed() -> bool:
        driver.pulse()
        return abs(latest(driver).v - 0.3) < 0.01

    assert wait_until(pulsing_until_at_speed, 2.0, step=0.05)
    assert wait_until(lambda: emu.watchdog_tripped, 1.0)
    assert wait_until(lambda: latest(driver).v == 0.0, 1.0)
    assert driver.connected  # SIPs keep flowing while stopped
    seq = latest(driver).seq
    driver.wait_for_state()
    assert latest(driver).seq > seq
    # any packet revives the last setpoints (pulsed on: one pulse alone gives the robot 0.3 s before it trips again)
    assert wait_until(pulsing_until_at_speed, 10.0, step=0.05)


def test_keepalive_pulses_prevent_the_watchdog(pioneer_emulator: Factory, closers: Closers) -> None:
    emu = pioneer_emulator("pty", watchdog=1.0)
    driver = connect(emu, closers, pulse_interval=0.1)
    driver.enable_motors()
    # 12 pulses: more than a watchdog period of client silence but for them (pulses, not a wall-clock window)
    assert wait_until(lambda: len(emu.received(Command.PULSE)) >= 12, 30.0)
    assert not emu.watchdog_tripped and emu.watchdog_trips == 0
    assert driver.stats.pulses_sent >= 10  # the keepalives (the others: the connect's PULSE, a request's)


def test_bad_packets_are_dropped_and_counted(pioneer_emulator: Factory, closers: Closers) -> None:
    emu = pioneer_emulator("pty")
    driver = connect(emu, closers)
    sip = hx("FA FB 22 32 E8 03 38 7F 00 04 00 00 00 00 81 00 00 00 00 01 00 00 00 00 00 00 FF 00 81 00 00 00 00 00 00 BC 21")
    before = driver.stats
    emu.inject(hx("FA FB 02 00 00"))  # impossible count
    emu.inject(sip[:-1] + b"\x22")  # checksum error
    emu.inject(arcos.frame(b"\x32\x00\x00"))  # valid checksum, SIP too short
    emu.inject(b"\x13\x37\x00")  # line noise
    emu.inject(sip[:15])  # truncated, followed by the emulator's own stream

    def counted(bad_checksum: int) -> bool:
        d = driver.stats
        return (d.bad_checksum - before.bad_checksum >= bad_checksum and d.truncated > before.truncated
                and d.bad_length > before.bad_length and d.malformed > before.malformed)

    assert wait_until(lambda: counted(1), 10.0)
    emu.corrupt_next(1)
    assert wait_until(lambda: counted(2), 10.0)
    after = driver.stats
    assert after.malformed - before.malformed == 1
    assert after.skipped_bytes > before.skipped_bytes
    assert driver.connected and driver.link_error is None
    seq = latest(driver).seq
    assert driver.wait_for_state(newer_than=seq).seq > seq


def _detect_pty_disconnect(factory: Factory, closers: Closers) -> float:
    """Cut the pty under a connected driver: s to the link-lost callback; later calls must fail."""
    emu = factory("pty", throttle=True)
    lost = threading.Event()
    driver = connect(emu, closers, default_timeouts=True, on_link_lost=lambda err: lost.set())
    driver.enable_motors()
    driver.wait_for_state()
    t0 = time.monotonic()
    emu.drop_link()
    assert lost.wait(10.0)
    detected = time.monotonic() - t0
    assert isinstance(driver.link_error, LinkLostError)
    assert "nothing received" in str(driver.link_error)
    with pytest.raises(LinkLostError, match="Pioneer link lost"):
        driver.set_velocity(0.1, 0.0)
    with pytest.raises(LinkLostError):
        driver.wait_for_state()
    return detected


def _detect_tcp_disconnect(factory: Factory, closers: Closers) -> float:
    """Close the TCP client under a connected driver: s to the link-lost callback."""
    emu = factory("tcp")
    lost = threading.Event()
    driver = connect(emu, closers, default_timeouts=True, on_link_lost=lambda err: lost.set())
    driver.wait_for_state()
    t0 = time.monotonic()
    emu.disconnect_client()
    assert lost.wait(10.0)
    detected = time.monotonic() - t0
    assert not driver.connected
    with pytest.raises(LinkLostError):
        driver.stop()
    return detected


def test_disconnect_pty_is_detected_and_flagged(pioneer_emulator: Factory, closers: Closers) -> None:
    _detect_pty_disconnect(pioneer_emulator, closers)


def test_disconnect_tcp_is_detected_and_flagged(pioneer_emulator: Factory, closers: Closers) -> None:
    _detect_tcp_disconnect(pioneer_emulator, closers)


# ----- deadlines and rates in wall-clock time (make test-realtime): a loaded machine's stalls would trip them -----
@pytest.mark.realtime
def test_disconnect_pty_detected_within_200ms(pioneer_emulator: Factory, closers: Closers) -> None:
    assert _detect_pty_disconnect(pioneer_emulator, closers) < 0.2


@pytest.mark.realtime
def test_disconnect_tcp_detected_within_200ms(pioneer_emulator: Factory, closers: Closers) -> None:
    assert _detect_tcp_disconnect(pioneer_emulator, closers) < 0.2


def test_close_stops_robot_and_ends_session(pioneer_emulator: Factory, closers: Closers, transport: str) -> None:
    emu = pioneer_emulator(transport)
    driver = connect(emu, closers)
    driver.enable_motors()
    assert wait_until(lambda: emu.motors_enabled, 1.0)
    driver.close()
    assert wait_until(lambda: emu.phase is Phase.WAIT_SYNC0, 1.0)
    assert not emu.motors_enabled
    assert [c.number for c in emu.received()][-2:] == [Command.STOP, Command.CLOSE]
    driver.close()  # idempotent


def test_reconnect_closes_a_stale_session(pioneer_emulator: Factory, closers: Closers, transport: str) -> None:
    emu = pioneer_emulator(transport)
    port = serial.serial_for_url(emu.url, baudrate=9600, timeout=0.05)
    for packet in ("FA FB 03 00 00 00", "FA FB 03 01 00 01", "FA FB 03 02 00 02", "FA FB 03 01 00 01"):
        port.write(hx(packet))
        time.sleep(0.03)
    assert wait_until(lambda: emu.phase is Phase.OPEN, 1.0)
    port.close()  # client vanishes without CLOSE; the server keeps streaming SIPs
    driver = connect(emu, closers)
    assert driver.identity is not None
    assert Command.CLOSE in [c.number for c in emu.received()]
    assert emu.phase is Phase.OPEN


def test_handshake_fails_cleanly_without_robot(pioneer_emulator: Factory) -> None:
    emu = pioneer_emulator("pty")
    emu.drop_link()
    driver = PioneerDriver(emu.url, sync_timeout=0.05, sync_attempts=3)
    with pytest.raises(HandshakeError):
        driver.connect()
    assert not driver.connected


def test_hostbaud_switch(pioneer_emulator: Factory, closers: Closers) -> None:
    emu = pioneer_emulator("pty", throttle=True)
    driver = connect(emu, closers)
    assert driver.set_baud(38400)
    # the fact sheet's HOSTBAUD 2 (38400) packet
    assert emu.received(Command.HOSTBAUD)[-1] == arcos.decode_command(arcos.unframe(hx("FA FB 06 32 3B 02 00 34 3B")))
    assert emu.baud == 38400
    seq = latest(driver).seq
    time.sleep(0.35)
    assert latest(driver).seq >= seq + 2
    assert driver.connected


def test_a_reconnect_starts_at_the_baud_the_robot_was_switched_to(pioneer_emulator: Factory, closers: Closers) -> None:
    """A robot keeps a HOSTBAUD speed until powered off: the next handshake goes straight to it, its
    SYNC0 the first bytes the robot takes in (none sent at the power-on 9600 and garbled)."""
    emu = pioneer_emulator("pty", throttle=True)
    driver = connect(emu, closers, baud_candidates=(9600, 38400), attempts_per_baud=2, pulse_interval=None,
                     request_config=False)
    assert driver.set_baud(38400) and emu.baud == 38400
    driver.close()
    assert wait_until(lambda: emu.phase is Phase.WAIT_SYNC0, 5.0)
    before = emu.bytes_received
    driver.connect(request_config=False)
    assert driver.baudrate == 38400
    assert emu.bytes_received - before == 5 * 6  # SYNC0, SYNC1, SYNC2, OPEN, PULSE: nothing garbled before them


def test_baud_cycling_finds_the_robot(pioneer_emulator: Factory, closers: Closers) -> None:
    emu = pioneer_emulator("pty", baud=38400, throttle=True)  # left at 38400 by an earlier session
    driver = connect(emu, closers, baud_candidates=DEFAULT_BAUD_CYCLE, attempts_per_baud=1, sync_timeout=0.15)
    assert driver.baudrate == 38400
    assert driver.identity is not None and driver.identity.subclass == "p3at-sh"


@pytest.mark.realtime  # a duration in wall-clock time
def test_throttled_bytes_take_wire_time(pioneer_emulator: Factory, closers: Closers) -> None:
    emu = pioneer_emulator("pty", throttle=True, name="MyP3AT")
    port = serial.serial_for_url(emu.url, baudrate=9600, timeout=0.01)
    closers.append(port.close)
    for packet in ("FA FB 03 00 00 00", "FA FB 03 01 00 01"):
        port.write(hx(packet))
        read_exact(port, 6)
    t0 = time.monotonic()
    port.write(hx("FA FB 03 02 00 02"))
    reply = read_exact(port, 29)
    elapsed = time.monotonic() - t0
    assert len(reply) == 29
    assert elapsed >= 29 * 10 / 9600 * 0.95  # 29 bytes at 9600 baud, 10 bits each


def test_stall_flags(pioneer_emulator: Factory, closers: Closers) -> None:
    emu = pioneer_emulator("pty")
    driver = connect(emu, closers)
    driver.enable_motors()
    driver.set_accelerations(2.0, 2.0)
    driver.set_velocity(0.2, 0.0)
    emu.set_stall(True, False)
    assert wait_until(lambda: latest(driver).stall_left and not latest(driver).stall_right, 1.0)
    assert wait_until(lambda: latest(driver).left_velocity == 0.0 and latest(driver).right_velocity > 0.1, 1.0)


def test_seto_resets_odometry(pioneer_emulator: Factory, closers: Closers) -> None:
    emu = pioneer_emulator("pty")
    driver = connect(emu, closers)
    driver.enable_motors()
    driver.set_accelerations(5.0, 5.0)
    driver.set_velocity(0.5, 0.0)
    assert wait_until(lambda: latest(driver).x > 0.1, 2.0)
    driver.stop()
    assert wait_until(lambda: latest(driver).v == 0.0, 2.0)
    driver.reset_odometry()
    time.sleep(0.15)
    s = driver.wait_for_state()
    assert abs(s.x) < 0.002 and abs(s.y) < 0.002


def test_pluggable_motion_model(pioneer_emulator: Factory, closers: Closers) -> None:
    class Teleport:
        """Ignores the command, puts the robot 2 m ahead and 90 degrees left, records the calls."""

        def __init__(self) -> None:
            self.calls: list[tuple[float, BaseCommand]] = []

        @property
        def state(self) -> BaseState:
            return BaseState(2.0, 0.0, math.pi / 2, 0.0, 0.0)

        def step(self, dt: float, command: BaseCommand) -> BaseState:
            self.calls.append((dt, command))
            return self.state

    model = Teleport()
    emu = pioneer_emulator("pty", motion=model)
    driver = connect(emu, closers)
    s = driver.wait_for_state()
    assert (s.x, s.y) == pytest.approx((2.0, 0.0))
    assert s.theta == pytest.approx(math.pi / 2, abs=2e-3)
    assert model.calls and model.calls[0][0] == pytest.approx(0.01)


def test_odometry_unwraps_the_15_bit_counter() -> None:
    odo = Odometry()

    def sip(x_mm: int) -> arcos.Sip:
        raw = arcos.encode_sip(arcos.Sip(x=x_mm / 1000, y=0.0, theta=0.0, left_velocity=0, right_velocity=0, battery=12.0))
        return arcos.parse_sip(arcos.unframe(raw))

    odo.update(sip(16380))
    assert odo.update(sip(16385))[0] == pytest.approx(16.385)  # counter wrapped to -16383 mm
    assert odo.update(sip(16395))[0] == pytest.approx(16.395)

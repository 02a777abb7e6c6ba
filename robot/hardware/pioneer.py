"""Pioneer 3-AT driver over pyserial (a device path or a ``socket://host:port`` URL).

Units at the API: m, m/s, m/s^2, rad, rad/s, rad/s^2, V, s.

A background reader thread parses the SIP stream into :attr:`PioneerDriver.state`,
sends PULSE keep-alives when nothing else has been sent for ``pulse_interval``,
and flags the link as lost (:class:`~robot.hardware.errors.LinkLostError`) when
no byte arrives for ``link_timeout``, no valid packet for ``packet_timeout``, or
the port fails. Bad packets are dropped and counted (:attr:`PioneerDriver.stats`).
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import TracebackType

import serial

from robot.hardware import arcos
from robot.hardware.arcos import Command, ConfigPacket, RobotIdentity, RobotParams, Sip
from robot.hardware.clock import Clock
from robot.hardware.errors import HandshakeError, LinkLostError
from robot.hardware.simlink import open_port, port_clock

DEFAULT_BAUD_CYCLE: tuple[int, ...] = (9600, 38400, 19200, 115200, 57600)
"""Order in which bauds are tried when the robot does not answer (p2os order)."""


@dataclass(frozen=True)
class PioneerState:
    """Latest robot state, built from one SIP."""

    stamp: float
    """driver clock time when the SIP was parsed, s"""
    seq: int
    """number of SIPs received in this session"""
    x: float
    """odometric x, m (counter wrap undone)"""
    y: float
    """odometric y, m"""
    theta: float
    """heading, rad in [-pi, pi), + counter-clockwise"""
    v: float
    """m/s"""
    omega: float
    """rad/s"""
    left_velocity: float
    """m/s"""
    right_velocity: float
    """m/s"""
    battery: float
    """V"""
    motors_enabled: bool
    stall_left: bool
    stall_right: bool
    sip: Sip


@dataclass(frozen=True)
class PioneerStats:
    """Link counters (since connect)."""

    packets: int
    sips: int
    bad_checksum: int
    bad_length: int
    truncated: int
    malformed: int
    skipped_bytes: int
    pulses_sent: int
    commands_sent: int

    @property
    def dropped(self) -> int:
        """Packets dropped for any reason."""
        return self.bad_checksum + self.bad_length + self.truncated + self.malformed


class Odometry:
    """Turns the SIP's wrapping 15-bit position counters into a continuous pose."""

    def __init__(self, params: RobotParams = arcos.P3AT_SH) -> None:
        self.period = 0x8000 * params.dist_conv / 1000.0
        self.reset()

    def reset(self) -> None:
        """Start again from the next SIP's absolute counters."""
        self._prev: tuple[float, float] | None = None
        self.x = self.y = 0.0

    def update(self, sip: Sip) -> tuple[float, float]:
        """Fold the counter change since the last SIP into the pose; returns (x, y) in m."""
        if self._prev is None:
            self.x, self.y = sip.x, sip.y
        else:
            half = 0.5 * self.period
            self.x += (sip.x - self._prev[0] + half) % self.period - half
            self.y += (sip.y - self._prev[1] + half) % self.period - half
        self._prev = (sip.x, sip.y)
        return self.x, self.y


class PioneerDriver:
    """ARCOS client for a Pioneer 3-AT.

    Args:
        port: device path or pyserial URL (``socket://host:8101``).
        baudrate: baud to connect at (the robot powers up at 9600).
        baud_candidates: bauds to cycle through when the robot is silent
            (default: only ``baudrate``; :data:`DEFAULT_BAUD_CYCLE` mimics p2os).
        attempts_per_baud: silent SYNC attempts before the next baud.
        sync_timeout: s to wait for each SYNC reply.
        sync_attempts: total SYNC packets before giving up (default from the bauds).
        pulse_interval: s of client silence after which a PULSE is sent (None = never);
            shortened to a quarter of the CONFIG watchdog if that is smaller.
        link_timeout: s without any received byte after which the link is declared lost
            (the SIP stream leaves gaps of about one SIP cycle).
        packet_timeout: s without a valid packet after which the link is declared lost.
        params: conversion factors (default: chosen from the SYNC2 subclass).
        min_command_interval: s between client packets (the manual asks for 3-5 ms).
        on_link_lost: called once, from the reader thread, with the error.
        clock: what time and waits mean (default: the port's, i.e. real time unless a ``sim://`` link).
    """

    def __init__(
        self,
        port: str,
        baudrate: int = 9600,
        *,
        baud_candidates: Sequence[int] | None = None,
        attempts_per_baud: int = 4,
        sync_timeout: float = 1.0,
        sync_attempts: int | None = None,
        pulse_interval: float | None = 0.5,
        link_timeout: float = 0.15,
        packet_timeout: float = 1.0,
        params: RobotParams | None = None,
        min_command_interval: float = 0.004,
        on_link_lost: Callable[[LinkLostError], None] | None = None,
        clock: Clock | None = None,
    ) -> None:
        self.port = port
        self.clock: Clock = clock or port_clock(port)
        self.baudrate = baudrate
        self.baud_candidates = tuple(baud_candidates) if baud_candidates else (baudrate,)
        self.attempts_per_baud = attempts_per_baud
        self.sync_timeout = sync_timeout
        self.sync_attempts = sync_attempts or max(10, attempts_per_baud * len(self.baud_candidates) + 3)
        self.pulse_interval = pulse_interval
        self.link_timeout = link_timeout
        self.packet_timeout = packet_timeout
        self.min_command_interval = min_command_interval
        self.on_link_lost = on_link_lost
        self._fixed_params = params
        self.params: RobotParams = params or arcos.P3AT_SH
        self.identity: RobotIdentity | None = None
        self.config: ConfigPacket | None = None
        self._ser: serial.SerialBase | None = None
        self._framer = arcos.PacketFramer()
        self._odometry = Odometry(self.params)
        self._cond = self.clock.condition()
        self._write_lock = self.clock.lock()
        self._stop = self.clock.event()
        self._reader_thread: threading.Thread | None = None
        self._state: PioneerState | None = None
        self._link_error: LinkLostError | None = None
        self._last_packet = 0.0
        self._last_rx = 0.0
        self._last_tx = 0.0
        self._link_check_paused_until = 0.0
        self._packets = 0
        self._sips = 0
        self._malformed = 0
        self._pulses = 0
        self._commands = 0
        self._config_seq = 0

    # -- lifecycle ---------------------------------------------------------------

    def connect(self, *, enable_motors: bool = False, request_config: bool = True) -> RobotIdentity:
        """Open the port, run SYNC0/1/2, OPEN, PULSE, optionally CONFIG and ENABLE 1.

        Returns the SYNC2 identity; raises HandshakeError if the robot does not answer.
        """
        if self._ser is not None:
            raise RuntimeError("already connected")
        self._reset_session()
        try:
            self._ser = open_port(self.port, baudrate=self._first_baud(), timeout=0.01)  # type: ignore[assignment]
        except (serial.SerialException, OSError, ValueError) as exc:
            raise HandshakeError(f"cannot open {self.port}: {exc}") from exc
        try:
            identity = self._handshake()
            self.identity = identity
            if self._fixed_params is None:
                self.params = arcos.params_for(identity.subclass)
            self._odometry = Odometry(self.params)
            self._write(arcos.encode_command(Command.OPEN))
            self._write(arcos.encode_command(Command.PULSE))
            self._last_packet = self._last_rx = self.clock.now()
            self._link_check_paused_until = self._last_packet + max(1.0, self.sync_timeout)
            self._stop.clear()
            self._reader_thread = self.clock.thread(self._reader, "pioneer-reader")
            self._reader_thread.start()
            try:
                self.wait_for_state(timeout=max(1.0, self.sync_timeout))
            except TimeoutError as exc:
                raise HandshakeError(f"no SIP from {self.port} after OPEN") from exc
            self._link_check_paused_until = 0.0
            if request_config:
                self.config = self.request_config()
                watchdog = self.config.watchdog_s if self.config else None
                if self.pulse_interval is not None and watchdog:
                    self.pulse_interval = min(self.pulse_interval, watchdog / 4.0)
            if enable_motors:
                self.enable_motors(True)
        except BaseException:
            self._shutdown()
            raise
        return identity

    def _first_baud(self) -> int:
        """The baud a handshake starts at: the last one the robot answered at (a robot keeps a HOSTBAUD
        speed until it is powered off), else the first candidate."""
        return self.baudrate if self.baudrate in self.baud_candidates else self.baud_candidates[0]

    def _reset_session(self) -> None:
        self._framer = arcos.PacketFramer()
        self._state = None
        self._link_error = None
        self.config = None
        self._packets = self._sips = self._malformed = self._pulses = self._commands = 0

    def close(self) -> None:
        """Stop the robot, send CLOSE and release the port (safe to call twice)."""
        if self._ser is None:
            return
        if self._link_error is None:
            for packet in (arcos.encode_command(Command.STOP), arcos.encode_command(Command.CLOSE)):
                try:
                    self._write(packet)
                except LinkLostError:
                    break
        self._shutdown()

    def _shutdown(self) -> None:
        self._stop.set()
        t = self._reader_thread
        if t is not None and t is not threading.current_thread():
            t.join(1.0)
        self._reader_thread = None
        ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                ser.flush()
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()

    def __enter__(self) -> PioneerDriver:
        if self._ser is None:
            self.connect()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    # -- state ---------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        """True between a successful connect() and close(), while the link is up."""
        return self._ser is not None and self._reader_thread is not None and self._link_error is None

    @property
    def link_error(self) -> LinkLostError | None:
        """Why the link was declared lost, or None."""
        return self._link_error

    def check_link(self) -> None:
        """Raise the LinkLostError if the link is lost."""
        if self._link_error is not None:
            raise self._link_error

    @property
    def state(self) -> PioneerState | None:
        """Latest state (None before the first SIP)."""
        with self._cond:
            return self._state

    def wait_for_state(self, timeout: float = 1.0, newer_than: int | None = None) -> PioneerState:
        """Block until a SIP newer than ``newer_than`` (default: the current one) arrives."""
        deadline = self.clock.now() + timeout
        with self._cond:
            seq0 = (self._state.seq if self._state else 0) if newer_than is None else newer_than
            while self._state is None or self._state.seq <= seq0:
                self.check_link()
                left = deadline - self.clock.now()
                if left <= 0:
                    raise TimeoutError(f"no SIP within {timeout} s")
                self._cond.wait(left)
            return self._state

    @property
    def stats(self) -> PioneerStats:
        """Counters of packets received, dropped and sent."""
        f = self._framer.stats
        return PioneerStats(
            packets=self._packets,
            sips=self._sips,
            bad_checksum=f.bad_checksum,
            bad_length=f.bad_length,
            truncated=f.truncated,
            malformed=self._malformed,
            skipped_bytes=f.skipped_bytes,
            pulses_sent=self._pulses,
            commands_sent=self._commands,
        )

    # -- commands ---------------------------------------------------------------------

    def send_command(self, command: int, arg: int | str | bytes | None = None) -> None:
        """Send any client command (raw ARCOS units)."""
        self._send(arcos.encode_command(command, arg))

    def pulse(self) -> None:
        """PULSE keep-alive."""
        self.send_command(Command.PULSE)

    def enable_motors(self, on: bool = True) -> None:
        """ENABLE 1 / ENABLE 0."""
        self.send_command(Command.ENABLE, 1 if on else 0)

    def set_velocity(self, v: float, omega: float) -> None:
        """VEL and RVEL: translational (m/s) and rotational (rad/s, + CCW) setpoints."""
        self.set_translational_velocity(v)
        self.set_rotational_velocity(omega)

    def set_translational_velocity(self, v: float) -> None:
        """VEL, m/s (rounded to 1 mm/s, clipped to the absolute limit)."""
        self.send_command(Command.VEL, _clip_round(v * 1000.0, self.params.max_velocity * 1000.0))

    def set_rotational_velocity(self, omega: float) -> None:
        """RVEL, rad/s (rounded to 1 deg/s, clipped to the absolute limit)."""
        self.send_command(Command.RVEL, _clip_round(math.degrees(omega), math.degrees(self.params.max_rot_velocity)))

    def set_wheel_velocities(self, left: float, right: float) -> None:
        """VEL2: independent wheel speeds, m/s (steps of Vel2Divisor, +-127 steps)."""
        div = self.params.vel2_divisor
        self.send_command(
            Command.VEL2,
            arcos.vel2_argument(_clip_round(left * 1000.0 / div, 127), _clip_round(right * 1000.0 / div, 127)),
        )

    def stop(self) -> None:
        """STOP: decelerate to zero."""
        self.send_command(Command.STOP)

    def estop(self) -> None:
        """ESTOP: stop ignoring deceleration limits."""
        self.send_command(Command.ESTOP)

    def set_accelerations(
        self,
        trans_accel: float | None = None,
        trans_decel: float | None = None,
        rot_accel: float | None = None,
        rot_decel: float | None = None,
    ) -> None:
        """SETA / SETRA: m/s^2 and rad/s^2 (magnitudes; None leaves a value unchanged)."""
        if trans_accel is not None:
            self.send_command(Command.SETA, max(1, _clip_round(abs(trans_accel) * 1000.0, arcos.INT_LIMIT)))
        if trans_decel is not None:
            self.send_command(Command.SETA, -max(1, _clip_round(abs(trans_decel) * 1000.0, arcos.INT_LIMIT)))
        if rot_accel is not None:
            self.send_command(Command.SETRA, max(1, _clip_round(math.degrees(abs(rot_accel)), arcos.INT_LIMIT)))
        if rot_decel is not None:
            self.send_command(Command.SETRA, -max(1, _clip_round(math.degrees(abs(rot_decel)), arcos.INT_LIMIT)))

    def set_max_velocities(self, v_max: float | None = None, omega_max: float | None = None) -> None:
        """SETV / SETRV: m/s and rad/s."""
        if v_max is not None:
            self.send_command(Command.SETV, _clip_round(abs(v_max) * 1000.0, arcos.INT_LIMIT))
        if omega_max is not None:
            self.send_command(Command.SETRV, _clip_round(math.degrees(abs(omega_max)), arcos.INT_LIMIT))

    def reset_odometry(self) -> None:
        """SETO: the server's odometry origin becomes the current pose."""
        self.send_command(Command.SETO)
        with self._cond:
            self._odometry.reset()

    def set_sonar(self, on: bool) -> None:
        """SONAR 1 / 0."""
        self.send_command(Command.SONAR, 1 if on else 0)

    def set_bump_stall(self, mode: int) -> None:
        """BUMPSTALL: 0 off, 1 front, 2 rear, 3 both."""
        if mode not in (0, 1, 2, 3):
            raise ValueError("bump-stall mode must be 0..3")
        self.send_command(Command.BUMPSTALL, mode)

    def request_config(self, timeout: float = 1.0) -> ConfigPacket | None:
        """CONFIG request; returns the CONFIG packet or None if none arrives in ``timeout`` s."""
        with self._cond:
            seq0 = self._config_seq
        self.send_command(Command.CONFIG, 1)
        deadline = self.clock.now() + timeout
        with self._cond:
            while self._config_seq == seq0:
                self.check_link()
                left = deadline - self.clock.now()
                if left <= 0:
                    return None
                self._cond.wait(left)
            return self.config

    def set_baud(self, baud: int, timeout: float = 0.9) -> bool:
        """HOSTBAUD switch: send the code, wait until the robot has switched, change the local speed,
        PULSE, wait for any packet.

        On a serial line the robot's switch shows as its SIPs turning to bytes that frame no packet at
        the old speed; the local speed changes only then (at most ``timeout`` s later), so that the
        HOSTBAUD bytes are never taken in at the new speed by a robot, or an emulator, slow to read
        them (a fixed pause here lost the switch on a loaded machine). A TCP link has no line speed:
        nothing to wait for. Returns False (and restores the old speed) if nothing arrives at the new
        speed within ``timeout`` s.
        """
        if baud not in arcos.BAUD_CODES:
            raise ValueError(f"unsupported baud {baud}; use one of {sorted(arcos.BAUD_CODES)}")
        ser = self._require_port()
        old = ser.baudrate
        self._link_check_paused_until = self.clock.now() + 2.0 * timeout + 0.5
        junk0 = self._framer.stats.skipped_bytes
        self.send_command(Command.HOSTBAUD, arcos.BAUD_CODES[baud])
        if self.port.startswith("socket://"):
            self.clock.sleep(0.01)
        else:
            switched = self.clock.now() + timeout
            with self._cond:
                while self._framer.stats.skipped_bytes == junk0 and self.clock.now() < switched:
                    self._cond.wait(0.01)
        ser.baudrate = baud
        self.clock.sleep(0.03)
        with self._cond:
            seq0 = self._packets
        self.pulse()
        deadline = self.clock.now() + timeout
        with self._cond:
            while self._packets == seq0 and self.clock.now() < deadline:
                self._cond.wait(0.02)
            ok = self._packets > seq0
        if ok:
            self.baudrate = baud
        else:
            ser.baudrate = old
        self._link_check_paused_until = self.clock.now() + 0.5
        return ok

    # -- internals ----------------------------------------------------------------------

    def _require_port(self) -> serial.SerialBase:
        if self._ser is None:
            raise LinkLostError("not connected")
        return self._ser

    def _write(self, packet: bytes) -> None:
        ser = self._require_port()
        with self._write_lock:
            wait = self._last_tx + self.min_command_interval - self.clock.now()
            if wait > 0:
                self.clock.sleep(wait)
            try:
                ser.write(packet)
            except (serial.SerialException, OSError) as exc:
                err = self._lost(f"write to {self.port} failed: {exc}")
                raise err from exc
            self._last_tx = self.clock.now()

    def _send(self, packet: bytes) -> None:
        self.check_link()
        self._write(packet)
        self._commands += 1

    def _lost(self, reason: str) -> LinkLostError:
        with self._cond:
            if self._link_error is None:
                self._link_error = LinkLostError(f"Pioneer link lost: {reason}")
                first = True
            else:
                first = False
            self._cond.notify_all()
            err = self._link_error
        if first and self.on_link_lost is not None:
            self.on_link_lost(err)
        return err

    def _read_payload(self, timeout: float) -> bytes | None:
        ser = self._require_port()
        deadline = self.clock.now() + timeout
        while True:
            try:
                data = ser.read(max(1, ser.in_waiting))
            except (serial.SerialException, OSError) as exc:
                raise HandshakeError(f"read from {self.port} failed: {exc}") from exc
            payloads = self._framer.feed(data, self.clock.now())
            if payloads:
                return payloads[0]
            if self.clock.now() >= deadline:
                return None

    def _drain_input(self) -> bool:
        """Drop what waits on the line (a late reply to an earlier SYNC, SIP remnants); True if it held a
        valid packet, i.e. the robot answers at this baud, however slowly."""
        ser = self._require_port()
        heard = False
        with contextlib.suppress(serial.SerialException, OSError):
            while waiting := ser.in_waiting:
                heard = bool(self._framer.feed(ser.read(waiting), self.clock.now())) or heard
        self._framer.reset()
        return heard

    def _handshake(self) -> RobotIdentity:
        ser = self._require_port()
        bauds = self.baud_candidates
        baud_idx = bauds.index(ser.baudrate) if ser.baudrate in bauds else 0
        silent = 0
        step = 0
        heard = False  # a valid packet at the current baud: stay at it (a slow robot is no wrong baud)
        for _ in range(self.sync_attempts):
            heard = self._drain_input() or heard
            try:
                self._write(arcos.encode_command(step))
            except LinkLostError as exc:
                raise HandshakeError(str(exc)) from exc
            payload = self._read_payload(self.sync_timeout)
            if payload is None:
                silent += 1
                step = 0
                if len(bauds) > 1 and not heard and silent % self.attempts_per_baud == 0:
                    baud_idx = (baud_idx + 1) % len(bauds)
                    ser.baudrate = bauds[baud_idx]
                    self.baudrate = bauds[baud_idx]
                elif silent >= 2:
                    self._write(arcos.encode_command(Command.CLOSE))
                continue
            heard = True
            kind = payload[0]
            if kind in arcos.SIP_TYPES:
                self._write(arcos.encode_command(Command.CLOSE))
                self.clock.sleep(0.05)
                step = 0
                continue
            if kind == step:
                if step == 2:
                    try:
                        return arcos.decode_sync2_reply(payload)
                    except arcos.MalformedPacketError as exc:
                        raise HandshakeError(f"bad SYNC2 reply: {exc}") from exc
                step += 1
                continue
            step = 0
        raise HandshakeError(f"no ARCOS handshake on {self.port} after {self.sync_attempts} SYNC packets")

    def _reader(self) -> None:
        ser = self._ser
        if ser is None:
            return
        while not self._stop.is_set():
            try:
                data = ser.read(max(1, ser.in_waiting))
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                if not self._stop.is_set():
                    self._lost(f"read from {self.port} failed: {exc}")
                return
            now = self.clock.now()
            if data:
                self._last_rx = now
            for payload in self._framer.feed(data, now):
                try:
                    self._dispatch(payload, now)
                except (ValueError, IndexError, UnicodeDecodeError):
                    self._malformed += 1
            if now > self._link_check_paused_until:
                if now - self._last_rx > self.link_timeout:
                    self._lost(f"nothing received for {now - self._last_rx:.3f} s (limit {self.link_timeout} s)")
                    return
                if now - self._last_packet > self.packet_timeout:
                    self._lost(f"no valid packet for {now - self._last_packet:.3f} s (limit {self.packet_timeout} s)")
                    return
            if self.pulse_interval is not None and now - self._last_tx >= self.pulse_interval:
                try:
                    self._write(arcos.encode_command(Command.PULSE))
                    self._pulses += 1
                except LinkLostError:
                    return

    def _dispatch(self, payload: bytes, now: float) -> None:
        kind = payload[0]
        with self._cond:
            self._packets += 1
            self._last_packet = now
            if kind in arcos.SIP_TYPES:
                try:
                    sip = arcos.parse_sip(payload, self.params)
                except arcos.MalformedPacketError:
                    self._malformed += 1
                    return
                self._sips += 1
                x, y = self._odometry.update(sip)
                self._state = PioneerState(
                    stamp=now,
                    seq=self._sips,
                    x=x,
                    y=y,
                    theta=sip.theta,
                    v=sip.velocity,
                    omega=sip.rotational_velocity(self.params),
                    left_velocity=sip.left_velocity,
                    right_velocity=sip.right_velocity,
                    battery=sip.battery,
                    motors_enabled=sip.motors_enabled,
                    stall_left=sip.stall_left,
                    stall_right=sip.stall_right,
                    sip=sip,
                )
            elif kind == arcos.PacketType.CONFIG:
                try:
                    self.config = arcos.parse_config(payload)
                except arcos.MalformedPacketError:
                    self._malformed += 1
                    return
                self._config_seq += 1
            self._cond.notify_all()


def _clip_round(value: float, limit: float) -> int:
    return int(max(-limit, min(limit, round(value))))

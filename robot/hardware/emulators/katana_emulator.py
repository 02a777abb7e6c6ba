"""Katana 300 (6M180) controller emulator speaking the KNI serial-CRC protocol.

Strict request/response: every valid request addressed to ``address`` gets
one complete reply of the tabled length in a single write; requests with a
bad CRC, a wrong address or an unsupported command get no reply (the host
times out and retries). No unsolicited bytes, no watchdog.

Per motor it keeps the encoder counter (the physical angle plus an offset
that ``C m+128`` overwrites: counters start near 0 until calibrated), the
target, the mode (off / freeze / on / crashed), speed, acceleration and crash
limits. Motion comes from a :class:`~robot.hardware.emulators.motion.MotionModel`
working in KNI motor angles; the default stops at the mechanical stoppers
given by the configuration's angle range. Status bytes are Katana-300 style:
24 while powered, 0 when off, 40 after a collision (pushing a stopper by more
than the crash limit while crash limits are on, or :meth:`inject_collision`);
a crashed motor ignores new targets until unblocked with FREEZE (``C m 8``).
Trajectory commands (G, G+128, H), M and I are not implemented.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

from robot.hardware import katana_protocol as kp
from robot.hardware.clock import Clock
from robot.hardware.emulators.base import EmulatorBase
from robot.hardware.emulators.motion import ArmCommand, ArmState, MotionModel, TrapezoidArm
from robot.hardware.katana_protocol import MotorConfig, MotorFlag


class Mode(Enum):
    """Motor mode."""

    OFF = "off"
    FREEZE = "freeze"
    ON = "on"
    CRASHED = "crashed"
    CALIBRATING = "calibrating"


@dataclass
class MotorState:
    """Controller-side state of one motor (counts are encoder counter values)."""

    offset: float = 0.0
    """counter = calibrated counts + offset"""
    target: int = 0
    mode: Mode = Mode.OFF
    speed_pos: int = 25
    speed_neg: int = 25
    accel: int = 1
    crash_limit: int = 800
    crash_limit_linear: int = 800
    params: dict[int, tuple[int, int, int]] | None = None
    gains: tuple[int, int, int] = (15, 2, 100)
    """``S`` 1: kspeed, kpos, kI (firmware units)"""
    pwm_limits: tuple[int, int] = (100, 100)
    """``S`` 2: max positive, max negative PWM"""


_STOPPER_TOL = 1e-6


def _be16(value: float) -> bytes:
    return max(-32768, min(32767, round(value))).to_bytes(2, "big", signed=True)


class KatanaEmulator(EmulatorBase):
    """Emulated Katana 300 arm on a pty (default) or a TCP port.

    Args:
        transport: ``"pty"`` or ``"tcp"``.
        host, port: TCP listen address (port 0 = any free port).
        baud: 57600 (the only documented rate).
        throttle: pace replies at ``baud`` (10 bit times per byte).
        address: controller address (24).
        configs: motor table (default Katana 300 6M180).
        motion: physics (``step(dt, ArmCommand) -> ArmState``); default :class:`TrapezoidArm`.
        initial_angles: KNI motor angles at power-on, rad (default: mid-range).
        calibrated: start with counters equal to the calibrated encoder values.
        physics_dt: s per physics step.
        reply_delay: s between a request and its reply (the real arm takes tens of ms).
        firmware: master firmware (version, revision).
        slave_firmware: (version, subversion, revision) of every motor.
        clock: time of the firmware and the wire (default real time; a SimClock for transport ``"sim"``).
    """

    def __init__(
        self,
        transport: str = "pty",
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        baud: int = 57600,
        throttle: bool = True,
        address: int = kp.DEFAULT_ADDRESS,
        configs: Sequence[MotorConfig] | None = None,
        motion: MotionModel[ArmCommand, ArmState] | None = None,
        initial_angles: Sequence[float] | None = None,
        calibrated: bool = False,
        physics_dt: float = 0.01,
        reply_delay: float = 0.0,
        firmware: tuple[int, int] = (4, 19),
        slave_firmware: tuple[int, int, int] = (2, 1, 0),
        identification: str = "Katana 6M180 (300) emulator",
        clock: Clock | None = None,
    ) -> None:
        super().__init__(transport, host=host, port=port, baud=baud, throttle=throttle, clock=clock)
        self.address = address
        self.configs: tuple[MotorConfig, ...] = tuple(configs) if configs is not None else kp.katana300_6m180()
        limits = [c.angle_limits for c in self.configs]
        self.motion: MotionModel[ArmCommand, ArmState] = motion if motion is not None else TrapezoidArm(limits, initial_angles)
        self.stoppers = tuple(limits)
        self.physics_dt = physics_dt
        self.reply_delay = reply_delay
        self.firmware = firmware
        self.slave_firmware = slave_firmware
        self.identification = identification
        self.framer = kp.RequestFramer()
        self.requests: deque[tuple[float, bytes]] = deque(maxlen=5000)
        self.unsupported = 0
        self.wrong_address = 0
        self.collisions = 0
        self.crash_limits_enabled = False
        self.motors = [
            MotorState(
                speed_pos=c.speed_limit,
                speed_neg=c.speed_limit,
                accel=c.accel_limit,
                crash_limit=c.crash_limit,
                crash_limit_linear=c.crash_limit,
                params={},
                gains=(c.kspeed, c.kpos, c.ki),
                pwm_limits=(c.pwm_pos, c.pwm_neg),
            )
            for c in self.configs
        ]
        pos = self.motion.state.position
        for cfg, m, angle in zip(self.configs, self.motors, pos, strict=True):
            m.offset = 0.0 if calibrated else -cfg.angle_to_encoder_exact(angle)
            m.target = round(self._counter(cfg, m, angle))
        self._pending: deque[tuple[float, bytes]] = deque()
        self._phys_t: float | None = None

    # -- public state ---------------------------------------------------------------

    def angles(self) -> tuple[float, ...]:
        """True KNI motor angles, rad."""
        with self._lock:
            return tuple(self.motion.state.position)

    def counters(self) -> tuple[int, ...]:
        """Encoder counter values the controller would report."""
        with self._lock:
            return tuple(self._counters())

    def modes(self) -> tuple[Mode, ...]:
        """Mode of each motor."""
        with self._lock:
            return tuple(m.mode for m in self.motors)

    def received(self, letter: str | None = None) -> list[bytes]:
        """Command bytes of the requests received (optionally one command letter), oldest first."""
        with self._lock:
            return [c for _, c in self.requests if letter is None or c[0] == ord(letter)]

    def inject_collision(self, motor: int) -> None:
        """Fault: motor (1..6) reports a collision (status 40) until unblocked."""
        with self._lock:
            self.motors[motor - 1].mode = Mode.CRASHED
            self.collisions += 1

    # -- helpers ------------------------------------------------------------------------

    @staticmethod
    def _counter(cfg: MotorConfig, m: MotorState, angle: float) -> float:
        return cfg.angle_to_encoder_exact(angle) + m.offset

    def _counters(self) -> list[int]:
        pos = self.motion.state.position
        return [round(self._counter(c, m, a)) for c, m, a in zip(self.configs, self.motors, pos, strict=True)]

    def _status(self, m: MotorState) -> int:
        if m.mode is Mode.OFF:
            return kp.MotorStatus.OFF
        if m.mode is Mode.CRASHED:
            return kp.MotorStatus.CRASHED
        if m.mode is Mode.CALIBRATING:
            return kp.MotorStatus.MIN_POS_OR_CALIBRATING
        return kp.MotorStatus.ON

    def _velocity_counts(self, k: int) -> int:
        cfg = self.configs[k]
        w = self.motion.state.velocity[k]
        return round(-cfg.direction * cfg.counts_per_rad * w * kp.TIME_UNIT)

    # -- protocol -------------------------------------------------------------------------

    def _on_bytes(self, data: bytes, now: float) -> None:
        for address, cmd in self.framer.feed(data, now):
            self.requests.append((now, cmd))
            if address != self.address:
                self.wrong_address += 1
                continue
            body = self._handle(cmd)
            if body is None:
                self.unsupported += 1
                continue
            reply = kp.frame_reply(body)
            if self.reply_delay > 0:
                self._pending.append((now + self.reply_delay, reply))
            else:
                self._send(reply)

    def _handle(self, cmd: bytes) -> bytes | None:
        letter = cmd[0]
        if letter == ord("Z"):
            return b"z"
        if letter == ord("B"):
            return bytes([ord("b"), *self.firmware])
        if letter == ord("Y"):
            text = self.identification.encode("latin-1")[:83]
            return b"y" + text.ljust(83, b"\x00")
        if letter == ord("X"):
            return self._command_table()
        if letter == ord("C"):
            return self._cmd_c(cmd[1], cmd[2], int.from_bytes(cmd[3:5], "big", signed=True))
        if letter == ord("D"):
            return self._cmd_d(cmd[1])
        if letter == ord("N"):
            return self._cmd_n(cmd[1])
        if letter == ord("V"):
            m = cmd[1] if 1 <= cmd[1] <= len(self.motors) else 0
            v, sv, rev = self.slave_firmware
            return bytes([ord("v"), m, 0, v, sv, rev, 0, 0]) + bytes(5)
        if letter == ord("S"):
            return self._cmd_s(cmd[1], cmd[2], cmd[3], cmd[4], cmd[5])
        if letter == ord("A"):
            self.crash_limits_enabled = cmd[2] != 0
            return bytes([ord("a"), 1])
        if letter == ord("E"):
            return bytes([ord("e"), cmd[1]]) + bytes(16)
        if letter == ord("T"):
            return bytes([ord("t"), 0xFF])
        return None

    def _command_table(self) -> bytes:
        entries = bytearray()
        for code, (req, rep) in list(kp.COMMAND_SIZES.items())[:30]:
            entries += bytes([1, code, 0, req, rep, 0])
        return b"x" + bytes(entries).ljust(180, b"\x00")

    def _cmd_c(self, m: int, flag: int, pos: int) -> bytes:
        set_actual = bool(m & 0x80)
        motor = m & 0x7F
        if motor == 0 and not set_actual:
            if flag == MotorFlag.CALIB:
                self._calibrate_all()
            return bytes([ord("c"), 1, 0])
        if not 1 <= motor <= len(self.motors):
            return bytes([ord("c"), 0, 0])
        k = motor - 1
        st, cfg = self.motors[k], self.configs[k]
        if set_actual:
            angle = self.motion.state.position[k]
            st.offset = pos - cfg.angle_to_encoder_exact(angle)
            st.target = pos
            st.mode = Mode.OFF if flag == MotorFlag.OFF else (Mode.ON if flag == MotorFlag.ON else Mode.FREEZE)
        elif flag == MotorFlag.OFF:
            st.mode = Mode.OFF
        elif flag == MotorFlag.FREEZE:
            st.target = pos
            st.mode = Mode.FREEZE
        elif flag == MotorFlag.ON and st.mode is not Mode.CRASHED:
            st.target = pos
            st.mode = Mode.ON
        return bytes([ord("c"), motor, 0])

    def _calibrate_all(self) -> None:
        """Firmware-driven calibration (Katana 4xx ``C 0 4``): every motor drives to its stopper."""
        for st in self.motors:
            st.mode = Mode.CALIBRATING

    def _cmd_d(self, m: int) -> bytes:
        if not 1 <= m <= len(self.motors):
            return bytes([ord("d"), 0]) + bytes(6)
        k = m - 1
        pos = self._counters()[k]
        vel = max(-32768, min(32767, self._velocity_counts(k)))
        return bytes([ord("d"), m, self._status(self.motors[k])]) + _be16(pos) + _be16(vel) + bytes([0])

    def _cmd_n(self, sub: int) -> bytes:
        if sub == kp.READ_ALL_POSITIONS:
            data = b"".join(_be16(p) for p in self._counters())
        elif sub == kp.READ_ALL_STATUS:
            data = bytes(self._status(m) for m in self.motors)
        else:
            data = b""
        return b"n" + data.ljust(12, b"\x00")

    def _cmd_s(self, m: int, sub: int, p1: int, p2: int, p3: int) -> bytes:
        if not 1 <= m <= len(self.motors):
            return bytes([ord("s"), 0, sub, 0, 0, 0])
        st = self.motors[m - 1]
        if sub >= 240:
            r1, r2, r3 = (st.params or {}).get(sub - 240, (0, 0, 0))
            return bytes([ord("s"), m, sub, r1, r2, r3])
        if st.params is not None:
            st.params[sub] = (p1, p2, p3)
        if sub == kp.SetParam.SPEED_LIMITS:
            st.speed_pos, st.speed_neg = p1, p2
        elif sub == kp.SetParam.ACCEL_LIMIT:
            st.accel = p1
        elif sub == kp.SetParam.GAINS:
            st.gains = (p1, p2, p3)
        elif sub == kp.SetParam.PWM_LIMITS:
            st.pwm_limits = (p1, p2)
        elif sub == kp.SetParam.CRASH_LIMIT:
            st.crash_limit = (p1 << 8) | p2
        elif sub == kp.SetParam.CRASH_LIMIT_LINEAR:
            st.crash_limit_linear = (p1 << 8) | p2
        return bytes([ord("s"), m, sub, p1, p2, p3])

    # -- time-driven behaviour ------------------------------------------------------------------

    def _on_tick(self, now: float) -> None:
        while self._pending and self._pending[0][0] <= now:
            self._send(self._pending.popleft()[1])
        if self._phys_t is None:
            self._phys_t = now
        while now - self._phys_t >= self.physics_dt:
            self._physics(self.physics_dt)
            self._phys_t += self.physics_dt

    def _physics(self, dt: float) -> None:
        state = self.motion.state
        targets, powered, speeds, accels = [], [], [], []
        for k, (cfg, st) in enumerate(zip(self.configs, self.motors, strict=True)):
            angle = state.position[k]
            counter = self._counter(cfg, st, angle)
            if st.mode is Mode.CRASHED:
                targets.append(angle)
            elif st.mode is Mode.CALIBRATING:
                targets.append(cfg.angle_offset)
            else:
                targets.append(cfg.encoder_to_angle(st.target - st.offset))
            powered.append(st.mode is not Mode.OFF)
            limit = st.speed_pos if st.target >= counter else st.speed_neg
            speeds.append(cfg.counts_to_speed(max(limit, 1)))
            accels.append(cfg.counts_to_accel(max(st.accel, 1)))
        gains = tuple((*st.gains, *st.pwm_limits) for st in self.motors)
        new = self.motion.step(dt, ArmCommand(tuple(targets), tuple(powered), tuple(speeds), tuple(accels), gains))
        for k, (cfg, st) in enumerate(zip(self.configs, self.motors, strict=True)):
            if st.mode is Mode.CALIBRATING and abs(new.position[k] - cfg.angle_offset) < _STOPPER_TOL:
                st.offset = 0.0
                st.target = cfg.encoder_position_after
                st.mode = Mode.ON
            if st.mode is not Mode.ON or not self.crash_limits_enabled:
                continue
            lo, hi = self.stoppers[k]
            angle = new.position[k]
            at_stopper = abs(angle - lo) < _STOPPER_TOL or abs(angle - hi) < _STOPPER_TOL
            if at_stopper and abs(st.target - self._counter(cfg, st, angle)) > st.crash_limit:
                st.mode = Mode.CRASHED
                self.collisions += 1

"""Pioneer 3-AT ARCOS server emulator speaking the real wire protocol.

Firmware behaviour emulated: SYNC0/1/2 handshake (restart on out-of-order
SYNC), OPEN/CLOSE, motors disabled at connect until ENABLE 1, VEL/RVEL and
VEL2 setpoints with SETV/SETRV caps and SETA/SETRA ramps, STOP/ESTOP, SETO,
CONFIG, HOSTBAUD, SIP streaming every SIP cycle, the server watchdog (wheels
ramp to zero when no client packet arrives for ``watchdog`` s, setpoints
resume on the next packet), and stall flags. Position-mode commands (MOVE,
HEAD, DHEAD, DCHEAD), sonar readings and the auxiliary packet streams are
accepted and logged but have no effect.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from enum import Enum

from robot.hardware import arcos
from robot.hardware.arcos import ClientCommand, Command
from robot.hardware.clock import Clock
from robot.hardware.emulators.base import EmulatorBase
from robot.hardware.emulators.motion import BaseCommand, BaseState, KinematicBase, MotionModel


class Phase(Enum):
    """Connection state of the emulated server."""

    WAIT_SYNC0 = "wait_sync0"
    GOT_SYNC0 = "got_sync0"
    GOT_SYNC1 = "got_sync1"
    CONNECTED = "connected"
    OPEN = "open"


@dataclass(frozen=True)
class Limits:
    """Motion limits in SI units (m/s, m/s^2, rad/s, rad/s^2)."""

    trans_vel_max: float
    rot_vel_max: float
    trans_accel: float
    trans_decel: float
    rot_accel: float
    rot_decel: float


def _ramp(current: float, target: float, accel: float, decel: float, dt: float) -> float:
    speeding_up = abs(target) > abs(current) and current * target >= 0.0
    rate = (accel if speeding_up else decel) * dt
    if rate <= 0.0:
        return target
    return current + max(-rate, min(rate, target - current))


def _clamp(x: float, limit: float) -> float:
    return max(-limit, min(limit, x))


class PioneerEmulator(EmulatorBase):
    """Emulated Pioneer 3-AT base on a pty (default) or a TCP port.

    Args:
        transport: ``"pty"`` or ``"tcp"``.
        host, port: TCP listen address (port 0 = any free port).
        baud: initial host baud rate (the real robot powers up at 9600).
        throttle: pace output at ``baud`` (10 bit times per byte).
        name, robot_class, subclass: the SYNC2 strings.
        sip_cycle: s between SIPs.
        watchdog: s without client packets before the wheels are stopped.
        motion: physics (``step(dt, BaseCommand) -> BaseState``); default :class:`KinematicBase`.
        physics_dt: s per physics step.
        battery: V reported in the SIP.
        limits: FLASH motion limits (restored on every new connection).
        clock: time of the firmware and the wire (default real time; a SimClock for transport ``"sim"``).
    """

    def __init__(
        self,
        transport: str = "pty",
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        baud: int = 9600,
        throttle: bool = True,
        name: str = "mmlab-p3at",
        robot_class: str = "Pioneer",
        subclass: str = "p3at-sh",
        sip_cycle: float = 0.1,
        watchdog: float = 2.0,
        motion: MotionModel[BaseCommand, BaseState] | None = None,
        physics_dt: float = 0.01,
        battery: float = 12.9,
        limits: Limits | None = None,
        serial_number: str = "EMU-0001",
        clock: Clock | None = None,
    ) -> None:
        super().__init__(transport, host=host, port=port, baud=baud, throttle=throttle, chunk_size=8, clock=clock)
        self.identity = arcos.RobotIdentity(name, robot_class, subclass)
        self.params = arcos.params_for(subclass)
        self.sip_cycle = sip_cycle
        self.watchdog = watchdog
        self.motion: MotionModel[BaseCommand, BaseState] = motion if motion is not None else KinematicBase()
        self.physics_dt = physics_dt
        self.battery = battery
        self.serial_number = serial_number
        self.flash_limits = limits or Limits(
            trans_vel_max=self.params.max_velocity,
            rot_vel_max=self.params.max_rot_velocity,
            trans_accel=arcos.DEFAULT_TRANS_ACCEL,
            trans_decel=arcos.DEFAULT_TRANS_ACCEL,
            rot_accel=arcos.DEFAULT_ROT_ACCEL,
            rot_decel=arcos.DEFAULT_ROT_ACCEL,
        )
        self.framer = arcos.PacketFramer()
        self.commands: deque[tuple[float, ClientCommand]] = deque(maxlen=2000)
        self.malformed_commands = 0
        self.sips_sent = 0
        self.watchdog_trips = 0
        self.stall_left = False
        self.stall_right = False
        self._phase = Phase.WAIT_SYNC0
        self._phys_t: float | None = None
        self._next_sip = 0.0
        self._last_packet = 0.0
        self._tripped = False
        self._baud_change: tuple[float, int] | None = None
        self._origin = BaseState()
        self._reset_session()

    # -- public state ----------------------------------------------------------

    @property
    def phase(self) -> Phase:
        """Connection state."""
        with self._lock:
            return self._phase

    @property
    def motors_enabled(self) -> bool:
        """True after ENABLE 1 in the current session."""
        with self._lock:
            return self._enabled

    @property
    def watchdog_tripped(self) -> bool:
        """True while the watchdog holds the robot stopped."""
        with self._lock:
            return self._tripped

    @property
    def world_state(self) -> BaseState:
        """Motion-model state (world frame, independent of SETO)."""
        with self._lock:
            return self.motion.state

    @property
    def odometry(self) -> BaseState:
        """State in the odometry frame reported in the SIP."""
        with self._lock:
            return self._odometry(self.motion.state)

    @property
    def limits(self) -> Limits:
        """Motion limits in force in the current session."""
        with self._lock:
            return self._limits

    def received(self, number: int | None = None) -> list[ClientCommand]:
        """Commands received so far (optionally only one command number), oldest first."""
        with self._lock:
            return [c for _, c in self.commands if number is None or c.number == number]

    def set_stall(self, left: bool, right: bool) -> None:
        """Fault: stall the left and/or right wheels (they stop, SIP stall bits set)."""
        with self._lock:
            self.stall_left, self.stall_right = left, right

    # -- session ----------------------------------------------------------------

    def _reset_session(self) -> None:
        self._enabled = False
        self._mode_vel2 = False
        self._v_set = self._w_set = 0.0
        self._l_set = self._r_set = 0.0
        self._v_prof = self._w_prof = 0.0
        self._limits = self.flash_limits
        self._sonar = False
        self._tripped = False

    def _odometry(self, s: BaseState) -> BaseState:
        o = self._origin
        dx, dy = s.x - o.x, s.y - o.y
        c, sn = math.cos(o.theta), math.sin(o.theta)
        return BaseState(c * dx + sn * dy, -sn * dx + c * dy, s.theta - o.theta, s.v, s.omega)

    # -- protocol -----------------------------------------------------------------

    def _on_bytes(self, data: bytes, now: float) -> None:
        for payload in self.framer.feed(data, now):
            try:
                cmd = arcos.decode_command(payload)
            except arcos.MalformedPacketError:
                self.malformed_commands += 1
                continue
            self.commands.append((now, cmd))
            self._last_packet = now
            self._tripped = False
            self._handle(cmd, now)

    def _handle(self, cmd: ClientCommand, now: float) -> None:
        n = cmd.number
        phase = self._phase
        if phase is Phase.WAIT_SYNC0:
            if n == arcos.SYNC0:
                self._send(arcos.encode_sync_reply(0))
                self._phase = Phase.GOT_SYNC0
        elif phase is Phase.GOT_SYNC0:
            if n == arcos.SYNC1:
                self._send(arcos.encode_sync_reply(1))
                self._phase = Phase.GOT_SYNC1
            elif n == arcos.SYNC0:
                self._send(arcos.encode_sync_reply(0))
            else:
                self._phase = Phase.WAIT_SYNC0
        elif phase is Phase.GOT_SYNC1:
            if n == arcos.SYNC2:
                self._send(arcos.encode_sync2_reply(self.identity))
                self._reset_session()
                self._phase = Phase.CONNECTED
            elif n == arcos.SYNC0:
                self._send(arcos.encode_sync_reply(0))
                self._phase = Phase.GOT_SYNC0
            else:
                self._phase = Phase.WAIT_SYNC0
        elif phase is Phase.CONNECTED:
            if n == Command.OPEN:
                self._phase = Phase.OPEN
                self._next_sip = now
            elif n == Command.CLOSE:
                self._close()
            elif n == Command.CONFIG:
                self._send(self._config_packet())
        else:
            self._handle_open(cmd, now)

    def _close(self) -> None:
        self._reset_session()
        self._phase = Phase.WAIT_SYNC0

    def _int(self, cmd: ClientCommand) -> int:
        return cmd.arg if isinstance(cmd.arg, int) else 0

    def _handle_open(self, cmd: ClientCommand, now: float) -> None:
        n, arg = cmd.number, self._int(cmd)
        lim = self._limits
        if n == Command.CLOSE:
            self._close()
        elif n == Command.ENABLE:
            self._enabled = arg != 0
            if not self._enabled:
                self._v_set = self._w_set = self._l_set = self._r_set = 0.0
        elif n == Command.CONFIG:
            self._send(self._config_packet())
        elif n == Command.SETO:
            self._origin = self.motion.state
        elif n == Command.SETA and arg:
            a = abs(arg) / 1000.0
            self._limits = replace(lim, trans_accel=a) if arg > 0 else replace(lim, trans_decel=a)
        elif n == Command.SETRA and arg:
            a = math.radians(abs(arg))
            self._limits = replace(lim, rot_accel=a) if arg > 0 else replace(lim, rot_decel=a)
        elif n == Command.SETV:
            self._limits = replace(lim, trans_vel_max=min(abs(arg) / 1000.0, self.flash_limits.trans_vel_max))
        elif n == Command.SETRV:
            self._limits = replace(lim, rot_vel_max=min(math.radians(abs(arg)), self.flash_limits.rot_vel_max))
        elif n == Command.SONAR:
            self._sonar = arg != 0
        elif n == Command.HOSTBAUD:
            bauds = {code: b for b, code in arcos.BAUD_CODES.items()}
            if arg in bauds:
                self._baud_change = (now + 0.01, bauds[arg])
        elif n == Command.STOP:
            self._mode_vel2 = False
            self._v_set = self._w_set = 0.0
        elif n == Command.ESTOP:
            self._mode_vel2 = False
            self._v_set = self._w_set = self._v_prof = self._w_prof = 0.0
        elif not self._enabled:
            return
        elif n == Command.VEL:
            self._mode_vel2 = False
            self._v_set = arg / 1000.0
        elif n in (Command.RVEL, Command.ROTATE):
            self._mode_vel2 = False
            self._w_set = math.radians(arg)
        elif n == Command.VEL2:
            left, right = arcos.split_vel2(arg)
            self._mode_vel2 = True
            self._l_set = left * self.params.vel2_divisor / 1000.0
            self._r_set = right * self.params.vel2_divisor / 1000.0

    def _config_packet(self) -> bytes:
        lim, top = self._limits, self.flash_limits
        mm = lambda v: round(v * 1000.0)  # noqa: E731
        deg = lambda v: round(math.degrees(v))  # noqa: E731
        return arcos.encode_config(
            {
                "robot_type": self.identity.robot_class,
                "subtype": self.identity.subclass,
                "serial_number": self.serial_number,
                "rot_vel_top": deg(top.rot_vel_max),
                "trans_vel_top": mm(top.trans_vel_max),
                "rot_accel_top": deg(max(top.rot_accel, top.rot_decel)),
                "trans_accel_top": mm(max(top.trans_accel, top.trans_decel)),
                "pwm_max": 1000,
                "name": self.identity.name,
                "sip_cycle": round(self.sip_cycle * 1000.0),
                "host_baud": arcos.BAUD_CODES.get(self.baud, 0),
                "front_sonar": 1,
                "rear_sonar": 1,
                "low_battery": 115,
                "watchdog": round(self.watchdog * 1000.0),
                "rot_vel_max": deg(lim.rot_vel_max),
                "trans_vel_max": mm(lim.trans_vel_max),
                "rot_accel": deg(lim.rot_accel),
                "rot_decel": deg(lim.rot_decel),
                "trans_accel": mm(lim.trans_accel),
                "trans_decel": mm(lim.trans_decel),
                "auto_baud": 2,
            }
        )

    # -- time-driven behaviour ---------------------------------------------------------

    def _on_tick(self, now: float) -> None:
        if self._baud_change is not None and now >= self._baud_change[0]:
            self.baud = self._baud_change[1]
            self._baud_change = None
        if self._phase is Phase.OPEN and not self._tripped and now - self._last_packet > self.watchdog:
            self._tripped = True
            self.watchdog_trips += 1
        if self._phys_t is None:
            self._phys_t = now
        while now - self._phys_t >= self.physics_dt:
            self._physics(self.physics_dt)
            self._phys_t += self.physics_dt
        if self._phase is Phase.OPEN and now >= self._next_sip:
            self._send(self._sip())
            self.sips_sent += 1
            self._next_sip = max(self._next_sip + self.sip_cycle, now - self.sip_cycle)

    def _physics(self, dt: float) -> None:
        lim = self._limits
        track = self.params.effective_track
        if not self._enabled or self._tripped or self._phase is not Phase.OPEN:
            v_sp = w_sp = 0.0
        elif self._mode_vel2:
            v_sp = 0.5 * (self._l_set + self._r_set)
            w_sp = (self._r_set - self._l_set) / track
        else:
            v_sp, w_sp = self._v_set, self._w_set
        v_sp = _clamp(v_sp, lim.trans_vel_max)
        w_sp = _clamp(w_sp, lim.rot_vel_max)
        self._v_prof = _ramp(self._v_prof, v_sp, lim.trans_accel, lim.trans_decel, dt)
        self._w_prof = _ramp(self._w_prof, w_sp, lim.rot_accel, lim.rot_decel, dt)
        left = self._v_prof - 0.5 * track * self._w_prof
        right = self._v_prof + 0.5 * track * self._w_prof
        if self.stall_left:
            left = 0.0
        if self.stall_right:
            right = 0.0
        self.motion.step(dt, BaseCommand(0.5 * (left + right), (right - left) / track))

    def _sip(self) -> bytes:
        s = self._odometry(self.motion.state)
        track = self.params.effective_track
        left = 0.0 if self.stall_left else s.v - 0.5 * track * s.omega
        right = 0.0 if self.stall_right else s.v + 0.5 * track * s.omega
        flags = (0x0001 if self._enabled else 0) | (0x0002 if self._sonar else 0)
        sip = arcos.Sip(
            x=s.x,
            y=s.y,
            theta=s.theta,
            left_velocity=left,
            right_velocity=right,
            battery=self.battery,
            stall_left=self.stall_left,
            stall_right=self.stall_right,
            flags=flags,
            digital_in=0xFF,
            battery_precise=self.battery,
            charge_state=0,
            rot_velocity=s.omega,
            fault_flags=0,
        )
        return arcos.encode_sip(sip, self.params)

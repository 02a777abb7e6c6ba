"""The lab's robots behind a server: drivers connected once, one holder and one run at a time."""

from __future__ import annotations

import contextlib
from typing import Any

from robot.hardware.connect import open_drivers
from robot.hardware.errors import HardwareError
from robot.hardware.katana import KatanaDriver
from robot.hardware.pioneer import PioneerDriver
from robot.hardware.safety import HardwareLock, SafetyLimits
from sim.plants.robot_loop import LoopConfig, RobotLoop
from sim.scenario import Scenario


class LabRobots:
    """The lab's robots behind a server: connected once, one holder and one run at a time.

    Args:
        spec: ``"emulated"`` (both emulators in a child process over pty) or ``"ARM_PORT,BASE_PORT"``.
        base_baud, switch_baud: the Pioneer's power-on baud and the one to switch to (None: stay).
        config, limits: loop settings and safety limits of every run.
        driver_timeouts: :func:`open_drivers` timeouts (``reply_timeout``, ``arm_link_timeout``,
            ``base_link_timeout``, ``base_sync_timeout``, s) instead of the defaults.
    """

    def __init__(self, spec: str, *, base_baud: int = 9600, switch_baud: int | None = 38400,
                 config: LoopConfig | None = None, limits: SafetyLimits | None = None,
                 driver_timeouts: dict[str, float] | None = None) -> None:
        self.spec = spec
        self.base_baud, self.switch_baud = base_baud, switch_baud
        self.config = config or LoopConfig()
        self.limits = limits or SafetyLimits()
        self.driver_timeouts = dict(driver_timeouts or {})
        self.lock = HardwareLock()
        self.emulators: Any = None
        self.arm: KatanaDriver | None = None
        self.base: PioneerDriver | None = None
        self.backend: RobotLoop | None = None

    def start(self) -> None:
        """Start the emulators (if emulated) and connect both drivers."""
        if self.spec == "emulated":
            from robot.hardware.motion_sim import EmulatorProcess

            self.emulators = EmulatorProcess(base_baud=self.base_baud)
            ports = [self.emulators.arm_url, self.emulators.base_url]
        else:
            ports = self.spec.split(",")
            if len(ports) != 2 or not all(ports):
                raise ValueError("hardware: 'emulated' or ARM_PORT,BASE_PORT")
        self.arm, self.base = open_drivers(ports[0], ports[1], base_baud=self.base_baud, switch_baud=self.switch_baud,
                                           **self.driver_timeouts)

    def run(self, holder: str, scenario: Scenario) -> None:
        """Start ``scenario`` on the robots (``holder`` must hold the lock)."""
        self.lock.check(holder)
        if self.backend is not None and self.backend.running:
            raise RuntimeError("a run is in progress; stop it first")
        if self.backend is None:
            self.backend = RobotLoop(scenario, arm=self.arm, base=self.base, lock=self.lock, holder=holder,
                                           config=self.config, limits=self.limits)
            self.backend.connect()
        else:
            self.backend.holder = holder
            self.backend.load(scenario)
        self.backend.start()

    def recover(self) -> list[str]:
        """After a fault or an e-stop: reconnect the robots whose link was lost, switch the arm's
        motors on where they stand and enable the base. Returns the robots reconnected."""
        if self.backend is not None and self.backend.running:
            raise RuntimeError("a run is in progress; stop it first")
        again: list[str] = []
        if self.arm is not None and self.arm.link_error is not None:
            self.arm.connect()
            again.append("Katana")
        if self.base is not None and not self.base.connected:
            self.base.close()
            self.base.connect()
            if self.switch_baud and self.base.baudrate != self.switch_baud and not self.base.set_baud(self.switch_baud):
                raise HardwareError(f"the Pioneer did not answer at {self.switch_baud} baud")
            again.append("Pioneer")
        if self.backend is not None:
            self.backend.connect()
        return again

    def stop(self, holder: str) -> None:
        """End the current run (holder only)."""
        self.lock.check(holder)
        if self.backend is not None:
            self.backend.stop()

    def estop(self) -> None:
        """Emergency stop: anyone may."""
        if self.backend is not None:
            self.backend.estop()
        else:
            if self.base is not None:
                with contextlib.suppress(HardwareError):
                    self.base.estop()
            if self.arm is not None:
                with contextlib.suppress(HardwareError):
                    self.arm.motors_on([jm.motor for jm in self.arm.joint_map])

    def status(self) -> dict[str, Any]:
        """Holder, run status, fault, loop figures and the last metrics."""
        b = self.backend
        out: dict[str, Any] = {"hardware": self.spec, "holder": self.lock.holder, "status": "idle", "fault": None,
                               "t": 0.0, "loop": None, "metrics": None}
        if b is not None:
            out.update(status=b.status, t=b.t, loop=b.loop_stats(),
                       fault=None if b.fault is None else {"kind": b.fault.kind, "message": b.fault.message, "t": b.fault.t})
            if not b.running and b.samples:
                out["metrics"] = b.trace().metrics()["axes"]
        return out

    def close(self) -> None:
        """Stop, close the drivers, end the emulators."""
        if self.backend is not None:
            self.backend.close()
        for d in (self.arm, self.base):
            if d is not None:
                with contextlib.suppress(Exception):
                    d.close()
        if self.emulators is not None:
            self.emulators.stop()

"""Protocol-faithful emulators of the Pioneer 3-AT and the Katana 300 for tests and dry runs.

Each emulator runs in background threads behind a pseudo-terminal (the driver
opens :attr:`url`, the slave device path) or a TCP listener (``socket://127.0.0.1:PORT``)::

    with PioneerEmulator("tcp", throttle=False) as emu:
        driver = PioneerDriver(emu.url)

Motion is pluggable through :class:`MotionModel` (see :mod:`.motion`).
"""

from robot.hardware.emulators.katana_emulator import KatanaEmulator
from robot.hardware.emulators.motion import (
    ArmCommand,
    ArmState,
    BaseCommand,
    BaseState,
    KinematicBase,
    MotionModel,
    TrapezoidArm,
)
from robot.hardware.emulators.pioneer_emulator import Limits, PioneerEmulator

__all__ = [
    "ArmCommand",
    "ArmState",
    "BaseCommand",
    "BaseState",
    "KatanaEmulator",
    "KinematicBase",
    "Limits",
    "MotionModel",
    "PioneerEmulator",
    "TrapezoidArm",
]

"""Both drivers opened and connected with timeouts a fixed-rate control loop can live with."""

from __future__ import annotations

import contextlib

from robot.hardware.errors import HardwareError
from robot.hardware.katana import KatanaDriver
from robot.hardware.pioneer import PioneerDriver


def open_drivers(arm_port: str | None, base_port: str | None, *, base_baud: int = 9600,
                 switch_baud: int | None = None, reply_timeout: float = 0.06, arm_link_timeout: float = 0.16,
                 base_link_timeout: float = 0.18, base_sync_timeout: float = 0.5,
                 ) -> tuple[KatanaDriver | None, PioneerDriver | None]:
    """Drivers with loop-friendly timeouts (connected).

    Katana: ``reply_timeout`` per reply (60 ms), link lost after ``arm_link_timeout`` of
    silence (160 ms: one retry fits); Pioneer at ``base_baud`` (power-on 9600), optionally
    switched to ``switch_baud`` (e.g. 38400; a robot left at that speed by an earlier
    session is found there too), link lost after ``base_link_timeout`` without a byte
    (180 ms; SIPs come every 100 ms), each handshake reply awaited ``base_sync_timeout`` (500 ms). Times in s.
    """
    arm = base = None
    try:
        if arm_port:
            arm = KatanaDriver(arm_port, reply_timeout=reply_timeout, link_timeout=arm_link_timeout)
            arm.connect()
        if base_port:
            bauds = (base_baud, switch_baud) if switch_baud and switch_baud != base_baud else (base_baud,)
            base = PioneerDriver(base_port, base_baud, baud_candidates=bauds, attempts_per_baud=2,
                                 link_timeout=base_link_timeout, sync_timeout=base_sync_timeout)
            base.connect()
            if switch_baud and switch_baud != base_baud and not base.set_baud(switch_baud):
                raise HardwareError(f"the Pioneer did not answer at {switch_baud} baud")
    except BaseException:
        for d in (arm, base):
            if d is not None:
                with contextlib.suppress(Exception):
                    d.close()
        raise
    return arm, base

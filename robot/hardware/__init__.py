"""Wire-level drivers of the real robots: Pioneer 3-AT (ARCOS) and Katana 6M180 (KNI serial protocol).

Protocol modules (:mod:`.arcos`, :mod:`.katana_protocol`) are pure functions;
:class:`PioneerDriver` and :class:`KatanaDriver` talk to a device path or a
``socket://host:port`` URL through pyserial. :mod:`.emulators` holds robots
that speak the same protocols for tests.
"""

from robot.hardware.errors import (
    CollisionError,
    HandshakeError,
    HardwareError,
    JointLimitError,
    LinkLostError,
    ProtocolError,
)
from robot.hardware.katana import JOINT_MAP, JointMapping, KatanaDriver
from robot.hardware.pioneer import PioneerDriver, PioneerState

__all__ = [
    "JOINT_MAP",
    "CollisionError",
    "HandshakeError",
    "HardwareError",
    "JointLimitError",
    "JointMapping",
    "KatanaDriver",
    "LinkLostError",
    "PioneerDriver",
    "PioneerState",
    "ProtocolError",
]

"""Exceptions shared by the robot drivers."""

from __future__ import annotations


class HardwareError(RuntimeError):
    """Base class of every error raised by the robot drivers."""


class LinkLostError(HardwareError):
    """The serial/TCP link to a robot is gone (silence, EOF or an I/O error)."""


class ProtocolError(HardwareError):
    """The robot answered, but not with what the protocol prescribes."""


class HandshakeError(HardwareError):
    """The connection handshake did not complete."""


class JointLimitError(HardwareError, ValueError):
    """A joint target lies outside the motor's encoder range."""


class CollisionError(HardwareError):
    """A Katana motor reports a collision (status 40) and must be unblocked."""

"""Angle helpers shared by the drivers, the emulators and the loop on the robots (rad)."""

from __future__ import annotations

import math


def wrap_angle(a: float) -> float:
    """Angle in [-pi, pi), rad."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi

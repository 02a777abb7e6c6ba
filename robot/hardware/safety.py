"""Safety of the hardware loop: limits, the hardware lock, fault records.

* :class:`SafetyLimits`: joint ranges (the Katana configuration's encoder
  ranges, in project angles, less a margin), joint speed limits and the
  base's speed limits. Commands are clipped to them; a *measured* joint
  beyond its range (plus the margin) stops the loop.
* :class:`HardwareLock`: only one holder drives the robots at a time; a
  holder is an opaque id (a session id, ``"lab-protocol"``...). Taking the
  hardware from another holder needs ``instructor=True`` (the REST layer sets
  it after checking the instructor token).
* :class:`Fault`: why and when the loop stopped.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from robot.hardware.errors import HardwareError
from robot.params import load_params


def params_joint_limits() -> tuple[tuple[float, float], ...]:
    """(min, max) per arm joint th1..th3 from the params file (``arm.joint_limits``), rad."""
    return tuple((float(lo), float(hi)) for lo, hi in load_params().arm.joint_limits)


class HardwareBusyError(HardwareError):
    """Someone else holds the hardware."""


@dataclass(frozen=True)
class SafetyLimits:
    """Limits the backend enforces (SI units, project angles).

    Attributes:
        joint_range: (min, max) per arm joint th1..th3, rad.
        joint_margin: command targets stay this far inside ``joint_range``, rad.
        joint_speed: largest commanded joint rate, rad/s.
        base_speed: largest commanded |v|, m/s.
        base_turn_rate: largest commanded |omega|, rad/s.
        late_periods: the watchdog stops the robots when the loop is this many periods late.
    """

    joint_range: tuple[tuple[float, float], ...] = field(default_factory=params_joint_limits)
    joint_margin: float = math.radians(2.0)
    joint_speed: tuple[float, ...] = (1.0, 0.8, 1.0)
    base_speed: float = 0.7
    base_turn_rate: float = math.radians(100.0)
    late_periods: int = 5

    def clip_joint_targets(self, q: np.ndarray) -> np.ndarray:
        """Targets inside the ranges less the margin."""
        lo = np.array([r[0] for r in self.joint_range]) + self.joint_margin
        hi = np.array([r[1] for r in self.joint_range]) - self.joint_margin
        return np.clip(q, lo, hi)

    def clip_joint_rates(self, v: np.ndarray) -> np.ndarray:
        """Joint rates within the speed limits."""
        lim = np.asarray(self.joint_speed, dtype=float)
        return np.clip(v, -lim, lim)

    def clip_base(self, v: float, omega: float) -> tuple[float, float]:
        """Base velocity command within the speed limits."""
        return (max(-self.base_speed, min(self.base_speed, v)),
                max(-self.base_turn_rate, min(self.base_turn_rate, omega)))

    def joint_violation(self, q: Sequence[float]) -> str | None:
        """A message if a measured joint lies beyond its range plus the margin, else None."""
        names = ("waist", "shoulder", "elbow")
        for name, (lo, hi), a in zip(names, self.joint_range, q, strict=False):
            if a < lo - self.joint_margin or a > hi + self.joint_margin:
                return (f"{name} at {math.degrees(a):.1f} deg, outside its range "
                        f"{math.degrees(lo):.1f}..{math.degrees(hi):.1f} deg")
        return None


@dataclass(frozen=True)
class Fault:
    """Why the loop stopped on its own."""

    kind: str
    """"link_lost", "watchdog", "joint_limit", "estop", "law" (a custom law's non-finite torque) or "error" """
    message: str
    t: float
    """run time of the last sample, s"""
    stamp: float = field(default_factory=time.time)
    """wall clock, s since the epoch"""
    at: float | None = None
    """the backend's clock when the fault was handled, s (compare with the drivers' and emulators' times)"""


class HardwareLock:
    """Who drives the robots. Thread-safe; ids are compared as strings."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._holder: str | None = None
        self.since: float | None = None

    @property
    def holder(self) -> str | None:
        """Current holder id, or None."""
        with self._lock:
            return self._holder

    def claim(self, holder: str, *, instructor: bool = False) -> None:
        """Take the hardware; raises HardwareBusyError if another holds it (unless ``instructor``)."""
        with self._lock:
            if self._holder not in (None, holder) and not instructor:
                raise HardwareBusyError(
                    f"the hardware is held by {self._holder!r}; taking it over needs the instructor token")
            if self._holder != holder:
                self._holder, self.since = holder, time.time()

    def release(self, holder: str) -> bool:
        """Give the hardware back; False if ``holder`` did not hold it."""
        with self._lock:
            if self._holder != holder:
                return False
            self._holder, self.since = None, None
            return True

    def check(self, holder: str) -> None:
        """Raise HardwareBusyError unless ``holder`` holds the hardware."""
        with self._lock:
            if self._holder != holder:
                raise HardwareBusyError(f"{holder!r} does not hold the hardware (holder: {self._holder!r})")

"""Which compiled entry points are ready, so that a run waits for the warm-up compiling its entry point
instead of compiling the same one a second time beside it.

:mod:`sim.warmup` calls :func:`begin` with the entry points it is about to compile (in worker processes) and
:func:`mark_ready` as each is loaded here; the simulation calls :func:`wait_until_ready` before it enters the
kernel. With no warm-up under way (a script, a test) it returns at once.
"""

from __future__ import annotations

import threading

DISCRETE = "discrete"
CONTINUOUS_RADAU = "continuous radau"
CONTINUOUS_ROS2 = "continuous ros2"
DISCRETE_CUSTOM_LAW = "discrete custom law"
AXIS_BATCH_DISCRETE = "axis batch discrete"
AXIS_BATCH_CONTINUOUS = "axis batch continuous"
CONTROL_FROM_PYTHON = "control law from Python"

_lock = threading.Lock()
_pending: dict[str, threading.Event] = {}


def begin(names: list[str]) -> None:
    """A warm-up will compile ``names``: runs that need one of them wait for it."""
    with _lock:
        for name in names:
            _pending.setdefault(name, threading.Event())


def mark_ready(name: str) -> None:
    """``name`` is compiled (or the warm-up gave up on it): runs waiting for it go on."""
    with _lock:
        event = _pending.pop(name, None)
    if event is not None:
        event.set()


def wait_until_ready(name: str, timeout: float | None = None) -> bool:
    """Block until the warm-up has ``name`` ready (at once when none is compiling it); False on time-out (s)."""
    with _lock:
        event = _pending.get(name)
    return True if event is None else event.wait(timeout)


def pending() -> list[str]:
    """The entry points a warm-up is still compiling."""
    with _lock:
        return list(_pending)

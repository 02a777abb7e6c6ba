"""Fixtures: emulators over a pty or TCP, stopped (and checked for leftover threads) after each test."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from robot.hardware.emulators import KatanaEmulator, PioneerEmulator
from tests.support.ci import in_ci

THREAD_PREFIXES = ("PioneerEmulator", "KatanaEmulator", "pioneer-reader")


def pytest_configure(config: pytest.Config) -> None:
    """With pytest-xdist workers (``make test``: ``-n 2``): compile the kernel here, in the controller, before
    the workers start, so that each worker's :func:`compiled_kernel` loads it from numba's disk cache
    (about 2 s) instead of every worker compiling it at once on a cold cache (minutes each)."""
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    if os.environ.get("MMLAB_SKIP_WARMUP") == "1" or config.option.collectonly:
        return
    from sim.warmup import compile_kernel

    compile_kernel()


@pytest.fixture(scope="session", autouse=True)
def compiled_kernel() -> dict[str, float]:
    """Every simulation entry point compiled once before the first test, as ``mmlab serve`` does before
    its first request: a test of an answer's status or a page's text must not wait on numba's first
    compile (about a minute per entry point on a cold cache; a request that did so timed out).
    ``MMLAB_SKIP_WARMUP=1`` skips it (the mutation check, whose planted kernel bugs each recompile)."""
    if os.environ.get("MMLAB_SKIP_WARMUP") == "1":
        return {}
    from sim.warmup import compile_kernel

    return compile_kernel()


@pytest.fixture(params=["pty", "tcp"])
def transport(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture
def closers() -> Iterator[list[Callable[[], None]]]:
    """Things to close at teardown (drivers, raw ports), run before the emulators stop."""
    items: list[Callable[[], None]] = []
    yield items
    for close in reversed(items):
        close()


def _emulators(cls: type, closers: list[Callable[[], None]]) -> Iterator[Callable[..., Any]]:
    """A factory of started emulators of ``cls``; at teardown: close the clients, stop the
    emulators, and check that they stopped cleanly and left no threads behind."""
    made: list[Any] = []

    def make(transport: str = "pty", **kwargs: Any) -> Any:
        kwargs.setdefault("throttle", False)
        emu = cls(transport, **kwargs).start()
        made.append(emu)
        return emu

    yield make
    for close in reversed(closers):
        close()
    closers.clear()
    for emu in made:
        emu.stop()
        assert not emu.running
        assert emu.error is None
    _assert_no_threads()


@pytest.fixture
def pioneer_emulator(closers: list[Callable[[], None]]) -> Iterator[Callable[..., PioneerEmulator]]:
    yield from _emulators(PioneerEmulator, closers)


@pytest.fixture
def katana_emulator(closers: list[Callable[[], None]]) -> Iterator[Callable[..., KatanaEmulator]]:
    yield from _emulators(KatanaEmulator, closers)


def _assert_no_threads() -> None:
    left = [t.name for t in threading.enumerate() if t.name.startswith(THREAD_PREFIXES)]
    assert not left, f"threads still running after stop(): {left}"


# ----- CI: an optional tool missing is a broken CI image, not a skip ----------------------------------------
CI_ALLOWED_SKIPS = ("cannot mount a tmpfs here",)
"""Skip reasons allowed in CI: a privilege of the machine (mounting a tmpfs needs root), not a tool .ci/run installs."""


def _skip_reason(report: pytest.CollectReport | pytest.TestReport) -> str:
    longrepr = report.longrepr
    text = str(longrepr[2]) if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)
    return text.removeprefix("Skipped: ")


def _fail_skip_in_ci(report: pytest.CollectReport | pytest.TestReport) -> None:
    """In CI, turn a skip (a missing optional tool: Chromium, playwright, mujoco, drake, sympy, dask,
    check_urdf...) into a failure that says so; outside CI the skip stands."""
    if not (report.skipped and in_ci()) or hasattr(report, "wasxfail"):
        return
    reason = _skip_reason(report)
    if any(allowed in reason for allowed in CI_ALLOWED_SKIPS):
        return
    report.outcome = "failed"
    report.longrepr = (f"skipped in CI (CI={os.environ.get('CI')}): {reason}\n"
                       ".ci/run installs every optional tool the suite uses; a missing one is a broken CI image")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    outcome = yield
    _fail_skip_in_ci(outcome.get_result())  # type: ignore[attr-defined]


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> Iterator[None]:
    outcome = yield
    _fail_skip_in_ci(outcome.get_result())  # type: ignore[attr-defined]


@pytest.fixture
def sim_robots() -> Iterator[Any]:
    """Both emulators on ``sim://`` links, moved by the project's dynamics, in a fresh SimClock's time
    (the test thread takes part: the clock waits for it whenever it is not waiting itself)."""
    from robot.hardware.clock import SimClock
    from robot.hardware.motion_sim import EmulatedRobots

    clock = SimClock(limit=600.0, stall_timeout=60.0)
    robots = EmulatedRobots(arm=(0.0, 1.0, -1.5), transport="sim", clock=clock).start()
    yield robots
    robots.stop()
    assert robots.arm.error is None and robots.base.error is None
    clock.detach()

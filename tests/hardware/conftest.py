"""Fixtures: emulators over a pty or TCP, stopped (and checked for leftover threads) after each test."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from robot.hardware.emulators import KatanaEmulator, PioneerEmulator

THREAD_PREFIXES = ("PioneerEmulator", "KatanaEmulator", "pioneer-reader")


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


@pytest.fixture
def pioneer_emulator(closers: list[Callable[[], None]]) -> Iterator[Callable[..., PioneerEmulator]]:
    made: list[PioneerEmulator] = []

    def make(transport: str = "pty", **kwargs: Any) -> PioneerEmulator:
        kwargs.setdefault("throttle", False)
        emu = PioneerEmulator(transport, **kwargs).start()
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
def katana_emulator(closers: list[Callable[[], None]]) -> Iterator[Callable[..., KatanaEmulator]]:
    made: list[KatanaEmulator] = []

    def make(transport: str = "pty", **kwargs: Any) -> KatanaEmulator:
        kwargs.setdefault("throttle", False)
        emu = KatanaEmulator(transport, **kwargs).start()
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


def _assert_no_threads() -> None:
    left = [t.name for t in threading.enumerate() if t.name.startswith(THREAD_PREFIXES)]
    assert not left, f"threads still running after stop(): {left}"

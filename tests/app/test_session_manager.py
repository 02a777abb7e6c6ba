"""The session manager builds a session outside its lock and still never exceeds its limit.

``get`` runs on the API's event loop for every request, so a slow build (the
first of a model takes ~0.4 s) must not hold the lock it takes.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

import app.lab.session as session_module
from app.lab.protocol import SessionLimitError
from app.lab.session_manager import SessionManager
from app.lab.store import RunStore


def test_lookups_do_not_wait_for_a_session_being_built(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    manager = SessionManager(RunStore(tmp_path / "runs.db"), max_sessions=3)
    first = manager.create()
    real_init = session_module.LiveSession.__init__
    building, release = threading.Event(), threading.Event()

    def slow_init(self: object, *args: object, **kwargs: object) -> None:
        building.set()
        release.wait(30.0)  # the build goes on until the lookup has answered
        real_init(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(session_module.LiveSession, "__init__", slow_init)
    maker = threading.Thread(target=manager.create)
    maker.start()
    assert building.wait(10.0)
    found: list[object] = []
    lookup = threading.Thread(target=lambda: found.append(manager.get(first.id)))
    lookup.start()
    lookup.join(20.0)  # a lookup waiting for the build's lock would wait until release, never set before
    answered_during_build = not lookup.is_alive() and maker.is_alive()
    release.set()
    maker.join(10.0)
    lookup.join(10.0)
    assert answered_during_build, "get waited for a session being built"
    assert found == [first]
    assert len(manager.list()) == 2


def test_concurrent_creations_respect_the_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    manager = SessionManager(RunStore(tmp_path / "runs.db"), max_sessions=3)
    manager.create()  # the model is built once, before the race
    real_init = session_module.LiveSession.__init__

    def slow_init(self: object, *args: object, **kwargs: object) -> None:
        time.sleep(0.2)  # every builder is in flight at once
        real_init(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(session_module.LiveSession, "__init__", slow_init)
    outcomes: list[str] = []

    def make() -> None:
        try:
            manager.create()
            outcomes.append("created")
        except SessionLimitError:
            outcomes.append("full")

    threads = [threading.Thread(target=make) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(5.0)
    assert sorted(outcomes) == ["created"] * 2 + ["full"] * 4
    assert len(manager.list()) == 3

"""A run that finishes while the store is locked does not hold up the other sessions.

The manager ticks every session from one thread; saving a finished run goes
to the run writer's thread. With SQLite's write lock held by another
connection, the save waits for the store's busy timeout (here 1 s) and then
fails with a message; meanwhile a second session keeps simulating in real
time, and once the lock is gone the next run is saved again.
"""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path

import pytest

from app.lab.session_manager import SessionManager
from app.lab.store import RunStore
from sim.scenario import Scenario
from tests.app.support.polling import wait_for

ARM = {
    "name": "arm", "model": "arm",
    "controller": {"kind": "pd", "gains": {"shoulder": {"kp": 100.0, "kd": 5.0}, "elbow": {"kp": 50.0, "kd": 2.0}}},
    "reference": {"shoulder": {"kind": "step", "target": 0.5}},
    "timing": {"duration": 0.3, "rate_hz": 1000.0},
}


def _other_session_while_the_store_is_locked(tmp_path: Path) -> tuple[float, float]:
    """A short run saved against a locked store beside a long one: (sim s the long one advanced, wall s)."""
    store = RunStore(tmp_path / "runs.db", busy_timeout=1.0)
    manager = SessionManager(store)
    manager.start()
    try:
        short = manager.create(Scenario.model_validate(ARM))
        long = manager.create(Scenario.model_validate({**ARM, "name": "long", "timing": {"duration": 60.0}}))
        long.run()
        lock = sqlite3.connect(tmp_path / "runs.db", isolation_level=None)
        lock.execute("BEGIN EXCLUSIVE")
        try:
            short.run()
            assert wait_for(lambda: short.status == "finished")
            t0, wall0 = long.sim.t, time.perf_counter()
            time.sleep(1.5)  # the save of `short` waits 1 s for the lock, then gives up
            advanced, wall = long.sim.t - t0, time.perf_counter() - wall0
        finally:
            lock.execute("ROLLBACK")
            lock.close()
        assert wait_for(lambda: "not saved" in short.message), short.message
        assert "locked" in short.message
        short.reset()
        short.run()
        assert wait_for(lambda: len(short.results) == 2 and short.results[-1]["run_id"] is not None)
        assert store.get(short.results[-1]["run_id"]) is not None
    finally:
        manager.stop()
        store.close()
    return advanced, wall


def test_locked_store_does_not_stall_the_other_sessions(tmp_path: Path) -> None:
    advanced, wall = _other_session_while_the_store_is_locked(tmp_path)
    assert advanced > 0.0, f"the other session stood still for {wall:.2f} s while a save waited"


@pytest.mark.realtime  # a pace in wall-clock time: a loaded machine slows every session
def test_locked_store_leaves_the_other_sessions_at_real_time_pace(tmp_path: Path) -> None:
    advanced, wall = _other_session_while_the_store_is_locked(tmp_path)
    assert advanced > 0.6 * wall, f"the other session advanced {advanced:.2f} s in {wall:.2f} s"

"""A run store locked by another connection or full: a clear error everywhere, and no finished run lost.

"Locked" is a real exclusive transaction held by the test on its own connection; "full" is SQLite's own
``database or disk is full`` from the store's size limit (``PRAGMA max_page_count``), the error a full disk gives.
"""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.lab.jobs import run_headless
from app.lab.store import RunStore
from app.server import create_app
from app.settings import Settings
from experiments.store_errors import StoreError
from experiments.sweep_store import SweepStore
from sim.scenario import Scenario
from tests.app.support.scenarios import SHORT_ARM

TOKEN = "store-faults-instructor-token"
INSTRUCTOR = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def trace() -> Any:
    return run_headless(Scenario.model_validate(SHORT_ARM))


@contextmanager
def exclusive_lock(db: Path) -> Iterator[sqlite3.Connection]:
    """Hold SQLite's write lock on ``db`` from another connection until the block ends."""
    conn = sqlite3.connect(db, isolation_level=None)
    conn.execute("BEGIN EXCLUSIVE")
    try:
        yield conn
    finally:
        conn.execute("ROLLBACK")
        conn.close()


def assert_intact(db: Path, expected: dict[str, float]) -> None:
    """Reopen ``db`` without limits: exactly the ``expected`` runs (id -> final shoulder position), traces readable."""
    store = RunStore(db)
    try:
        assert store.count() == len(expected)
        assert {r.id for r in store.list()} == set(expected)
        for run_id, final in expected.items():
            stored = store.trace(run_id)
            assert stored is not None and stored.t.size == 1001 and stored.position[-1, 1] == final
    finally:
        store.close()


# ----- the store itself ----------------------------------------------------------------------------------
def test_locked_store_times_out_with_a_clear_error_and_loses_nothing(tmp_path: Path, trace: Any) -> None:
    db = tmp_path / "runs.db"
    store = RunStore(db, busy_timeout=0.3)
    kept = {store.add(trace): float(trace.position[-1, 1]) for _ in range(2)}
    with exclusive_lock(db):
        with pytest.raises(StoreError) as err:
            store.add(trace)
        assert err.value.kind == "locked"
        assert str(err.value).startswith(f"could not save the run: {db} is locked by another connection (waited 0.3 s)")
        assert {r.id for r in store.list()} == set(kept)  # WAL: reading goes on while another connection writes
    kept[store.add(trace)] = float(trace.position[-1, 1])  # the lock gone, saving works again
    store.close()
    assert_intact(db, kept)


def test_a_save_waits_for_a_lock_released_within_its_busy_timeout(tmp_path: Path, trace: Any) -> None:
    """The busy timeout is a wait, not a refusal at once: a lock released while the save waits lets it through
    (the test above is the other side: a lock held past the timeout refuses the save)."""
    db = tmp_path / "runs.db"
    store = RunStore(db, busy_timeout=60.0)
    kept = {store.add(trace): float(trace.position[-1, 1])}
    lock = sqlite3.connect(db, isolation_level=None, check_same_thread=False)
    lock.execute("BEGIN EXCLUSIVE")
    releaser = threading.Timer(0.3, lambda: (lock.execute("ROLLBACK"), lock.close()))
    releaser.start()
    try:
        kept[store.add(trace)] = float(trace.position[-1, 1])  # blocks until the release, then saves
    finally:
        releaser.join(60.0)
        store.close()
    assert_intact(db, kept)


def test_full_store_refuses_the_run_with_a_clear_error_and_loses_nothing(tmp_path: Path, trace: Any) -> None:
    db = tmp_path / "runs.db"
    store = RunStore(db, max_bytes=400_000)  # about four 1 s runs
    kept: dict[str, float] = {}
    with pytest.raises(StoreError) as err:
        for _ in range(20):
            kept[store.add(trace)] = float(trace.position[-1, 1])
    assert err.value.kind == "full" and 1 <= len(kept) < 20
    assert "is full (database or disk is full)" in str(err.value) and str(db) in str(err.value)
    assert store.count() == len(kept)  # the failed insert left nothing half-written
    store.close()
    assert_intact(db, kept)


def test_sweep_store_locked_or_full_raises_store_error_and_keeps_its_points(tmp_path: Path) -> None:
    db = tmp_path / "sweeps.db"
    rng = np.random.default_rng(0)

    def chunk(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rows = np.column_stack((rng.random((n, 4)), np.zeros(n)))
        return rng.random(n) * 1e4, rng.random(n) * 1e3, rows

    with SweepStore(db, busy_timeout=0.2) as store:
        sweep = store.open_sweep({"axis": "shoulder"})
        store.add_points(sweep, *chunk(64), 0)
        with exclusive_lock(db), pytest.raises(StoreError) as err:
            store.add_points(sweep, *chunk(64), 0)
        assert err.value.kind == "locked" and "could not save the sweep's points" in str(err.value)
        store._db.execute("PRAGMA max_page_count = 12")  # the store's own connection: its file can grow no more
        with pytest.raises(StoreError) as err:
            for _ in range(200):
                store.add_points(sweep, *chunk(64), 0)
        assert err.value.kind == "full" and "is full" in str(err.value)
        saved = store.count(sweep)
    assert saved % 64 == 0 and saved >= 64  # whole chunks only: each is one transaction
    with SweepStore(db) as store:
        assert store.count(sweep) == saved


# ----- REST and live sessions ------------------------------------------------------------------------------
def lab(data: Path, **settings: Any) -> TestClient:
    return TestClient(create_app(Settings(data_dir=data, instructor_token=TOKEN, console=False, **settings)))


def finish_live_run(client: TestClient) -> dict[str, Any]:
    sid = client.post("/sessions", headers=INSTRUCTOR).json()["id"]
    assert client.put(f"/sessions/{sid}/scenario", json=SHORT_ARM, headers=INSTRUCTOR).status_code == 200
    view = client.post(f"/sessions/{sid}/advance", json={"seconds": 2.0}, headers=INSTRUCTOR)
    assert view.status_code == 200 and view.json()["status"] == "finished", view.text
    return view.json()


def final_positions(client: TestClient, run_ids: list[str]) -> dict[str, float]:
    out = {}
    for run_id in run_ids:
        csv = client.get(f"/runs/{run_id}/csv")
        assert csv.status_code == 200 and csv.text.count("\n") == 1002  # header + 1001 samples
        out[run_id] = float(client.app.state.store.trace(run_id).position[-1, 1])
    return out


def test_api_and_live_session_with_a_locked_store(tmp_path: Path) -> None:
    with lab(tmp_path, store_timeout=0.3) as client:
        before = [client.post("/scenarios/run", json=SHORT_ARM).json()["run_id"] for _ in range(2)]
        with exclusive_lock(tmp_path / "runs.db"):
            r = client.post("/scenarios/run", json=SHORT_ARM)  # answers (503 below), does not wait for the lock
            assert r.status_code == 503 and r.headers["Retry-After"], r.text
            assert "could not save the run" in r.json()["detail"] and "is locked by another connection" in r.json()["detail"]
            listed = client.get("/runs")
            assert listed.status_code == 200 and [x["id"] for x in listed.json()] == before[::-1]
            live = finish_live_run(client)
            assert live["message"].startswith("run finished; not saved: could not save the run:"), live["message"]
            assert "locked" in live["message"] and live["results"][-1]["run_id"] is None
        after = client.post("/scenarios/run", json=SHORT_ARM)
        assert after.status_code == 200, after.text
        kept = final_positions(client, [*before, after.json()["run_id"]])
    assert_intact(tmp_path / "runs.db", kept)


def test_api_and_live_session_with_a_full_store(tmp_path: Path) -> None:
    with lab(tmp_path, store_max_mb=0.4) as client:
        saved: list[str] = []
        for _ in range(20):
            r = client.post("/scenarios/run", json=SHORT_ARM)
            if r.status_code != 200:
                break
            saved.append(r.json()["run_id"])
        assert r.status_code == 507 and 1 <= len(saved) < 20, r.text
        detail = r.json()["detail"]
        assert detail.startswith("not saved: could not save the run:") and "is full (database or disk is full)" in detail
        live = finish_live_run(client)
        assert "not saved" in live["message"] and "is full" in live["message"], live["message"]
        assert sorted(x["id"] for x in client.get("/runs").json()) == sorted(saved)
        kept = final_positions(client, saved)
    assert_intact(tmp_path / "runs.db", kept)
    with lab(tmp_path) as client:  # without the limit the same store takes runs again
        assert client.post("/scenarios/run", json=SHORT_ARM).status_code == 200
        assert len(client.get("/runs").json()) == len(saved) + 1


# ----- command line ----------------------------------------------------------------------------------------------
def serve_once(data: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MMLAB_INSTRUCTOR_TOKEN": TOKEN, "MMLAB_CONSOLE": "false", "MMLAB_STORE_TIMEOUT": "0.3"}
    return subprocess.run([sys.executable, "-m", "app.cli", "serve", "--port", "0", "--data", str(data)], env=env,
                          capture_output=True, text=True, timeout=60)


def test_serve_refuses_a_locked_or_broken_store_in_one_line(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    with exclusive_lock(locked / "runs.db"):  # a new, empty database someone else is writing
        out = serve_once(locked)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert out.stderr.strip() == (f"error: cannot open the run store: {locked / 'runs.db'} is locked by another connection "
                                  "(waited 0.3 s); try again shortly")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "runs.db").write_bytes(b"this is not an SQLite database" * 100)
    out = serve_once(broken)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert out.stderr.strip() == f"error: cannot open the run store ({broken / 'runs.db'}): file is not a database"

"""Fair share under abuse: work budgets, the fair job queue, admission, bounded bodies, streamed downloads,
CPU shares between live sessions, session caps. Orderings and simulated clocks, no timed asserts
(the wall-clock figures are in bench/abuse.py)."""

from __future__ import annotations

import asyncio
import itertools
import json
import logging
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.lab.admission import PoolBusyError, WorkPool
from app.lab.budget import STEP_CPU_S, Deadline, OverBudgetError, check_up_front, estimate_cpu_s
from app.lab.cpu_share import fair_shares
from app.lab.fair_queue import FairQueue
from app.lab.jobs import JobQueue, RunOverBudgetError, run_headless
from app.lab.protocol import SessionLimitError
from app.lab.session import LiveSession, default_scenario
from app.lab.session_manager import SessionManager
from app.lab.store import RunStore
from app.server import create_app
from app.settings import Settings
from experiments.store_errors import StoreError
from sim.scenario import Scenario
from tests.app.support.polling import wait_for
from tests.app.support.scenarios import SHORT_ARM

TOKEN = "fair-share-token-0123456789"
INSTRUCTOR = {"Authorization": f"Bearer {TOKEN}"}


def attack_scenario() -> Scenario:
    """The run that held the only job worker for days: whole-body CTP, gains 1e7, encoders, ROS2 at 1e-10."""
    data = default_scenario().model_dump()
    data["controller"] = {"kind": "ctp_wholebody", "gains": {a: {"kp": 1e7, "kd": 1e7} for a in data["controller"]["gains"]}}
    data["sensor"] = {"kind": "encoder"}
    data["timing"] = {"duration": 3600, "rate_hz": 500, "control": "continuous", "integrator": "ros2",
                      "rtol": 1e-10, "atol": 1e-14}
    return Scenario.model_validate(data)


class FakeClock:
    """A CPU clock that moves only when told (or by ``step`` on every reading)."""

    def __init__(self, step: float = 0.0) -> None:
        self.now, self.step = 0.0, step

    def __call__(self) -> float:
        self.now += self.step
        return self.now


@contextmanager
def lab(data: Path, **settings: Any) -> Iterator[TestClient]:
    options: dict[str, Any] = {"data_dir": data, "console": False, "instructor_token": TOKEN, **settings}
    with TestClient(create_app(Settings(**options))) as client:
        yield client


# ----- budgets ------------------------------------------------------------------------------
def test_fair_shares_give_the_light_all_they_ask_and_split_the_rest() -> None:
    shares = fair_shares([0.001, 5.0, 5.0, 0.2], 1.0)
    assert shares[0] == 0.001 and shares[3] == 0.2  # under an equal share: all they ask
    assert shares[1] == shares[2] == pytest.approx((1.0 - 0.201) / 2)  # the heavy split what is left
    assert fair_shares([0.001, 5.0, 5.0, 0.5], 1.0)[3] == pytest.approx(0.999 / 3)  # over it: an equal share
    assert sum(shares) == pytest.approx(1.0)
    assert fair_shares([0.1, 0.2], 1.0) == [0.1, 0.2]  # room for all: nobody gets more than asked
    assert fair_shares([], 1.0) == []


def test_deadline_hard_limit_and_projection_on_a_simulated_clock() -> None:
    clock = FakeClock()
    deadline = Deadline(100.0, clock=clock, project_after_s=5.0)
    clock.now = 4.0
    deadline.check(0.0)  # no projection before 5 s, nothing done yet is fine
    clock.now = 6.0
    deadline.check(0.05)  # 6 s for 5 %: 120 s projected, under 2 x 100
    with pytest.raises(OverBudgetError, match="projects"):
        deadline.check(0.01)  # 600 s projected
    clock.now = 100.5
    with pytest.raises(OverBudgetError, match=r"100\.5 CPU s spent"):
        deadline.check(0.99)


def test_up_front_estimate_refuses_only_the_clearly_over() -> None:
    short = Scenario.model_validate(SHORT_ARM)
    check_up_front(short, 1.0)
    long = Scenario.model_validate({**SHORT_ARM, "timing": {"duration": 1000.0, "rate_hz": 1000.0, "substeps": 20}})
    assert estimate_cpu_s(long) == pytest.approx(1000 * 1000 * 20 * STEP_CPU_S["discrete"])
    with pytest.raises(OverBudgetError, match=r"timing\.duration: this run needs at least 10 CPU s"):
        check_up_front(long, 5.0)
    check_up_front(long, 5.0, simulated_s=100.0)  # a tenth of it is under


def test_the_stiff_adaptive_run_ends_over_budget_with_its_partial_trace() -> None:
    """The job of the report: the step cap bounds each kernel call, so the projection can end it."""
    with pytest.raises(RunOverBudgetError, match="over budget") as caught:
        run_headless(attack_scenario(), deadline=Deadline(600.0, project_after_s=0.0))
    trace = caught.value.trace
    assert trace.status == "cancelled" and trace.t.size >= 1 and trace.t[0] == 0.0


def test_a_short_run_over_a_tiny_budget_keeps_what_it_simulated() -> None:
    scenario = Scenario.model_validate({**SHORT_ARM, "timing": {"duration": 5.0, "rate_hz": 1000.0}})
    with pytest.raises(RunOverBudgetError) as caught:
        # every reading moves the clock past the limit: the first chunk's check trips, however fast the kernel
        run_headless(scenario, deadline=Deadline(1.0, clock=FakeClock(step=1.1), project_after_s=100.0))
    trace = caught.value.trace
    assert 1 < trace.t.size < scenario.timing.n_steps + 1
    assert trace.t[-1] == pytest.approx((trace.t.size - 1) * scenario.timing.dt)  # a contiguous prefix of the run


# ----- the fair queue ----------------------------------------------------------------------------
def test_fair_queue_takes_clients_in_turn_under_their_running_cap() -> None:
    queue: FairQueue[str] = FairQueue(max_running_per_client=1)
    for i in range(3):
        queue.put("a", f"a{i}")
    queue.put("b", "b0")
    queue.put("c", "c0")
    first = queue.try_get()
    assert first == ("a", "a0")
    assert queue.try_get() == ("b", "b0")
    assert queue.try_get() == ("c", "c0")
    assert queue.try_get() is None  # a is at its cap, b and c have nothing left
    queue.done("a")
    assert queue.try_get() == ("a", "a1")
    assert queue.remove(lambda item: item == "a2") == "a2" and queue.waiting() == 0


class Journal:
    def __init__(self) -> None:
        self.rows: list[dict[str, Any]] = []

    def save_job(self, job: dict[str, Any]) -> None:
        self.rows.append(dict(job))


def _blocking_job(started: threading.Event, release: threading.Event) -> Any:
    def work(job: Any) -> dict[str, Any]:
        started.set()
        while not release.is_set():
            if job.cancel.is_set():
                from app.lab.jobs import JobCancelledError

                raise JobCancelledError("cancelled")
            release.wait(0.01)
        return {}

    return work


def test_one_client_cannot_take_every_worker_nor_the_whole_queue() -> None:
    queue = JobQueue(workers=2, max_pending=10, max_per_client=3)
    try:
        release = threading.Event()
        events = [threading.Event() for _ in range(4)]
        mine = [queue.submit(f"a{i}", _blocking_job(events[i], release), client="a") for i in range(3)]
        with pytest.raises(Exception, match="you already have 3 jobs"):
            queue.submit("a3", _blocking_job(events[3], release), client="a")
        assert events[0].wait(10)
        other = queue.submit("b0", _blocking_job(events[3], release), client="b")
        assert events[3].wait(10), "another client's job waits behind the first client's queue"
        assert [j.status for j in mine] == ["running", "queued", "queued"] and other.status == "running"
        release.set()
        for job in [*mine, other]:
            assert job.done.wait(10) and job.status == "done"
    finally:
        queue.shutdown()


def test_cancel_a_queued_and_a_running_job() -> None:
    journal = Journal()
    queue = JobQueue(workers=1, journal=journal)
    try:
        started, release = threading.Event(), threading.Event()
        running = queue.submit("r", _blocking_job(started, release), client="a")
        assert started.wait(10)
        queued = queue.submit("q", _blocking_job(threading.Event(), release), client="b")
        queue.cancel(queued.id, "cancelled: by its owner")
        assert queued.status == "cancelled" and queued.done.is_set()
        queue.cancel(running.id, "cancelled: by the instructor")
        assert running.done.wait(10)
        assert (running.status, running.error) == ("cancelled", "cancelled: by the instructor")
        assert journal.rows[-1]["status"] == "cancelled"
    finally:
        queue.shutdown()


def test_shutdown_ends_running_and_queued_jobs_interrupted_and_journals_it() -> None:
    journal = Journal()
    queue = JobQueue(workers=1, journal=journal)
    started = threading.Event()
    running = queue.submit("r", _blocking_job(started, threading.Event()))
    queued = queue.submit("q", _blocking_job(threading.Event(), threading.Event()))
    assert started.wait(10)
    queue.shutdown(wait_s=10.0)
    assert running.status == queued.status == "interrupted"
    last = {row["id"]: row["status"] for row in journal.rows}
    assert last == {running.id: "interrupted", queued.id: "interrupted"}


def test_work_pool_admits_workers_plus_queue_then_says_busy() -> None:
    async def scenario() -> None:
        pool = WorkPool(workers=1, queue=1)
        release = threading.Event()
        first = asyncio.ensure_future(pool.run(release.wait))
        second = asyncio.ensure_future(pool.run(release.wait))
        await asyncio.sleep(0.05)
        with pytest.raises(PoolBusyError):
            await pool.run(release.wait)
        release.set()
        assert await first and await second
        assert await pool.run(lambda: 7) == 7  # room again once they ended
        pool.shutdown()

    asyncio.run(scenario())


# ----- live sessions: CPU shares and caps ---------------------------------------------------------
def test_a_light_session_keeps_pace_while_heavy_ones_are_held_to_their_share() -> None:
    """Simulated costs: 8 sessions that cost 2 CPU s per simulated s, one that costs 1 ms; 0.7 of a core."""
    manager = SessionManager(None, max_sessions=20, cpu_share=0.7)
    sessions = [manager.create() for _ in range(9)]
    light, heavy = sessions[0], sessions[1:]
    for s in sessions:
        s.run()
    manager._clock = itertools.count().__next__  # every reading 1 s later: measured costs are ignored below
    for _ in range(200):  # 2 s of 10 ms ticks
        for s in heavy:
            manager._cost[s.id] = 2.0
        manager._cost[light.id] = 0.001
        manager._tick_all(0.01)
    assert light.t == pytest.approx(2.0, abs=0.0011) and light.lag <= 0.01 and not light.throttled
    for s in heavy:
        assert s.throttled and s.t < 0.5 and s.lag > 0.5  # held back, and it says so


def test_session_caps_per_client_reserved_instructor_place_and_fresh_timeout() -> None:
    manager = SessionManager(None, max_sessions=4, max_per_client=2, instructor_slots=1, fresh_timeout=0.05)
    manager.create(client="a")
    manager.create(client="a")
    with pytest.raises(SessionLimitError, match="limit per client is 2"):
        manager.create(client="a")
    manager.create(client="b")
    with pytest.raises(SessionLimitError, match="kept for the instructor"):
        manager.create(client="c")
    boss = manager.create(client="instructor", instructor=True)
    assert len(manager.list()) == 4
    used = manager.list()[0]
    used.set_speed(2.0)  # a change: no longer never-used
    boss.set_speed(2.0)
    def room() -> bool:
        try:
            manager.create(client="c")
        except SessionLimitError:
            return False
        return True

    wait_for(room, timeout=10, what="the never-used sessions freed")
    ids = {s.id for s in manager.list()}
    assert used.id in ids and boss.id in ids and len(ids) == 3


def test_a_failed_save_logs_one_line(caplog: pytest.LogCaptureFixture) -> None:
    class FullStore:
        def add(self, *args: Any) -> str:
            raise StoreError("database or disk is full", "full")

    session = LiveSession("s1", "secret", FullStore(), Scenario.model_validate(SHORT_ARM))  # type: ignore[arg-type]
    with caplog.at_level(logging.WARNING, logger="mmlab.sessions"):
        session.advance_now(1.0)
    lines = [r.getMessage() for r in caplog.records if "not saved" in r.getMessage()]
    assert len(lines) == 1 and "s1" in lines[0] and "full" in lines[0]
    assert "not saved" in session.message


# ----- the REST API --------------------------------------------------------------------------------
def test_a_body_over_the_limit_gets_413_with_a_message(tmp_path: Path) -> None:
    with lab(tmp_path, max_body_kb=64) as client:
        big = b'{"axis": "elbow", "pad": "' + b"x" * (10 * 1024 * 1024) + b'"}'
        r = client.post("/sweeps", content=big, headers={"Content-Type": "application/json"})
        assert r.status_code == 413 and "larger than the server's limit of 65,536 bytes" in r.json()["detail"]

        def chunked() -> Iterator[bytes]:  # no Content-Length: counted as it arrives
            yield b'{"axis": "elbow", "pad": "'
            for _ in range(100):
                yield b"x" * 4096
            yield b'"}'

        r = client.post("/sweeps", content=chunked(), headers={"Content-Type": "application/json"})
        assert r.status_code == 413 and "MMLAB_MAX_BODY_KB" in r.json()["detail"]
        assert client.get("/health").status_code == 200


def test_numbers_are_strict_405_names_every_method_and_the_sample_limit_message(tmp_path: Path) -> None:
    with lab(tmp_path) as client:
        r = client.post("/sessions")
        sid, h = r.json()["id"], {"X-Session-Secret": r.json()["secret"]}
        for body, words in (({"waist": {"kp": "12"}}, "waist.kp: must be a number, not a string"),
                            ({"waist": {"kp": True}}, "waist.kp: must be a number, not a boolean")):
            r = client.put(f"/sessions/{sid}/gains", json=body, headers=h)
            assert r.status_code == 422 and words in r.json()["detail"], r.text
        r = client.put(f"/sessions/{sid}/sensor", json={"kind": "encoder", "seed": False}, headers=h)
        assert r.status_code == 422 and "seed: must be a number" in r.json()["detail"]
        assert client.put(f"/sessions/{sid}/gains", json={"waist": {"kp": 12}}, headers=h).status_code == 200
        r = client.patch(f"/sessions/{sid}")
        assert r.status_code == 405 and r.headers["allow"] == "DELETE, GET"
        r = client.post("/runs/abc")
        assert r.status_code == 405 and r.headers["allow"] == "DELETE, GET"
        at_limit = {**SHORT_ARM, "timing": {"duration": 2000.0, "rate_hz": 1000.0}}
        r = client.post("/scenarios/run", json=at_limit)
        assert r.status_code == 422
        assert "2000000 periods, 2000001 samples with both ends, more than the limit of 2000000 samples" in r.json()["detail"]


def test_cancel_a_job_owner_or_instructor_and_over_budget_keeps_the_run(tmp_path: Path) -> None:
    with lab(tmp_path, job_cpu_s=1.0) as client:
        # 1.8e6 periods of the whole robot: about 2.7 CPU s at ~1.5 us a period, over the 1 s limit, while the
        # up-front lower bound (0.9 s) lets it start.
        long = {**SHORT_ARM, "model": "mobile_manipulator", "timing": {"duration": 1800.0, "rate_hz": 1000.0}}
        r = client.post("/scenarios/run", json=long, params={"background": True})
        assert r.status_code == 202
        job, secret = r.json()["job_id"], r.json()["secret"]
        assert client.delete(f"/jobs/{job}").status_code == 401
        assert client.delete(f"/jobs/{job}", headers={"X-Job-Secret": "wrong"}).status_code == 403
        done = wait_for(lambda: (v := client.get(f"/jobs/{job}").json())["status"] not in ("queued", "running") and v,
                        timeout=120, what="the job over its budget")
        assert done["status"] == "cancelled" and done["error"].startswith("cancelled: over budget")
        run = client.get(done["result_url"]).json()
        assert run["status"] == "cancelled"  # the run so far, stored
        assert client.delete(f"/jobs/{job}", headers={"X-Job-Secret": secret}).status_code == 409

        r = client.post("/scenarios/run", json=long, params={"background": True})
        job, secret = r.json()["job_id"], r.json()["secret"]
        r = client.delete(f"/jobs/{job}", headers={"X-Job-Secret": secret})
        assert r.status_code == 200
        wait_for(lambda: client.get(f"/jobs/{job}").json()["status"] == "cancelled", timeout=30, what="owner's cancel")
        assert client.get(f"/jobs/{job}").json()["error"] == "cancelled: by its owner"
        r = client.post("/scenarios/run", json=long, params={"background": True})
        job = r.json()["job_id"]
        assert client.delete(f"/jobs/{job}", headers=INSTRUCTOR).status_code == 200
        wait_for(lambda: client.get(f"/jobs/{job}").json()["error"] == "cancelled: by the instructor", timeout=30,
                 what="instructor's cancel")


def test_a_run_clearly_over_budget_is_refused_up_front(tmp_path: Path) -> None:
    with lab(tmp_path, job_cpu_s=1.0) as client:
        heavy = {**SHORT_ARM, "timing": {"duration": 1000.0, "rate_hz": 1000.0, "substeps": 10}}
        r = client.post("/scenarios/run", json=heavy)
        assert r.status_code == 422 and "more than the 1 s one job (MMLAB_JOB_CPU_S) may take" in r.json()["detail"]


def test_downloads_stream_the_stored_trace_as_csv_and_json(tmp_path: Path) -> None:
    with lab(tmp_path) as client:
        run_id = client.post("/scenarios/run", json=SHORT_ARM).json()["run_id"]
        trace = RunStore(tmp_path / "runs.db").trace(run_id)
        assert trace is not None
        with client.stream("GET", f"/runs/{run_id}/csv") as r:
            assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
            chunks = list(r.iter_bytes())
        from app.lab.downloads import csv_with_units  # the console's download: the same text, units in the header

        text = b"".join(chunks).decode()
        assert text == csv_with_units(trace.to_csv(), tuple(trace.axes))
        assert text.startswith("t [s],pos_waist [rad],pos_shoulder [rad],") and "u_tau1 [N·m]" in text.split("\n")[0]
        doc = client.get(f"/runs/{run_id}/trace").json()
        names, table = trace.columns()
        assert doc["columns"] == names and doc["status"] == trace.status and len(doc["rows"]) == table.shape[0]
        assert doc["rows"][-1] == pytest.approx(table[-1].tolist(), rel=0, abs=0)
        assert client.get("/runs/nope/csv").status_code == 404


def test_stored_trace_blocks_cover_the_run_in_order(tmp_path: Path) -> None:
    with lab(tmp_path) as client:
        run_id = client.post("/scenarios/run", json=SHORT_ARM).json()["run_id"]
    store = RunStore(tmp_path / "runs.db")
    trace = store.trace(run_id)
    with store.open_trace(run_id) as stored:
        blocks = list(stored.blocks(rows=300))
    assert [b["t"].shape[0] for b in blocks] == [300, 300, 300, 101]
    import numpy as np

    assert np.array_equal(np.concatenate([b["position"] for b in blocks]), trace.position)


def test_health_answers_while_the_work_pool_is_full(tmp_path: Path) -> None:
    with lab(tmp_path, work_workers=1, work_queue=1, lock_timeout=30.0) as client:
        r = client.post("/sessions")
        sid, h = r.json()["id"], {"X-Session-Secret": r.json()["secret"]}
        session = client.app.state.manager.get(sid)
        results: list[int] = []
        with session.lock:  # both advances wait for the lock, holding the pool's two places
            threads = [threading.Thread(target=lambda: results.append(
                client.post(f"/sessions/{sid}/advance", json={"seconds": 0.1}, headers=h).status_code)) for _ in range(2)]
            for t in threads:
                t.start()
            wait_for(lambda: client.app.state.work._gate._slots._value == 0, timeout=10, what="the pool full")
            r = client.post(f"/sessions/{sid}/advance", json={"seconds": 0.1}, headers=h)
            assert r.status_code == 503 and r.headers["retry-after"] and "busy" in r.json()["detail"]
            assert client.get("/health").json()["status"] == "ok"  # not behind the pool
            assert client.get("/runs").status_code == 200
        for t in threads:
            t.join(30)
        assert results == [200, 200]


def test_instructor_gets_in_when_anonymous_clients_filled_the_lab(tmp_path: Path) -> None:
    with lab(tmp_path, max_sessions=3, max_sessions_per_client=5) as client:
        assert [client.post("/sessions").status_code for _ in range(3)] == [201, 201, 503]
        r = client.post("/sessions")
        assert "kept for the instructor" in r.json()["detail"]
        assert client.post("/sessions", headers=INSTRUCTOR).status_code == 201
        assert json.loads(client.get("/health").text)["sessions"] == 3

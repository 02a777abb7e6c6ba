"""Crash recovery: `mmlab serve` killed with SIGKILL in the middle of a sweep and a headless job, then restarted.

Checks that every run finished before the kill is listed and readable (metrics and CSV unchanged), that every
sweep point saved before the kill is still there with the same values, that the cut-short job is reported as
``interrupted``, and that the sweep resumes without recomputing saved points and ends with the same best gains
as an uninterrupted sweep. A second test stops the server gracefully mid-sweep and resumes by hand.
"""

from __future__ import annotations

import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from app.server import create_app
from app.settings import Settings
from tests.app.support.scenarios import SHORT_ARM

TOKEN = "crash-test-instructor-token"
INSTRUCTOR = {"Authorization": f"Bearer {TOKEN}"}
LONG_JOB = {
    "name": "long-wholebody", "model": "mobile_manipulator",
    "controller": {"kind": "ctp_wholebody"},
    "reference": {"waist": {"kind": "step", "target": 0.3}, "base_linear": {"kind": "step", "target": 1.0}},
    "timing": {"duration": 600.0, "rate_hz": 1000.0},
}
SWEEP = {"axis": "shoulder", "controller": "pd", "points": 20, "rounds": 2, "duration": 10.0,
         "kp_max": 10_000.0, "kd_max": 1_000.0}
"""800 candidates in chunks of 64 (a few seconds), so the kill lands mid-sweep."""
TOTAL, CHUNK = 800, 64
POINT_COLUMNS = "kp, kd, itae, iae, ise, final_error, diverged, round"

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for(predicate: Callable[[], Any], timeout: float, what: str, period: float = 0.05) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


@contextmanager
def serve(data: Path, **env: str) -> Iterator[tuple[subprocess.Popen[str], httpx.Client]]:
    """`mmlab serve` as a subprocess (REST only, free port) and a client; terminated on exit unless already dead."""
    port = _free_port()
    environ = {**os.environ, "MMLAB_INSTRUCTOR_TOKEN": TOKEN, "MMLAB_CONSOLE": "false", "MMLAB_JOB_WORKERS": "2", **env}
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--data", str(data),
                             "--log-level", "warning"], env=environ, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0)

    def up() -> bool:
        if proc.poll() is not None:
            raise AssertionError(f"mmlab serve exited with {proc.returncode}: {proc.stdout.read() if proc.stdout else ''}")
        try:
            return client.get("/health", timeout=0.5).status_code == 200
        except httpx.HTTPError:
            return False

    try:
        _wait_for(up, 30.0, "mmlab serve to answer /health")
        yield proc, client
    finally:
        client.close()
        if proc.poll() is None:
            proc.terminate()
        try:
            proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


def saved_points(db: Path) -> set[tuple[Any, ...]]:
    """Every point row of the sweep store, read by a separate read-only connection."""
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as conn:
        return set(conn.execute(f"SELECT {POINT_COLUMNS} FROM points").fetchall())


def run_snapshot(client: httpx.Client) -> dict[str, tuple[dict[str, Any], str]]:
    """Every stored run: its summary and CSV."""
    runs = client.get("/runs").json()
    return {r["id"]: (client.get(f"/runs/{r['id']}").json(), client.get(f"/runs/{r['id']}/csv").text) for r in runs}


def test_sigkill_mid_sweep_loses_nothing_finished_and_the_sweep_resumes(tmp_path: Path) -> None:
    data = tmp_path / "data"
    with serve(data) as (proc, client):
        for k in range(2):
            r = client.post("/scenarios/run", json={**SHORT_ARM, "name": f"short-{k}"})
            assert r.status_code == 200, r.text
        created = client.post("/sessions", headers=INSTRUCTOR).json()
        sid = created["id"]
        assert client.put(f"/sessions/{sid}/scenario", json={**SHORT_ARM, "name": "live"}, headers=INSTRUCTOR).status_code == 200
        live = client.post(f"/sessions/{sid}/advance", json={"seconds": 2.0}, headers=INSTRUCTOR).json()
        assert live["status"] == "finished" and live["results"][-1]["run_id"], live["message"]

        long_job = client.post("/scenarios/run", params={"background": True}, json=LONG_JOB)
        assert long_job.status_code == 202, long_job.text
        job_id = long_job.json()["job_id"]
        sweep = client.post("/sweeps", json=SWEEP, headers=INSTRUCTOR)  # another client: one client runs on one worker
        assert sweep.status_code == 202, sweep.text
        sweep_id = sweep.json()["sweep_id"]
        view = _wait_for(lambda: (v := client.get(f"/sweeps/{sweep_id}").json())["points_stored"] >= CHUNK and v, 30.0,
                         "a chunk of the sweep to be saved")
        assert view["status"] == "running" and view["points_total"] == TOTAL and view["points_stored"] < TOTAL, view
        assert client.get(f"/jobs/{job_id}").json()["status"] == "running"

        runs_before = run_snapshot(client)
        points_before = saved_points(data / "sweeps.db")
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        assert proc.returncode == -signal.SIGKILL
    assert len(runs_before) == 3 and {"short-0", "short-1", "live"} == {s["name"] for s, _ in runs_before.values()}
    assert CHUNK <= len(points_before) < TOTAL

    with serve(data) as (proc, client):
        assert saved_points(data / "sweeps.db") >= points_before  # nothing saved was lost or rewritten
        runs_after = {r["id"] for r in client.get("/runs").json()}
        assert set(runs_before) <= runs_after
        for run_id, (summary, csv) in runs_before.items():
            assert client.get(f"/runs/{run_id}").json() == summary
            assert client.get(f"/runs/{run_id}/csv").text == csv
            assert csv.count("\n") > 1000  # the full 1 s trace at 1 kHz
        job = client.get(f"/jobs/{job_id}").json()
        assert job["status"] == "interrupted" and "interrupted" in job["error"] and job["result"] is None, job

        view = client.get(f"/sweeps/{sweep_id}").json()
        assert view["status"] in ("queued", "running", "done"), view  # resumed on start-up, under its id
        assert view["request"] == {**view["request"], **SWEEP}
        done = _wait_for(lambda: (v := client.get(f"/sweeps/{sweep_id}").json())["status"] not in ("queued", "running") and v,
                         45.0, "the resumed sweep to finish", 0.2)
        assert done["status"] == "done", done["error"]
        best = done["best"]
        assert best["reused"] >= len(points_before) and best["computed"] + best["reused"] == TOTAL, best
        assert best["computed"] <= TOTAL - len(points_before)
        assert done["points_stored"] == len(saved_points(data / "sweeps.db"))
        assert client.post(f"/sweeps/{sweep_id}/resume").status_code == 409
        assert client.get(done["heatmap_url"]).content.startswith(b"\x89PNG")

    from app.lab.sweeps import SweepRequest, run_sweep

    reference = run_sweep(SweepRequest.model_validate(SWEEP).spec()).best()
    assert (best["kp"], best["kd"], best["itae"]) == (reference["kp"], reference["kd"], reference["itae"])


@pytest.fixture
def lab_factory(tmp_path: Path) -> Callable[..., TestClient]:
    def make(**settings: Any) -> TestClient:
        return TestClient(create_app(Settings(data_dir=tmp_path, instructor_token=TOKEN, console=False, **settings)))

    return make


def test_sweep_cut_by_a_shutdown_is_listed_and_resumes_by_hand(lab_factory: Callable[..., TestClient]) -> None:
    with lab_factory() as client:
        sweep_id = client.post("/sweeps", json=SWEEP).json()["sweep_id"]
        _wait_for(lambda: client.get(f"/sweeps/{sweep_id}").json()["points_stored"] >= CHUNK, 30.0, "a chunk to be saved")
    with lab_factory(resume_sweeps=False) as client:
        view = client.get(f"/sweeps/{sweep_id}").json()
        assert view["status"] == "interrupted" and view["resume_url"] == f"/sweeps/{sweep_id}/resume", view
        stored = view["points_stored"]
        assert CHUNK <= stored < TOTAL and view["progress"] == pytest.approx(stored / TOTAL)
        assert client.get(f"/sweeps/{sweep_id}/heatmap.png").status_code == 409
        r = client.post(view["resume_url"])
        assert r.status_code == 202 and r.json()["sweep_id"] == sweep_id
        assert client.post(view["resume_url"]).status_code == 409  # already queued or running
        done = _wait_for(lambda: (v := client.get(f"/sweeps/{sweep_id}").json())["status"] not in ("queued", "running") and v,
                         45.0, "the resumed sweep to finish", 0.2)
        assert done["status"] == "done" and done["best"]["reused"] >= stored, done
        assert done["created"] == view["created"] and done["resume_url"] is None
    with lab_factory() as client:  # a done sweep is rebuilt from the store after a restart, nothing recomputed
        again = client.get(f"/sweeps/{sweep_id}").json()
        assert again["status"] == "done" and again["best"]["computed"] == 0
        assert (again["best"]["kp"], again["best"]["kd"], again["best"]["itae"]) == (
            done["best"]["kp"], done["best"]["kd"], done["best"]["itae"])
        assert client.get(f"/jobs/{sweep_id}").json()["status"] == "done"


def test_jobs_a_dead_process_left_running_are_reported_interrupted(lab_factory: Callable[..., TestClient],
                                                                     tmp_path: Path) -> None:
    from app.lab.store import RunStore

    store = RunStore(tmp_path / "runs.db")
    now = time.time()
    store.save_job({"id": "deadjob00001", "kind": "scenario", "name": "cut", "status": "running", "created": now - 5.0,
                    "started": now - 4.0})
    store.save_job({"id": "deadjob00002", "kind": "scenario", "name": "waiting", "status": "queued", "created": now - 3.0})
    store.close()
    with lab_factory() as client:
        for job_id in ("deadjob00001", "deadjob00002"):
            job = client.get(f"/jobs/{job_id}").json()
            assert job["status"] == "interrupted" and job["error"].startswith("interrupted: the server stopped"), job
        assert client.get("/health").json()["jobs_pending"] == 0
    journal = RunStore(tmp_path / "runs.db")
    assert {j["id"]: j["status"] for j in journal.jobs()} == {"deadjob00001": "interrupted", "deadjob00002": "interrupted"}
    journal.close()


def test_sigterm_during_a_running_job_exits_within_10_s_and_the_job_is_interrupted(tmp_path: Path) -> None:
    data = tmp_path / "data"
    long = {"name": "long", "model": "arm", "timing": {"duration": 2000.0, "rate_hz": 500.0}}
    with serve(data) as (proc, client):
        saved = client.post("/scenarios/run", json={**long, "name": "short", "timing": {"duration": 0.5}}).json()["run_id"]
        job = client.post("/scenarios/run", json=long, params={"background": True}).json()["job_id"]
        _wait_for(lambda: client.get(f"/jobs/{job}").json()["progress"] > 0, 60.0, "the job to run")
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=10.0)  # the target: out within 10 s (TimeoutExpired fails the test)
    with serve(data) as (proc, client):
        view = client.get(f"/jobs/{job}").json()
        assert view["status"] == "interrupted" and view["error"].startswith("interrupted: the server shut down"), view
        assert client.get(f"/runs/{saved}").status_code == 200  # nothing saved lost

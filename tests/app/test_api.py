"""REST API through FastAPI's TestClient (lifespan included), on temporary data dirs."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.server import create_app
from app.settings import Settings
from experiments.store_errors import StoreError
from tests.app.support.scenarios import SHORT_ARM

TOKEN = "instructor-test-token-0123"
INSTRUCTOR = {"Authorization": f"Bearer {TOKEN}"}


@contextmanager
def lab(data: Path, **settings: Any) -> Iterator[TestClient]:
    """A running app (lifespan entered) on ``data``."""
    options: dict[str, Any] = {"data_dir": data, "viser_port": 0, "instructor_token": TOKEN,
                               "max_sessions_per_client": settings.get("max_sessions", 12), **settings}
    with TestClient(create_app(Settings(**options))) as client:
        yield client


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with lab(tmp_path) as c:
        yield c


@pytest.fixture(scope="module")
def shared(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """One app for the many bad-input cases."""
    with lab(tmp_path_factory.mktemp("shared"), max_sessions=100) as c:
        yield c


def new_session(client: TestClient, body: dict[str, Any] | None = None) -> tuple[str, dict[str, str]]:
    r = client.post("/sessions", json=body)
    assert r.status_code == 201, r.text
    return r.json()["id"], {"X-Session-Secret": r.json()["secret"]}


def strict_json(text: str) -> Any:
    """Parse refusing NaN/Infinity (what a strict client does)."""
    def refuse(c: str) -> None:
        raise ValueError(f"non-standard JSON constant {c}")

    return json.loads(text, parse_constant=refuse)


def test_responses_are_strict_json_with_non_finite_floats_as_null() -> None:
    from app.api.errors import SafeJSONResponse

    content = {"itae": float("nan"), "torques": [float("inf"), 1.5, -float("inf")], "nested": {"t": (0.25, float("nan"))},
               "name": "\u00e9lbow", "n": 3, "ok": True, "none": None}
    body = SafeJSONResponse(content).body.decode("utf-8")
    assert strict_json(body) == {"itae": None, "torques": [None, 1.5, None], "nested": {"t": [0.25, None]},
                                 "name": "\u00e9lbow", "n": 3, "ok": True, "none": None}


# ----- reference endpoints ------------------------------------------------------------
def test_reference_endpoints(client: TestClient) -> None:
    health = client.get("/health").json()
    assert health["status"] == "ok" and health["max_sessions"] == 31
    assert health["viser_port"] and health["viser_port"] > 0
    assert "properties" in client.get("/schema/scenario").json()
    tests = client.get("/validation-tests").json()
    assert len(tests) == 10 and {"name", "title"} <= set(tests[0]) and tests[-1]["name"] == "v10_slip_turn"
    names = [s["name"] for s in client.get("/scenarios").json()]
    assert "v1_arm_vertical" in names
    assert client.get("/scenarios/v1_arm_vertical").json()["model"] == "arm"
    assert client.get("/scenarios/nope").status_code == 404
    page = client.get("/")
    assert page.status_code == 200 and "/docs" in page.text and f":{health['viser_port']}" in page.text
    assert client.get("/static/style.css").status_code == 200
    assert client.get("/openapi.json").status_code == 200


# ----- sessions ---------------------------------------------------------------------------
def test_session_actions_act_on_the_live_session(client: TestClient) -> None:
    sid, h = new_session(client)
    live = client.app.state.manager.get(sid)  # the object the console reads
    v0 = live.version
    view = client.get(f"/sessions/{sid}", headers=h).json()
    assert view["status"] == "ready" and view["scenario"]["model"] == "mobile_manipulator"
    assert "position" in view["snapshot"] and "secret" not in json.dumps(view)

    r = client.put(f"/sessions/{sid}/controller", json={"kind": "ctp_wholebody"}, headers=h)
    assert r.status_code == 200 and r.json()["controller"] == "ctp_wholebody"
    assert live.scenario.controller.kind == "ctp_wholebody"
    r = client.put(f"/sessions/{sid}/gains", json={"waist": {"kp": 300.0, "kd": 30.0}}, headers=h)
    assert r.json()["scenario"]["controller"]["gains"]["waist"] == {"kp": 300.0, "kd": 30.0}
    assert live.sim.ctrl.kp[live.axes.index("waist")] == 300.0
    r = client.put(f"/sessions/{sid}/reference/shoulder", json={"kind": "exponential", "target": 0.3, "tau": 0.2}, headers=h)
    assert r.json()["scenario"]["reference"]["shoulder"]["kind"] == "exponential"
    r = client.put(f"/sessions/{sid}/sensor", json={"kind": "encoder", "noise_counts": 3}, headers=h)
    assert live.scenario.sensor.kind == "encoder"
    r = client.put(f"/sessions/{sid}/speed", json={"speed": 2.0}, headers=h)
    assert r.json()["speed"] == 2.0 and live.speed == 2.0
    assert live.version > v0

    stab = client.get(f"/sessions/{sid}/stability", headers=h).json()
    assert stab["applicable"] and stab["stable"] is True and stab["spectral_radius"] < 1.0
    client.put(f"/sessions/{sid}/gains", json={"waist": {"kp": 331500.0, "kd": 28700.0}}, headers=h)
    stab = client.get(f"/sessions/{sid}/stability", headers=h).json()
    assert stab["stable"] is False and "cannot hold" in stab["message"]
    client.put(f"/sessions/{sid}/gains", json={"waist": {"kp": 300.0, "kd": 30.0}}, headers=h)

    r = client.post(f"/sessions/{sid}/advance", json={"seconds": 0.5}, headers=h)
    assert r.status_code == 200 and r.json()["t"] == pytest.approx(0.5) and r.json()["status"] == "paused"
    r = client.post(f"/sessions/{sid}/disturbances", json={"kind": "axis", "axis": "base_linear", "magnitude": 2.0,
                                                           "t0": 0.0, "t1": 0.1}, headers=h)
    assert r.status_code == 200 and r.json()["placed"]["t0"] == pytest.approx(0.5)
    assert len(live.sim.disturbances) == 1

    assert client.post(f"/sessions/{sid}/run", headers=h).json()["status"] == "running"
    time.sleep(0.05)
    assert client.post(f"/sessions/{sid}/pause", headers=h).json()["status"] == "paused"
    r = client.post(f"/sessions/{sid}/reset", headers=h)
    assert r.json()["status"] == "ready" and r.json()["t"] == 0.0

    r = client.put(f"/sessions/{sid}/scenario", json=SHORT_ARM, headers=h)
    assert r.json()["scenario"]["name"] == "short-arm" and r.json()["model"] == "arm" and live.scenario.model == "arm"

    r = client.post(f"/sessions/{sid}/tests/v3_arm_elbow_pulse", headers=h)
    assert r.json()["test"] == "v3_arm_elbow_pulse" and r.json()["status"] == "running" and r.json()["model"] == "arm"

    assert client.delete(f"/sessions/{sid}", headers=h).json() == {"deleted": sid}
    assert client.get(f"/sessions/{sid}", headers=h).status_code == 404
    assert client.app.state.manager.get(sid) is None


def test_session_from_scenario_or_test(client: TestClient) -> None:
    sid, h = new_session(client, {"scenario": SHORT_ARM})
    assert client.get(f"/sessions/{sid}", headers=h).json()["scenario"]["name"] == "short-arm"
    sid2, h2 = new_session(client, {"test": "v4_base_forward"})
    view = client.get(f"/sessions/{sid2}", headers=h2).json()
    assert view["test"] == "v4_base_forward" and view["model"] == "base" and view["status"] == "ready"
    r = client.post("/sessions", json={"test": "v99"})
    assert r.status_code == 422 and "test" in r.json()["detail"]
    r = client.post("/sessions", json={"scenario": {**SHORT_ARM, "timing": {"duration": 1000.0}}})
    assert r.status_code == 422 and "timing.duration" in r.json()["detail"]


def test_advance_to_the_end_stores_the_run(client: TestClient) -> None:
    sid, h = new_session(client, {"scenario": SHORT_ARM})
    view = client.post(f"/sessions/{sid}/advance", json={"seconds": 5.0}, headers=h).json()
    assert view["status"] == "finished" and view["t"] == pytest.approx(1.0)
    run_id = view["results"][-1]["run_id"]
    run = client.get(f"/runs/{run_id}").json()
    assert run["session_id"] == sid and run["metrics"]["axes"]["shoulder"]["itae"] > 0
    r = client.post(f"/sessions/{sid}/advance", json={"seconds": 1.0}, headers=h)
    assert r.status_code == 409 and "reset" in r.json()["detail"]
    assert client.post(f"/sessions/{sid}/run", headers=h).status_code == 409
    assert client.post(f"/sessions/{sid}/reset", headers=h).json()["status"] == "ready"


# ----- bad input -----------------------------------------------------------------------------
BAD_INPUT = [
    ("put", "gains", '{"waist": {"kp": NaN, "kd": 1}}', "waist.kp"),
    ("put", "gains", '{"waist": {"kp": 1, "kd": Infinity}}', "waist.kd"),
    ("put", "gains", '{"waist": {"kp": 1e999, "kd": 1}}', "waist.kp"),
    ("put", "gains", '{"waist": {"kp": -5, "kd": 1}}', "waist.kp"),
    ("put", "gains", '{"waist": {"kp": 1e12, "kd": 1}}', "waist.kp"),
    ("put", "gains", '{"waist": {"kp": "fast", "kd": 1}}', "waist.kp"),
    ("put", "gains", '{"wrist": {"kp": 1, "kd": 1}}', "wrist"),
    ("put", "gains", '{"waist": {"kp": 1, "kx": 1}}', "waist.kx"),
    ("put", "gains", '{"waist": ', "malformed JSON"),
    ("put", "gains", "", "body"),
    ("put", "controller", '{"kind": "lqr"}', "kind"),
    ("put", "scenario", '{"model": "arm", "timing": {"duration": 301}}', "timing.duration"),
    ("put", "scenario", '{"model": "arm", "reference": {"base_linear": {}}}', "reference"),
    ("put", "controller", '{"kind": 3}', "kind"),
    ("put", "reference/wrist", '{"kind": "step"}', "axis"),
    ("put", "reference/waist", '{"kind": "step", "target": NaN}', "target"),
    ("put", "reference/waist", '{"kind": "waypoints", "waypoints": [[0, 1]]}', "waypoints"),
    ("put", "sensor", '{"kind": "encoder", "noise_counts": -1}', "noise_counts"),
    ("put", "speed", '{"speed": 0}', "speed"),
    ("put", "speed", '{"speed": NaN}', "speed"),
    ("put", "speed", '{"speed": [1]}', "speed"),
    ("post", "disturbances", '{"kind": "axis", "axis": "wrist", "magnitude": 1, "t1": 0.1}', "axis"),
    ("post", "disturbances", '{"kind": "body", "body": "hand", "force": [1, 0, 0], "t1": 0.1}', "body"),
    ("post", "disturbances", '{"kind": "body", "body": "base_link", "force": [1, NaN, 0], "t1": 0.1}', "force.1"),
    ("post", "disturbances", '{"kind": "axis", "axis": "waist", "magnitude": 1, "t0": 0.2, "t1": 0.1}', "t1"),
    ("post", "tests/v99_nothing", "", "name"),
    ("post", "advance", '{"seconds": -1}', "seconds"),
    ("post", "advance", '{"seconds": 1e9}', "seconds"),
]


@pytest.mark.parametrize(("method", "path", "body", "field"), BAD_INPUT)
def test_bad_input_is_422_naming_the_field(shared: TestClient, method: str, path: str, body: str, field: str) -> None:
    client = shared
    sid, h = new_session(client)
    r = client.request(method.upper(), f"/sessions/{sid}/{path}", content=body, headers={**h, "content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert field in strict_json(r.text)["detail"]
    view = client.get(f"/sessions/{sid}", headers=h)
    assert view.status_code == 200 and view.json()["status"] == "ready"  # nothing stuck


def test_bad_scenarios_are_422(client: TestClient) -> None:
    for body, field in [
        ({**SHORT_ARM, "controller": {"kind": "pd", "gains": {"wheel": {"kp": 1.0}}}}, "controller.gains"),
        ({**SHORT_ARM, "timing": {"duration": -1}}, "timing.duration"),
        ({**SHORT_ARM, "params": {"arm.m9": 1.0}}, "params"),
        ({**SHORT_ARM, "unknown_field": 1}, "unknown_field"),
    ]:
        r = client.post("/scenarios/run", json=body)
        assert r.status_code == 422 and field in r.json()["detail"], r.text
    r = client.post("/scenarios/run", content='{"model": "arm", "params": {"arm.m1": NaN}}', headers={"content-type": "application/json"})
    assert r.status_code == 422 and "params.arm.m1" in r.json()["detail"]
    r = client.post("/scenarios/run", content="not json", headers={"content-type": "application/json"})
    assert r.status_code == 422 and "JSON" in r.json()["detail"]


def test_unknown_ids_are_404(client: TestClient) -> None:
    for path in ("/sessions/nope", "/runs/nope", "/runs/nope/csv", "/jobs/nope"):
        r = client.get(path, headers=INSTRUCTOR)
        assert r.status_code == 404 and "nope" in r.json()["detail"]
    assert client.delete("/runs/nope", headers=INSTRUCTOR).status_code == 404
    assert client.put("/sessions/nope/gains", json={"waist": {"kp": 1}}, headers=INSTRUCTOR).status_code == 404


def test_full_lab_is_503(tmp_path: Path) -> None:
    with lab(tmp_path, max_sessions=2) as client:
        new_session(client)
        r = client.post("/sessions")  # the last place is the instructor's (MMLAB_INSTRUCTOR_SLOTS)
        assert r.status_code == 503 and "kept for the instructor" in r.json()["detail"] and r.headers["retry-after"]
        assert client.post("/sessions", headers=INSTRUCTOR).status_code == 201
        r = client.post("/sessions", headers=INSTRUCTOR)
        assert r.status_code == 503 and "the lab is full: 2 sessions are open" in r.json()["detail"]


def test_store_error_is_503(client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(*args: Any, **kwargs: Any) -> None:
        raise StoreError("database is locked")

    monkeypatch.setattr(client.app.state.store, "list", broken)
    r = client.get("/runs")
    assert r.status_code == 503 and "database is locked" in r.json()["detail"]


def test_busy_session_answers_503_quickly(tmp_path: Path) -> None:
    with lab(tmp_path, lock_timeout=0.2) as client:
        sid, h = new_session(client)
        live = client.app.state.manager.get(sid)
        held, release = threading.Event(), threading.Event()

        def hold() -> None:
            with live.lock:
                held.set()
                release.wait(20.0)

        worker = threading.Thread(target=hold)
        worker.start()
        held.wait(2.0)
        r = client.put(f"/sessions/{sid}/gains", json={"waist": {"kp": 1.0}}, headers=h)
        answered_while_held = worker.is_alive()  # the lock is held until release, 5 s at the latest
        release.set()
        worker.join()
        assert r.status_code == 503 and "busy" in r.json()["detail"] and answered_while_held
        assert client.put(f"/sessions/{sid}/gains", json={"waist": {"kp": 1.0}}, headers=h).status_code == 200


def test_request_waiting_for_a_busy_session_does_not_block_the_others(tmp_path: Path) -> None:
    """Quick actions run on the event loop only when the lock is free; a busy session is waited for in a worker."""
    with lab(tmp_path, lock_timeout=30.0) as client:
        busy, h_busy = new_session(client)
        other, h_other = new_session(client)
        live = client.app.state.manager.get(busy)
        held, release = threading.Event(), threading.Event()

        def hold() -> None:
            with live.lock:
                held.set()
                release.wait(40.0)

        holder = threading.Thread(target=hold)
        holder.start()
        assert held.wait(2.0)
        answers: list[Any] = []
        waiter = threading.Thread(target=lambda: answers.append(
            client.put(f"/sessions/{busy}/gains", json={"waist": {"kp": 7.0, "kd": 1.0}}, headers=h_busy)))
        waiter.start()
        time.sleep(0.3)  # the PUT is now waiting for the lock
        codes: list[int] = []

        def others() -> None:
            for _ in range(5):
                codes.append(client.get(f"/sessions/{other}", headers=h_other).status_code)
                codes.append(client.get("/health").status_code)

        asking = threading.Thread(target=others)
        asking.start()
        asking.join(8.0)  # requests queued behind the busy one would wait until release, after this
        answered_while_busy = not asking.is_alive() and not answers
        release.set()
        holder.join()
        asking.join(10.0)
        waiter.join(10.0)
        assert answered_while_busy, "other requests waited while one session was busy"
        assert codes == [200] * 10
        assert answers and answers[0].status_code == 200, answers
        gains = answers[0].json()["scenario"]["controller"]["gains"]["waist"]
        assert (gains["kp"], gains["kd"]) == (7.0, 1.0)


# ----- headless runs, jobs, stored runs -------------------------------------------------------------
def test_short_scenario_runs_synchronously(client: TestClient) -> None:
    r = client.post("/scenarios/run", json=SHORT_ARM)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["status"] == "finished" and body["metrics"]["samples"] == 1001
    assert body["result_url"] == f"/runs/{body['run_id']}"
    assert client.get(body["result_url"]).json()["metrics"]["axes"]["shoulder"]["itae"] == pytest.approx(
        body["metrics"]["axes"]["shoulder"]["itae"])
    csv = client.get(f"{body['result_url']}/csv")
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    lines = csv.text.splitlines()
    assert lines[0].startswith("t [s],pos_waist [rad]") and len(lines) == 1002
    assert body["run_id"] in [run["id"] for run in client.get("/runs").json()]


def test_diverging_run_gives_strict_json(client: TestClient) -> None:
    stiff = {**SHORT_ARM, "controller": {"kind": "pd", "gains": {"shoulder": {"kp": 18000.0, "kd": 8000.0}}}}
    r = client.post("/scenarios/run", json=stiff)
    assert r.status_code == 200
    body = strict_json(r.text)
    assert body["status"] == "diverged" and body["t_fail"] is not None
    strict_json(client.get(f"/runs/{body['run_id']}").text)


def test_diverged_session_still_answers(client: TestClient) -> None:
    sid, h = new_session(client, {"scenario": SHORT_ARM})
    client.put(f"/sessions/{sid}/gains", json={"shoulder": {"kp": 18000.0, "kd": 8000.0}}, headers=h)
    assert client.get(f"/sessions/{sid}/stability", headers=h).json()["stable"] is False
    view = client.post(f"/sessions/{sid}/advance", json={"seconds": 1.0}, headers=h)
    assert view.status_code == 200 and strict_json(view.text)["status"] == "diverged"
    assert client.get(f"/sessions/{sid}/stability", headers=h).status_code == 200
    strict_json(client.get(f"/sessions/{sid}", headers=h).text)
    assert client.post(f"/sessions/{sid}/reset", headers=h).json()["status"] == "ready"


def test_shutdown_interrupts_queued_and_running_jobs() -> None:
    from app.lab.jobs import JobQueue, run_headless
    from sim.scenario import Scenario

    queue = JobQueue(workers=1)
    long_run = Scenario.model_validate({**SHORT_ARM, "timing": {"duration": 600.0}})
    jobs = [queue.submit("long", lambda job: {"trace": run_headless(long_run, None, job.cancel).status}) for _ in range(3)]
    time.sleep(0.1)
    queue.shutdown()
    # ended at shutdown, not waited for: the 600 s run would have ended "done"
    assert [j.status for j in jobs] == ["interrupted"] * 3 and all(j.done.is_set() for j in jobs)
    assert all(j.error.startswith("interrupted: the server shut down") for j in jobs)


def test_long_scenario_runs_as_a_job(tmp_path: Path) -> None:
    with lab(tmp_path, sync_max_samples=500) as client:
        r = client.post("/scenarios/run", json={**SHORT_ARM, "timing": {"duration": 3.0}})
        assert r.status_code == 202, r.text
        status_url = r.json()["status_url"]
        assert r.headers["location"] == status_url
        deadline = time.monotonic() + 20.0
        job = client.get(status_url).json()
        while job["status"] in ("queued", "running") and time.monotonic() < deadline:
            assert 0.0 <= job["progress"] <= 1.0
            time.sleep(0.02)
            job = client.get(status_url).json()
        assert job["status"] == "done" and job["progress"] == 1.0
        run = client.get(job["result_url"]).json()
        assert run["status"] == "finished" and run["metrics"]["samples"] == 3001
        r = client.post("/scenarios/run?background=true", json=SHORT_ARM)
        assert r.status_code == 202


def test_runs_persist_across_restart(tmp_path: Path) -> None:
    with lab(tmp_path) as client:
        run_id = client.post("/scenarios/run", json=SHORT_ARM).json()["run_id"]
    assert (tmp_path / "runs.db").exists()
    with lab(tmp_path) as client:
        assert client.get(f"/runs/{run_id}").json()["name"] == "short-arm"
        assert client.get(f"/runs/{run_id}/csv").status_code == 200
        assert client.delete(f"/runs/{run_id}", headers=INSTRUCTOR).json() == {"deleted": run_id}
    with lab(tmp_path) as client:
        assert client.get(f"/runs/{run_id}").status_code == 404

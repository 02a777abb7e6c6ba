"""ITAE grid sweeps over REST: queue, follow, heat map, apply to a session, refusals and access."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.lab.sweeps import SweepRequest
from app.server import create_app
from app.settings import Settings

TOKEN = "instructor-test-token-0123"
TINY = {"axis": "shoulder", "controller": "pd", "points": 5, "rounds": 1, "duration": 2.0,
        "kp_max": 2000.0, "kd_max": 400.0}


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path_factory.mktemp("sweeps"), instructor_token=TOKEN, console=False,
                        max_sessions_per_client=100)
    with TestClient(create_app(settings)) as c:
        yield c


def new_session(client: TestClient) -> tuple[str, dict[str, str]]:
    r = client.post("/sessions")
    assert r.status_code == 201, r.text
    return r.json()["id"], {"X-Session-Secret": r.json()["secret"]}


def finished(client: TestClient, sweep_id: str, timeout: float = 60.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        view = client.get(f"/sweeps/{sweep_id}").json()
        assert 0.0 <= view["progress"] <= 1.0
        if view["status"] not in ("queued", "running"):
            return view
        time.sleep(0.05)
    raise AssertionError(f"sweep {sweep_id} did not finish")


@pytest.fixture(scope="module")
def done_sweep(client: TestClient) -> dict[str, Any]:
    r = client.post("/sweeps", json=TINY)
    assert r.status_code == 202, r.text
    assert r.headers["Location"] == r.json()["status_url"] == f"/sweeps/{r.json()['sweep_id']}"
    return finished(client, r.json()["sweep_id"])


def test_sweep_runs_as_a_job_and_reports_best_gains(client: TestClient, done_sweep: dict[str, Any]) -> None:
    assert done_sweep["status"] == "done", done_sweep["error"]
    assert done_sweep["progress"] == 1.0 and done_sweep["request"]["points"] == 5
    best = done_sweep["best"]
    assert best["axis"] == "shoulder" and best["controller"] == "pd" and best["rounds_done"] == 1
    assert 0.0 <= best["kp"] <= 2000.0 and 0.0 <= best["kd"] <= 400.0 and best["itae"] > 0.0
    assert client.get(f"/jobs/{done_sweep['id']}").json()["status"] == "done"  # the server's own queue


def test_heatmap_png_is_served(client: TestClient, done_sweep: dict[str, Any]) -> None:
    r = client.get(done_sweep["heatmap_url"])
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert r.content.startswith(b"\x89PNG\r\n\x1a\n") and len(r.content) > 1000


def test_best_gains_applied_to_a_session(client: TestClient, done_sweep: dict[str, Any]) -> None:
    session_id, secret = new_session(client)
    session = client.app.state.manager.get(session_id)
    best = done_sweep["best"]
    before, waist = session.scenario.controller.gains["shoulder"], session.scenario.controller.gains["waist"]
    assert (before.kp, before.kd) != (best["kp"], best["kd"])
    r = client.post(f"/sessions/{session_id}/gains/from-sweep/{done_sweep['id']}", headers=secret)
    assert r.status_code == 200, r.text
    after = session.scenario.controller.gains["shoulder"]
    assert (after.kp, after.kd) == (best["kp"], best["kd"])
    assert r.json()["scenario"]["controller"]["gains"]["shoulder"] == {"kp": best["kp"], "kd": best["kd"]}
    assert session.scenario.controller.gains["waist"] == waist  # only the swept axis changes
    instructor = {"Authorization": f"Bearer {TOKEN}"}
    assert client.post(f"/sessions/{session_id}/gains/from-sweep/{done_sweep['id']}", headers=instructor).status_code == 200


def test_access_follows_the_session_rules(client: TestClient, done_sweep: dict[str, Any]) -> None:
    session_id, _ = new_session(client)
    _, other_secret = new_session(client)
    before = client.app.state.manager.get(session_id).scenario.controller.gains["shoulder"]
    url = f"/sessions/{session_id}/gains/from-sweep/{done_sweep['id']}"
    assert client.post(url, headers=other_secret).status_code == 403
    assert client.post(url).status_code == 401
    assert client.post(url, headers={"Authorization": "Bearer wrong-token"}).status_code == 403
    assert client.app.state.manager.get(session_id).scenario.controller.gains["shoulder"] == before
    _, secret = new_session(client)
    assert client.post(f"/sessions/nope/gains/from-sweep/{done_sweep['id']}", headers=secret).status_code == 404


@pytest.mark.parametrize(("change", "field"), [
    ({"axis": "knee"}, "axis"),
    ({"controller": "lqr"}, "controller"),
    ({"kp_max": 0.0}, "kp_max"),
    ({"kd_min": 500.0}, "kd_max"),
    ({"points": 1}, "points"),
    ({"points": 1000}, "points"),
    ({"rounds": 0}, "rounds"),
    ({"duration": 0.0}, "duration"),
    ({"kp_max": -1.0}, "kp_max"),
    ({"noise": "loud"}, "noise"),
    ({"zoom": 3.0}, "zoom"),
    ({"controller": "custom"}, "law"),
    ({"law": "tau = kp*e"}, "law"),
    ({"controller": "custom", "law": "tau = G(q)"}, "law"),
    ({"controller": "custom", "law": "tau = kp*e + ().__class__"}, "law"),
])
def test_bad_specs_are_refused_naming_the_field(client: TestClient, change: dict[str, Any], field: str) -> None:
    pending = client.app.state.jobs.pending()
    r = client.post("/sweeps", json={**TINY, **change})
    assert r.status_code == 422, r.text
    assert r.json()["detail"].startswith(f"{field}:"), r.json()["detail"]
    assert client.app.state.jobs.pending() == pending


def test_a_custom_laws_gains_are_swept(client: TestClient) -> None:
    law = "tau = kp*e + kd*de + G(q)"
    r = client.post("/sweeps", json={**TINY, "controller": "custom", "law": law})
    assert r.status_code == 202, r.text
    view = finished(client, r.json()["sweep_id"])
    assert view["status"] == "done", view["error"]
    assert view["request"]["law"] == law and view["best"]["controller"] == "custom"
    assert 0.0 <= view["best"]["kp"] <= 2000.0 and view["best"]["itae"] > 0.0
    big = client.post("/sweeps", json={**TINY, "controller": "custom", "law": law, "points": 40, "duration": 20.0})
    assert big.status_code == 422 and "for a custom law" in big.json()["detail"]  # a smaller budget than PD's
    SweepRequest.model_validate({**TINY, "points": 40, "duration": 20.0})  # within PD's


def test_non_finite_and_unknown_ids(client: TestClient) -> None:
    r = client.post("/sweeps", content=b'{"axis": "shoulder", "kp_max": NaN}', headers={"Content-Type": "application/json"})
    assert r.status_code == 422 and r.json()["detail"].startswith("kp_max:")
    assert client.get("/sweeps/nope").status_code == 404
    assert client.get("/sweeps/nope/heatmap.png").status_code == 404
    session_id, secret = new_session(client)
    assert client.post(f"/sessions/{session_id}/gains/from-sweep/nope", headers=secret).status_code == 404


def test_unfinished_sweep_has_no_heatmap_or_gains(client: TestClient) -> None:
    r = client.post("/sweeps", json={**TINY, "points": 30, "rounds": 2, "duration": 10.0})
    sweep_id = r.json()["sweep_id"]
    view = client.get(f"/sweeps/{sweep_id}").json()
    if view["status"] in ("queued", "running"):
        assert view["best"] is None and view["heatmap_url"] is None
        assert client.get(f"/sweeps/{sweep_id}/heatmap.png").status_code == 409
        session_id, secret = new_session(client)
        assert client.post(f"/sessions/{session_id}/gains/from-sweep/{sweep_id}", headers=secret).status_code == 409
    view = finished(client, sweep_id)
    assert view["status"] == "done" and view["best"]["rounds_done"] == 2

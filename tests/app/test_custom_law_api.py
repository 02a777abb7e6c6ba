"""Custom control laws over REST: accepted where a controller goes, attacks refused with a 422 naming the
problem, a law's NaN ending its run with a clear message while the session and server carry on."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.server import create_app
from app.settings import Settings

ARM = {"name": "custom-arm", "model": "arm",
       "controller": {"kind": "pd", "gains": {"shoulder": {"kp": 100.0, "kd": 5.0}, "elbow": {"kp": 50.0, "kd": 2.0}}},
       "reference": {"shoulder": {"kind": "step", "target": 0.5, "t0": 0.1}}, "timing": {"duration": 0.5}}
GRAVITY_PD = "tau = kp*e + kd*de + G(q)"
ATTACKS = {
    "tau = __import__('os')": "__import__",
    "tau = ().__class__": "attribute access",
    "x = [y for y in q]\ntau = e": "comprehension",
    "f = lambda z: z\ntau = e": "lambda",
    "tau = e ** 99999": "exponent",
    "tau = max(" + ", ".join(["e"] * 1000) + ")": "too large",
    "tau = " + "(" * 500 + "e" + ")" * 500: "nested",
    "tau = foo": "unknown name 'foo'",
}


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path_factory.mktemp("law"), console=False, instructor_token="law-token-1",
                        max_sessions=50, max_sessions_per_client=50)
    with TestClient(create_app(settings)) as client:
        yield client


def new_session(client: TestClient, scenario: dict[str, Any]) -> tuple[str, dict[str, str]]:
    r = client.post("/sessions", json={"scenario": scenario})
    assert r.status_code == 201, r.text
    return r.json()["id"], {"X-Session-Secret": r.json()["secret"]}


def with_law(law: str) -> dict[str, Any]:
    return {**ARM, "controller": {**ARM["controller"], "kind": "custom", "law": law}}


@pytest.mark.parametrize("law", list(ATTACKS))
def test_attacks_are_refused_with_422_naming_the_problem(api: TestClient, law: str) -> None:
    sid, h = new_session(api, ARM)
    r = api.put(f"/sessions/{sid}/controller", json={"kind": "custom", "law": law}, headers=h)
    assert r.status_code == 422, r.text
    assert ATTACKS[law] in r.text and "law" in r.text
    assert api.get(f"/sessions/{sid}", headers=h).json()["controller"] == "pd"  # left as it was
    r = api.post("/scenarios/run", json=with_law(law))
    assert r.status_code == 422 and "controller.law" in r.text and ATTACKS[law] in r.text


def test_a_law_runs_in_a_session_and_headless(api: TestClient) -> None:
    sid, h = new_session(api, ARM)
    r = api.put(f"/sessions/{sid}/controller", json={"kind": "custom", "law": GRAVITY_PD}, headers=h)
    assert r.status_code == 200, r.text
    view = api.post(f"/sessions/{sid}/advance", json={"seconds": 1.0}, headers=h).json()
    assert view["status"] == "finished"
    assert view["results"][-1]["controller"] == "custom" and view["results"][-1]["law"] == GRAVITY_PD
    latest = next(r for r in api.get("/class", headers={"Authorization": "Bearer law-token-1"}).json()["sessions"]
                  if r["id"] == sid)["latest"]
    assert latest["law"] == GRAVITY_PD  # the class view shows which law was run
    run = api.post("/scenarios/run", json=with_law(GRAVITY_PD)).json()
    assert run["status"] == "finished"
    assert api.put(f"/sessions/{sid}/controller", json={"kind": "pd"}, headers=h).status_code == 200
    assert api.put(f"/sessions/{sid}/controller", json={"kind": "custom"}, headers=h).status_code == 422
    assert api.put(f"/sessions/{sid}/controller", json={"kind": "pd", "law": GRAVITY_PD}, headers=h).status_code == 422


def test_a_nan_law_stops_its_run_and_the_session_carries_on(api: TestClient) -> None:
    sid, h = new_session(api, ARM)
    assert api.put(f"/sessions/{sid}/controller", json={"kind": "custom", "law": "tau = log(e - 100)"},
                   headers=h).status_code == 200
    view = api.post(f"/sessions/{sid}/advance", json={"seconds": 1.0}, headers=h).json()
    assert view["status"] == "diverged"
    assert "non-finite torque" in view["message"]
    assert api.post(f"/sessions/{sid}/reset", headers=h).json()["status"] == "ready"
    assert api.put(f"/sessions/{sid}/controller", json={"kind": "custom", "law": GRAVITY_PD},
                   headers=h).status_code == 200
    assert api.post(f"/sessions/{sid}/advance", json={"seconds": 1.0}, headers=h).json()["status"] == "finished"
    assert api.get("/health").status_code == 200

"""REST accepts the Scenario's base_model: a run on the slipping base, and bad base input refused naming the field."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.server import create_app
from app.settings import Settings

SLIP_TURN = {
    "model": "mobile_manipulator", "base_model": "slip",
    "initial": {"positions": {"shoulder": -math.pi / 2}},
    "controller": {"kind": "none", "open_loop_torques": {"tau_r": 4.0, "tau_l": -4.0}},
    "timing": {"duration": 2.0},
}


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path, viser_port=0, instructor_token="instructor-test-token-0123", console=False)
    with TestClient(create_app(settings)) as c:
        yield c


def test_a_run_on_the_slipping_base(client: TestClient) -> None:
    slip = client.post("/scenarios/run", json=SLIP_TURN)
    rigid = client.post("/scenarios/run", json={**SLIP_TURN, "base_model": "no_slip"})
    assert slip.status_code == rigid.status_code == 200, slip.text
    itae_slip = slip.json()["metrics"]["axes"]["base_angular"]["itae"]
    itae_rigid = rigid.json()["metrics"]["axes"]["base_angular"]["itae"]
    assert slip.json()["status"] == "finished" and itae_slip != itae_rigid  # the tyres change the turn


@pytest.mark.parametrize(("body", "field"), [
    ({**SLIP_TURN, "base_model": "skid"}, "base_model"),
    ({**SLIP_TURN, "model": "arm", "controller": {"kind": "none"}, "initial": {}}, "base_model"),
    ({**SLIP_TURN, "params": {"base.tyre_friction": -0.3}}, "base.tyre_friction"),
    ({**SLIP_TURN, "params": {"base.slip_speed": 0.0}}, "base.slip_speed"),
])
def test_bad_base_input_is_422_naming_the_field(client: TestClient, body: dict, field: str) -> None:
    r = client.post("/scenarios/run", json=body)
    assert r.status_code == 422 and field in r.text, r.text


def test_a_session_runs_the_slip_turn_check(client: TestClient) -> None:
    r = client.post("/sessions")
    sid, secret = r.json()["id"], {"X-Session-Secret": r.json()["secret"]}
    assert client.post(f"/sessions/{sid}/tests/v10_slip_turn", headers=secret).status_code == 200
    view = client.post(f"/sessions/{sid}/advance", json={"seconds": 3.0}, headers=secret).json()
    assert view["scenario"]["base_model"] == "slip"
    assert view["snapshot"]["velocity"][1] > 1.0  # broke away and turns (terminal 1.92 rad/s)


def test_a_session_chooses_its_base_model_for_the_next_run(client: TestClient) -> None:
    """Test 6's +-1 N*m on the whole robot: the no-slip base turns, the slipping one only creeps (it is
    below the breakaway torque mu m g (wheelbase/2) R/L = 3.22 N*m)."""
    r = client.post("/sessions")
    sid, secret = r.json()["id"], {"X-Session-Secret": r.json()["secret"]}
    turn = {**SLIP_TURN, "base_model": None, "controller": {"kind": "none", "open_loop_torques": {"tau_r": 1.0, "tau_l": -1.0}}}
    assert client.put(f"/sessions/{sid}/scenario", json=turn, headers=secret).status_code == 200
    rates = {}
    for name in ("slip", "no_slip"):
        view = client.put(f"/sessions/{sid}/base-model", json={"base_model": name}, headers=secret)
        assert view.status_code == 200 and view.json()["snapshot"]["base_model"] == name, view.text
        view = client.post(f"/sessions/{sid}/advance", json={"seconds": 1.0}, headers=secret).json()
        rates[name] = view["snapshot"]["velocity"][1]
        if name == "slip":  # mid-run: the change waits for the next reset
            changed = client.put(f"/sessions/{sid}/base-model", json={"base_model": "no_slip"}, headers=secret).json()
            assert "next run" in changed["snapshot"]["message"]
            client.post(f"/sessions/{sid}/reset", headers=secret)
    assert 0.0 < rates["slip"] < 0.05 * rates["no_slip"]


@pytest.mark.parametrize("body", [{"base_model": "skid"}, {"base_model": 1}, {}, {"base_model": "slip", "extra": 1}])
def test_bad_base_model_changes_are_422_naming_the_field(client: TestClient, body: dict) -> None:
    r = client.post("/sessions")
    sid, secret = r.json()["id"], {"X-Session-Secret": r.json()["secret"]}
    bad = client.put(f"/sessions/{sid}/base-model", json=body, headers=secret)
    assert bad.status_code == 422 and ("base_model" in bad.text or "extra" in bad.text), bad.text


def test_the_arm_alone_has_no_base_to_slip(client: TestClient) -> None:
    r = client.post("/sessions")
    sid, secret = r.json()["id"], {"X-Session-Secret": r.json()["secret"]}
    client.post(f"/sessions/{sid}/tests/v1_arm_vertical", headers=secret)
    client.post(f"/sessions/{sid}/reset", headers=secret)
    arm = {"model": "arm", "controller": {"kind": "none"}, "timing": {"duration": 2.0}}
    assert client.put(f"/sessions/{sid}/scenario", json=arm, headers=secret).status_code == 200
    bad = client.put(f"/sessions/{sid}/base-model", json={"base_model": "slip"}, headers=secret)
    assert bad.status_code == 409 and "base_model: 'slip' needs a model with a base" in bad.text, bad.text  # the session's model
    listed = [t["name"] for t in client.get("/validation-tests").json()]
    assert listed[-1] == "v10_slip_turn" and len(listed) == 10

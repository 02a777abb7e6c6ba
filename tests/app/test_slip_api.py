"""REST accepts the Scenario's base_model: a run on the slipping base, and bad base input refused naming the field."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.server import Settings, create_app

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

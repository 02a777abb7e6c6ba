"""Who may do what: session secrets, the instructor token, local binding, no credentials in logs."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.server import Settings, create_app

TOKEN = "instructor-secret-token-4711"
INSTRUCTOR = {"Authorization": f"Bearer {TOKEN}"}
RUN = {"name": "tiny", "model": "arm", "timing": {"duration": 0.2}}


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with TestClient(create_app(Settings(data_dir=tmp_path, viser_port=0, instructor_token=TOKEN))) as c:
        yield c


def session(client: TestClient, headers: dict[str, str] | None = None) -> tuple[str, str]:
    body = client.post("/sessions", headers=headers or {}).json()
    return body["id"], body["secret"]


ACTIONS: list[tuple[str, str, dict[str, Any] | None]] = [
    ("GET", "", None),
    ("DELETE", "", None),
    ("PUT", "/gains", {"waist": {"kp": 1.0, "kd": 0.0}}),
    ("PUT", "/controller", {"kind": "pd"}),
    ("PUT", "/speed", {"speed": 2.0}),
    ("POST", "/run", None),
    ("POST", "/advance", {"seconds": 0.1}),
    ("POST", "/tests/v1_arm_vertical", None),
    ("GET", "/stability", None),
]


@pytest.mark.parametrize(("method", "suffix", "body"), ACTIONS)
def test_a_student_cannot_drive_another_session(client: TestClient, method: str, suffix: str, body: Any) -> None:
    a, secret_a = session(client)
    b, _ = session(client)
    live_b = client.app.state.manager.get(b)
    version = live_b.version
    r = client.request(method, f"/sessions/{b}{suffix}", json=body, headers={"X-Session-Secret": secret_a})
    assert r.status_code == 403 and "own session" in r.json()["detail"]
    r = client.request(method, f"/sessions/{b}{suffix}", json=body)
    assert r.status_code == 401 and "X-Session-Secret" in r.json()["detail"]
    assert live_b.version == version and client.app.state.manager.get(b) is live_b
    r = client.request(method, f"/sessions/{a}{suffix}", json=body, headers={"X-Session-Secret": secret_a})
    assert r.status_code == 200, r.text


def test_the_instructor_can_act_on_any_session(client: TestClient) -> None:
    b, _ = session(client)
    r = client.put(f"/sessions/{b}/gains", json={"elbow": {"kp": 20.0, "kd": 1.0}}, headers=INSTRUCTOR)
    assert r.status_code == 200 and r.json()["scenario"]["controller"]["gains"]["elbow"]["kp"] == 20.0
    assert client.delete(f"/sessions/{b}", headers=INSTRUCTOR).status_code == 200


def test_listing_sessions(client: TestClient) -> None:
    a, secret_a = session(client)
    b, secret_b = session(client)
    mine = client.get("/sessions", headers={"X-Session-Secret": secret_a}).json()
    assert [s["id"] for s in mine] == [a]
    both = client.get("/sessions", headers={"X-Session-Secret": f"{secret_a}, {secret_b}"}).json()
    assert {s["id"] for s in both} == {a, b}
    assert {s["id"] for s in client.get("/sessions", headers=INSTRUCTOR).json()} == {a, b}
    assert client.get("/sessions").status_code == 401


def test_only_the_instructor_deletes_runs(client: TestClient) -> None:
    _, secret = session(client)
    run_id = client.post("/scenarios/run", json=RUN).json()["run_id"]
    r = client.delete(f"/runs/{run_id}", headers={"X-Session-Secret": secret})
    assert r.status_code == 403 and "instructor" in r.json()["detail"]
    assert client.delete(f"/runs/{run_id}").status_code == 401
    r = client.delete(f"/runs/{run_id}", headers={"Authorization": "Bearer wrong-token"})
    assert r.status_code == 403 and "not valid" in r.json()["detail"]
    assert client.get(f"/runs/{run_id}").status_code == 200
    assert client.delete(f"/runs/{run_id}", headers=INSTRUCTOR).status_code == 200
    assert client.get(f"/runs/{run_id}").status_code == 404


def test_default_hosts_are_local(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    settings = Settings.from_env({})
    assert settings.host == "127.0.0.1" and settings.port == 8000 and settings.viser_port == 8080
    assert settings.data_dir == Path("data") and settings.max_sessions == 12
    import viser

    seen: dict[str, Any] = {}
    real = viser.ViserServer

    def recording(*args: Any, **kwargs: Any) -> Any:
        seen.update(kwargs)
        return real(*args, **{**kwargs, "port": 0})

    monkeypatch.setattr(viser, "ViserServer", recording)
    with TestClient(create_app(Settings(data_dir=tmp_path, instructor_token=TOKEN))) as c:
        assert c.get("/health").json()["viser_port"] > 0
    assert seen["host"] == "127.0.0.1"


def test_settings_from_env() -> None:
    env = {"MMLAB_HOST": "0.0.0.0", "MMLAB_PORT": "9000", "MMLAB_VISER_PORT": "0", "MMLAB_DATA_DIR": "/tmp/x",
           "MMLAB_INSTRUCTOR_TOKEN": TOKEN, "MMLAB_MAX_SESSIONS": "3", "MMLAB_CONSOLE": "false"}
    s = Settings.from_env(env, port=9100)
    assert (s.host, s.port, s.viser_port, s.max_sessions, s.console) == ("0.0.0.0", 9100, 0, 3, False)
    assert s.instructor_token is not None and s.instructor_token.get_secret_value() == TOKEN
    assert TOKEN not in repr(s) and TOKEN not in str(s.model_dump())
    with pytest.raises(ValueError, match="MMLAB_PORT"):
        Settings.from_env({"MMLAB_PORT": "eighty"})


def test_credentials_never_in_responses_or_logs(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)
    texts: list[str] = []
    with TestClient(create_app(Settings(data_dir=tmp_path, viser_port=0, instructor_token=TOKEN))) as c:
        created = c.post("/sessions", headers=INSTRUCTOR)
        sid, secret = created.json()["id"], created.json()["secret"]
        h = {"X-Session-Secret": secret}
        for r in (
            c.get("/health"), c.get("/sessions", headers=INSTRUCTOR), c.get(f"/sessions/{sid}", headers=h),
            c.put(f"/sessions/{sid}/gains", json={"waist": {"kp": 5.0}}, headers=INSTRUCTOR),
            c.post(f"/sessions/{sid}/advance", json={"seconds": 0.1}, headers=h),
            c.delete("/runs/none", headers={"Authorization": f"Bearer {TOKEN}x"}),
            c.get("/openapi.json"), c.get("/"),
        ):
            texts.append(r.text + str(dict(r.headers)))
    blob = "\n".join(texts)
    assert TOKEN not in blob and secret not in blob
    assert secret in created.text and TOKEN not in created.text
    logs = caplog.text + "".join(str(rec.args) for rec in caplog.records)
    assert TOKEN not in logs and secret not in logs


def test_generated_token_is_printed_once_not_logged(tmp_path: Path, caplog: pytest.LogCaptureFixture,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    caplog.set_level(logging.DEBUG)
    app = create_app(Settings(data_dir=tmp_path, viser_port=0))
    token = app.state.instructor_token
    assert len(token) >= 24
    with TestClient(app) as c:
        assert c.get("/sessions", headers={"Authorization": f"Bearer {token}"}).status_code == 200
        assert token not in c.get("/health").text
    assert capsys.readouterr().out.count(token) == 1
    assert token not in caplog.text

"""Who may do what: session secrets, the instructor token, local binding, no credentials in logs."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.server import create_app
from app.settings import Settings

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


def _listening_addresses(port: int) -> set[str]:
    """The IPv4 addresses a socket listens on at ``port``, read from the kernel (/proc/net/tcp)."""
    found = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, hex_port = local.split(":")
        if state == "0A" and int(hex_port, 16) == port:
            found.add(".".join(str(int(address[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return found


@pytest.mark.parametrize("console_process", [True, False], ids=["console_process", "console_in_server"])
def test_default_hosts_are_local(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, console_process: bool) -> None:
    for name in Settings.model_fields:
        monkeypatch.delenv(f"MMLAB_{name.upper()}", raising=False)
    settings = Settings.from_env()
    assert settings.host == "127.0.0.1" and settings.port == 8000 and settings.viser_port == 8080
    assert settings.data_dir == Path("data") and settings.max_sessions == 31 and settings.console_process
    import viser

    from app.console import process as cp

    seen: dict[str, Any] = {}
    real_viser, real_process = viser.ViserServer, cp.ConsoleProcess

    def recording(*args: Any, **kwargs: Any) -> Any:
        seen.update(kwargs)
        return real_viser(*args, **{**kwargs, "port": 0})

    def recording_process(manager: Any, host: str, port: int, **kwargs: Any) -> Any:
        seen.update(host=host)
        return real_process(manager, host, 0, **kwargs)

    monkeypatch.setattr(viser, "ViserServer", recording)
    monkeypatch.setattr(cp, "ConsoleProcess", recording_process)
    with TestClient(create_app(Settings(data_dir=tmp_path, instructor_token=TOKEN, console_process=console_process))) as c:
        port = c.get("/health").json()["viser_port"]
        assert port > 0
        assert _listening_addresses(port) == {"127.0.0.1"}
    assert seen["host"] == "127.0.0.1"


def test_settings_from_env(monkeypatch: pytest.MonkeyPatch) -> None:
    env = {"MMLAB_HOST": "0.0.0.0", "MMLAB_PORT": "9000", "MMLAB_VISER_PORT": "0", "MMLAB_DATA_DIR": "/tmp/x",
           "MMLAB_INSTRUCTOR_TOKEN": TOKEN, "MMLAB_MAX_SESSIONS": "3", "MMLAB_CONSOLE": "false"}
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    s = Settings.from_env(port=9100)
    assert (s.host, s.port, s.viser_port, s.max_sessions, s.console) == ("0.0.0.0", 9100, 0, 3, False)
    assert s.instructor_token is not None and s.instructor_token.get_secret_value() == TOKEN
    assert TOKEN not in repr(s) and TOKEN not in str(s.model_dump())
    with pytest.raises(ValueError, match="MMLAB_PORT"):
        monkeypatch.setenv("MMLAB_PORT", "eighty")
        Settings.from_env()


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
        assert c.delete("/runs/none", headers={"Authorization": f"Bearer {TOKEN}x"}).status_code == 403  # not 404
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


# ----- more actions, the robots, stored runs, binding, credentials everywhere ------------------------
MORE_ACTIONS: list[tuple[str, str, dict[str, Any] | None]] = [
    ("PUT", "/scenario", RUN),
    ("PUT", "/reference/waist", {"kind": "step", "target": 0.2}),
    ("PUT", "/sensor", {"kind": "encoder", "noise_counts": 2}),
    ("POST", "/disturbances", {"kind": "axis", "axis": "waist", "magnitude": 1.0, "t0": 0.0, "t1": 0.1}),
    ("POST", "/pause", None),
    ("POST", "/reset", None),
]


@pytest.mark.parametrize(("method", "suffix", "body"), MORE_ACTIONS)
def test_a_student_cannot_change_another_session(client: TestClient, method: str, suffix: str, body: Any) -> None:
    test_a_student_cannot_drive_another_session(client, method, suffix, body)


def test_another_sessions_robot_routes_are_closed_to_a_student(client: TestClient) -> None:
    """Refused before the server even looks for robots (this one has none: its own session gets 404)."""
    a, secret_a = session(client)
    b, _ = session(client)
    for method in ("GET", "POST", "DELETE"):
        r = client.request(method, f"/sessions/{b}/hardware", headers={"X-Session-Secret": secret_a})
        assert r.status_code == 403, r.text
        assert client.request(method, f"/sessions/{a}/hardware", headers={"X-Session-Secret": secret_a}).status_code == 404
    assert client.post(f"/sessions/{b}/hardware/estop", headers={"X-Session-Secret": secret_a}).status_code == 403


def test_a_student_cannot_delete_even_the_runs_of_their_own_session(client: TestClient) -> None:
    sid, secret = session(client)
    h = {"X-Session-Secret": secret}
    client.put(f"/sessions/{sid}/scenario", json=RUN, headers=h)
    run_id = client.post(f"/sessions/{sid}/advance", json={"seconds": 1.0}, headers=h).json()["results"][-1]["run_id"]
    assert client.get(f"/runs?session_id={sid}").json()[0]["id"] == run_id
    r = client.delete(f"/runs/{run_id}", headers=h)
    assert r.status_code == 403 and "instructor" in r.json()["detail"]
    r = client.delete(f"/runs/{run_id}", headers={**h, "Authorization": "Bearer " + TOKEN[:-1]})
    assert r.status_code == 403 and "not valid" in r.json()["detail"]
    assert client.get(f"/runs/{run_id}").status_code == 200
    assert client.delete(f"/runs/{run_id}", headers={**h, **INSTRUCTOR}).status_code == 200


@pytest.fixture(scope="module")
def robots(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """A server with the emulated robots (nothing is run on them here: only who may take them)."""
    from sim.plants.lab_robots import LabRobots

    settings = Settings(data_dir=tmp_path_factory.mktemp("robots"), console=False, instructor_token=TOKEN,
                        max_sessions_per_client=100)  # every test here opens sessions as the one test client
    # generous driver timeouts (the robots' own: a reply in 60 ms, the link lost after 160 ms): a loaded
    # machine's stalls must not fail the connection, and nothing here is timed
    service = LabRobots("emulated", driver_timeouts={"reply_timeout": 1.0, "arm_link_timeout": 5.0,
                                                           "base_link_timeout": 5.0})
    with TestClient(create_app(settings, hardware=service)) as c:
        yield c


def test_a_student_cannot_take_the_robots_from_another(robots: TestClient) -> None:
    c = robots
    a, secret_a = session(c)
    b, secret_b = session(c)
    ha, hb = {"X-Session-Secret": secret_a}, {"X-Session-Secret": secret_b}

    def holder() -> str | None:
        return c.get("/hardware").json()["holder"]

    assert c.post(f"/hardware/claim?session_id={a}", headers=ha).status_code == 200 and holder() == f"session:{a}"
    refused = [
        ("claim", f"?session_id={b}", hb, 409),   # b's own session: the robots are a's
        ("claim", f"?session_id={a}", hb, 403),   # b's secret does not open a
        ("claim", "", hb, 422),                   # only the instructor claims for itself
        ("claim", "", {}, 401),
        ("release", f"?session_id={a}", hb, 403),
        ("stop", f"?session_id={a}", hb, 403),
        ("stop", f"?session_id={b}", hb, 409),    # b holds nothing to stop
        ("release", "", hb, 422),
        ("estop", "", {}, 401),
        ("claim", "", {"Authorization": f"Bearer {TOKEN}-not"}, 403),
    ]
    for action, query, headers, status in refused:
        r = c.post(f"/hardware/{action}{query}", headers=headers)
        assert r.status_code == status, (action, query, r.text)
        assert holder() == f"session:{a}", (action, query)
    r = c.post(f"/hardware/run?session_id={a}", json=RUN, headers=hb)
    assert r.status_code == 403 and holder() == f"session:{a}"
    assert c.post(f"/sessions/{b}/hardware", headers=hb).status_code == 409 and holder() == f"session:{a}"
    assert c.post("/hardware/claim", headers=INSTRUCTOR).json()["holder"] == "instructor"  # the instructor can
    assert c.post(f"/hardware/claim?session_id={a}", headers=ha).status_code == 409
    assert c.post("/hardware/release", headers=INSTRUCTOR).json()["holder"] is None


def test_serve_binds_both_servers_to_localhost_by_default(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    import uvicorn

    from app import cli
    from app.console import process as console_process

    for name in Settings.model_fields:
        monkeypatch.delenv(f"MMLAB_{name.upper()}", raising=False)
    args = cli.build_parser().parse_args(["serve"])
    assert (args.host, args.port, args.viser_port) == (None, None, None)  # so the Settings defaults apply
    with pytest.raises(SystemExit) as done:
        cli.build_parser().parse_args(["serve", "--help"])
    assert done.value.code == 0 and "default 127.0.0.1" in capsys.readouterr().out

    seen: dict[str, Any] = {}
    real_process = console_process.ConsoleProcess

    class FakeServer:  # `serve` runs uvicorn.Server(config): record the config, start the lifespan, return
        def __init__(self, config: Any) -> None:
            self.config = config

        def run(self) -> None:
            seen["uvicorn"] = {"host": self.config.host, "port": self.config.port}
            with TestClient(self.config.app):  # the lifespan starts the console (and its viser) as `serve` would
                seen["viser_port"] = self.config.app.state.viser_port

    def console_on_any_port(manager: Any, host: str, port: int, **kwargs: Any) -> Any:
        seen["viser"] = {"host": host, "port": port}
        return real_process(manager, host, 0, **kwargs)

    monkeypatch.setattr(logging, "basicConfig", lambda **kwargs: None)  # leave the test run's logging alone
    monkeypatch.setattr(uvicorn, "Server", FakeServer)
    monkeypatch.setattr(console_process, "ConsoleProcess", console_on_any_port)
    monkeypatch.setenv("MMLAB_INSTRUCTOR_TOKEN", TOKEN)
    assert cli.main(["serve", "--data", str(tmp_path)]) == 0
    assert seen["uvicorn"]["host"] == "127.0.0.1" and seen["uvicorn"]["port"] == 8000
    assert seen["viser"]["host"] == "127.0.0.1" and seen["viser"]["port"] == 8080 and seen["viser_port"] > 0
    assert TOKEN not in capsys.readouterr().out


def _every_route(c: TestClient) -> list[tuple[str, str]]:
    """(method, path template) of every operation in the OpenAPI schema, deletions last."""
    schema = c.get("/openapi.json").json()
    routes = [(m.upper(), p) for p, ops in schema["paths"].items() for m in ops]
    return sorted(routes, key=lambda r: r[0] == "DELETE")


def test_credentials_never_appear_in_any_answer_or_log(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """Every operation, called with the instructor token, a session secret and a wrong token that starts
    with the real one: no answer (body or headers) and no log line carries a token or another's secret."""
    caplog.set_level(logging.DEBUG)
    answers: list[str] = []
    with TestClient(create_app(Settings(data_dir=tmp_path, viser_port=0, instructor_token=TOKEN))) as c:
        created = c.post("/sessions", headers=INSTRUCTOR)
        sid, secret = created.json()["id"], created.json()["secret"]
        other = c.post("/sessions").json()
        run_id = c.post("/scenarios/run", json=RUN).json()["run_id"]
        job_id = c.post("/scenarios/run?background=true", json=RUN).json()["job_id"]
        sweep_id = c.post("/sweeps", json={"axis": "elbow", "points": 2, "rounds": 1, "duration": 0.05}).json()["sweep_id"]
        ids = {"session_id": sid, "run_id": run_id, "job_id": job_id, "sweep_id": sweep_id, "axis": "waist",
               "name": "v1_arm_vertical", "index": 1}
        bodies: dict[str, Any] = {"/gains": {"waist": {"kp": 1.0}}, "/speed": {"speed": 2.0}, "/advance": {"seconds": 0.1},
                                  "/controller": {"kind": "pd"}, "/sensor": {"kind": "ideal"}, "/scenario": RUN,
                                  "/scenarios/run": RUN, "/hardware/run": RUN, "/sweeps": {"axis": "elbow", "points": 2,
                                                                                           "rounds": 1, "duration": 0.05}}
        routes = _every_route(c)
        assert len(routes) >= 35
        for method, template in routes:
            path = template.format(**ids)
            body = next((v for k, v in bodies.items() if template.endswith(k)), None)
            anonymous = c.request(method, path, json=body).status_code
            for headers in (INSTRUCTOR, {"X-Session-Secret": secret}, {"Authorization": f"Bearer {TOKEN}x"},
                            {"X-Session-Secret": f"{other['secret']}, {secret}"}):
                r = c.request(method, path, json=body, headers=headers)
                assert r.status_code < 500, (method, path, r.text)
                if headers.get("Authorization", "").endswith("x") and anonymous in (401, 403):
                    assert r.status_code == 403, (method, path, r.text)  # a route that asks for credentials refuses it
                answers.append(f"{method} {path} {r.status_code} {r.headers} {r.text}")
        answers += [c.get(p).text for p in ("/", "/docs", "/openapi.json", "/static/style.css")]
    blob = "\n".join(answers)
    assert TOKEN not in blob and secret not in blob and other["secret"] not in blob
    logs = caplog.text + "".join(f"{rec.getMessage()} {rec.args}" for rec in caplog.records)
    assert TOKEN not in logs and secret not in logs and other["secret"] not in logs


# ----- near misses: a credential extended, truncated or with its case changed opens nothing --------------
def near_misses(credential: str) -> dict[str, str]:
    """The real credential with one character more, one less, and every letter's case swapped."""
    out = {"extended": credential + "x", "truncated": credential[:-1], "case-changed": credential.swapcase()}
    assert credential not in out.values()
    return out


SESSION_ROUTES: list[tuple[str, str, dict[str, Any] | None]] = [*ACTIONS, *MORE_ACTIONS,
                                                                ("GET", "/hardware", None), ("POST", "/hardware", None),
                                                                ("DELETE", "/hardware", None), ("POST", "/hardware/estop", None),
                                                                ("POST", "/gains/from-sweep/none", None)]


@pytest.mark.parametrize("miss", ["extended", "truncated", "case-changed"])
def test_a_near_miss_of_the_secret_or_token_opens_no_session_route(client: TestClient, miss: str) -> None:
    """Every session route: the session's own secret altered -> 403 (a secret, not the right one), the
    instructor token altered -> 403 (not valid); the session is left as it was."""
    sid, secret = session(client)
    live = client.app.state.manager.get(sid)
    bad_secret, bad_token = near_misses(secret)[miss], near_misses(TOKEN)[miss]
    for method, suffix, body in SESSION_ROUTES:
        version = live.version
        r = client.request(method, f"/sessions/{sid}{suffix}", json=body, headers={"X-Session-Secret": bad_secret})
        assert r.status_code == 403 and "does not open" in r.json()["detail"], (method, suffix, r.text)
        r = client.request(method, f"/sessions/{sid}{suffix}", json=body, headers={"Authorization": f"Bearer {bad_token}"})
        assert r.status_code == 403 and "not valid" in r.json()["detail"], (method, suffix, r.text)
        assert live.version == version and client.app.state.manager.get(sid) is live, (method, suffix)
    assert client.get(f"/sessions/{sid}", headers={"X-Session-Secret": secret}).status_code == 200  # the real one does


@pytest.mark.parametrize("miss", ["extended", "truncated", "case-changed"])
def test_a_near_miss_opens_no_listing_and_no_instructor_route(client: TestClient, miss: str) -> None:
    sid, secret = session(client)
    run_id = client.post("/scenarios/run", json=RUN).json()["run_id"]
    bad_secret, bad_token = near_misses(secret)[miss], near_misses(TOKEN)[miss]
    r = client.get("/sessions", headers={"X-Session-Secret": bad_secret})
    assert r.status_code == 200 and r.json() == []  # a secret that opens nothing lists nothing
    assert [s["id"] for s in client.get("/sessions", headers={"X-Session-Secret": secret}).json()] == [sid]
    r = client.get("/sessions", headers={"Authorization": f"Bearer {bad_token}"})
    assert r.status_code == 403 and "not valid" in r.json()["detail"]
    r = client.delete(f"/runs/{run_id}", headers={"Authorization": f"Bearer {bad_token}"})
    assert r.status_code == 403 and "not valid" in r.json()["detail"]
    r = client.delete(f"/runs/{run_id}", headers={"X-Session-Secret": bad_secret})
    assert r.status_code == 403 and "instructor" in r.json()["detail"]
    assert client.get(f"/runs/{run_id}").status_code == 200


@pytest.mark.parametrize("miss", ["extended", "truncated", "case-changed"])
def test_a_near_miss_opens_no_robot_route(robots: TestClient, miss: str) -> None:
    """The robots' own routes, by session (``?session_id=``) and for the instructor: 403 each, the robots stay free."""
    c = robots
    sid, secret = session(c)
    bad_secret, bad_token = near_misses(secret)[miss], near_misses(TOKEN)[miss]
    for action in ("claim", "release", "stop", "run"):
        body = RUN if action == "run" else None
        r = c.post(f"/hardware/{action}?session_id={sid}", json=body, headers={"X-Session-Secret": bad_secret})
        assert r.status_code == 403, (action, r.text)
        r = c.post(f"/hardware/{action}?session_id={sid}", json=body, headers={"Authorization": f"Bearer {bad_token}"})
        assert r.status_code == 403 and "not valid" in r.json()["detail"], (action, r.text)
    for action in ("claim", "release", "estop"):
        r = c.post(f"/hardware/{action}", headers={"Authorization": f"Bearer {bad_token}"})
        assert r.status_code == 403 and "not valid" in r.json()["detail"], (action, r.text)
    assert c.get("/hardware").json()["holder"] is None

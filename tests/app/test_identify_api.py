"""Identification over REST: a session's stored runs and uploaded CSVs identified as a job, the report and
the params overlay, and the refusals of bad input (each naming what is wrong).

The truth is the params file's numbers (annex A.1: m2 0.633 kg, m3 1.300 kg, friction 0.42 N*m*s/rad;
base Cv 12 N*s/m), typed here independently of the code; the logs are simulated with 3-count encoders."""

from __future__ import annotations

import io
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import yaml
from fastapi.testclient import TestClient

from app.server import create_app
from app.settings import Settings
from experiments.shipped_scenarios import load_named
from sim.scenario import Scenario
from sim.simulation import run_scenario
from sim.trace import Trace

TOKEN = "instructor-test-token-0123"
M2, M3, FRICTION, CV = 0.633, 1.300, 0.42, 12.0


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path_factory.mktemp("identify"), instructor_token=TOKEN, console=False,
                        max_sessions_per_client=100)
    with TestClient(create_app(settings)) as c:
        yield c


@pytest.fixture(scope="module")
def excitation_trace() -> Trace:
    sc = load_named("identify_arm_excitation")
    sc = sc.model_copy(update={"timing": sc.timing.model_copy(update={"duration": 10.0})})
    trace = run_scenario(sc)
    assert trace.status == "finished"
    return trace


def base_forward_csv(duration: float = 6.0, nan_row: int | None = None, drop: str | None = None) -> str:
    """A plain CSV (t, positions, wheel torques) of the base driven forwards and back by PD on a Fourier
    reference (a one-way constant-torque run cannot tell viscous from Coulomb friction: docs/identification.md)."""
    sc = Scenario.model_validate({
        "name": "forward", "model": "base",
        "controller": {"kind": "pd", "gains": {"base_linear": {"kp": 40.0, "kd": 68.0}, "base_angular": {"kp": 0.0, "kd": 0.0}}},
        "reference": {"base_linear": {"kind": "fourier", "period": 3.0, "sine": [0.3, 0.1], "cosine": [0.0, 0.05]}},
        "sensor": {"kind": "encoder", "noise_counts": 3, "seed": 11},
        "timing": {"duration": duration, "control": "discrete", "rate_hz": 1000.0}})
    names, table = run_scenario(sc).columns()
    col = {n: table[:, i] for i, n in enumerate(names)}
    out = {"t": col["t"], "base_linear": col["meas_base_linear"], "base_angular": col["meas_base_angular"],
           "tau_r": col["u_tau_r"], "tau_l": col["u_tau_l"]}
    if drop:
        out.pop(drop)
    data = np.column_stack(list(out.values()))
    if nan_row is not None:
        data[nan_row, 1] = np.nan
    buf = io.StringIO()
    np.savetxt(buf, data, delimiter=",", header=",".join(out), comments="", fmt="%.9g")
    return buf.getvalue()


def new_session(client: TestClient) -> tuple[str, dict[str, str]]:
    r = client.post("/sessions")
    assert r.status_code == 201, r.text
    return r.json()["id"], {"X-Session-Secret": r.json()["secret"]}


def finished(client: TestClient, url: str, timeout: float = 60.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        view = client.get(url).json()
        if view["status"] not in ("queued", "running"):
            return view
        time.sleep(0.05)
    raise AssertionError(f"{url} did not finish")


@pytest.fixture(scope="module")
def session_run(client: TestClient, excitation_trace: Trace) -> tuple[str, dict[str, str], str]:
    session_id, secret = new_session(client)
    run_id = client.app.state.store.add(excitation_trace, session_id, [])
    return session_id, secret, run_id


@pytest.fixture(scope="module")
def identified(client: TestClient, session_run: tuple[str, dict[str, str], str]) -> dict[str, Any]:
    session_id, secret, run_id = session_run
    r = client.post("/identify", json={"session_id": session_id, "runs": [run_id]}, headers=secret)
    assert r.status_code == 202, r.text
    assert r.headers["Location"] == r.json()["status_url"] == f"/identify/{r.json()['job_id']}"
    return finished(client, r.json()["status_url"])


def test_a_sessions_run_is_identified_as_a_job(client: TestClient, identified: dict[str, Any]) -> None:
    assert identified["status"] == "done", identified["error"]
    result = identified["result"]
    est = {p["name"]: p for p in result["identification"]["parameters"]}
    assert abs(est["arm.m2"]["value"] - M2) / M2 < 0.05 and est["arm.m2"]["std_error"] > 0
    assert abs(est["arm.m3"]["value"] - M3) / M3 < 0.05 and est["arm.m3"]["std_error"] > 0
    for joint in ("waist", "shoulder", "elbow"):
        assert abs(est[f"friction_{joint}"]["value"] - FRICTION) / FRICTION < 0.10
    # a simulated run of the session: its truth is the run's robot (the params file), put beside the estimate
    assert est["arm.m2"]["truth"] == pytest.approx(M2)
    # the waist rod lies on its axis: said so, never given a number
    assert est["arm.m1"]["value"] is None and not est["arm.m1"]["identifiable"]
    assert "arm.m1" in result["not_identifiable"]
    assert result["condition_number"] >= 1.0 and np.isfinite(result["condition_number"])
    assert "| arm.m2 |" in result["report_md"] and "not identifiable" in result["report_md"]
    job = client.get(f"/jobs/{identified['id']}").json()  # the server's own queue
    assert job["status"] == "done" and job["result_url"] == f"/identify/{identified['id']}"


def test_params_overlay_downloads_and_is_a_model(client: TestClient, identified: dict[str, Any]) -> None:
    r = client.get(identified["result"]["params_url"])
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/yaml")
    overlay = yaml.safe_load(r.text)
    assert abs(overlay["arm.m2"] - M2) / M2 < 0.05 and "arm.m1" not in overlay
    sc = load_named("identify_arm_excitation").model_dump()
    sc["controller"]["model_params"] = overlay
    assert Scenario.model_validate(sc).controller.model_params == overlay  # accepted as the CTP's model


def test_uploaded_csv_is_identified(client: TestClient) -> None:
    r = client.post("/identify", json={"csv": [{"name": "forward.csv", "text": base_forward_csv()}]})
    assert r.status_code == 202, r.text
    view = finished(client, r.json()["status_url"])
    assert view["status"] == "done", view["error"]
    est = {p["name"]: p for p in view["result"]["identification"]["parameters"]}
    assert abs(est["base.linear_friction"]["value"] - CV) / CV < 0.05
    assert est["base.linear_friction"]["truth"] is None  # an upload's truth is unknown
    # a forward run never turns: the angular pair is reported as such
    assert est["base.angular_friction"]["value"] is None and "not identifiable" in est["base.angular_friction"]["note"]


@pytest.mark.parametrize(("body", "status", "words"), [
    ({}, 422, "runs"),
    ({"runs": ["abc"]}, 422, "session_id"),
    ({"csv": [{"name": "x.csv", "text": base_forward_csv(drop="tau_l")}]}, 422, "tau_l"),
    ({"csv": [{"name": "x.csv", "text": base_forward_csv(duration=0.1)}]}, 422, "too short"),
    ({"csv": [{"name": "x.csv", "text": base_forward_csv(nan_row=50)}]}, 422, "NaN"),
    ({"csv": [{"name": "x.csv", "text": "t,base_linear\n"}]}, 422, "no data rows"),
    ({"csv": [{"name": "x.csv", "text": base_forward_csv()}], "cutoff_hz": -1.0}, 422, "cutoff_hz"),
])
def test_bad_logs_are_refused_naming_what_is_wrong(client: TestClient, body: dict[str, Any], status: int,
                                                    words: str) -> None:
    r = client.post("/identify", json=body)
    assert r.status_code == status, r.text
    assert words in r.text


def test_runs_must_be_the_callers_sessions(client: TestClient, session_run: tuple[str, dict[str, str], str]) -> None:
    session_id, secret, run_id = session_run
    other_id, other_secret = new_session(client)
    r = client.post("/identify", json={"session_id": other_id, "runs": [run_id]}, headers=other_secret)
    assert r.status_code == 403 and "runs.0" in r.json()["detail"] and run_id in r.json()["detail"]
    r = client.post("/identify", json={"session_id": session_id, "runs": [run_id]}, headers=other_secret)
    assert r.status_code == 403  # another session's secret
    r = client.post("/identify", json={"session_id": session_id, "runs": [run_id]})
    assert r.status_code == 401
    r = client.post("/identify", json={"session_id": session_id, "runs": ["nosuchrun"]}, headers=secret)
    assert r.status_code == 404 and "runs.0" in r.json()["detail"] and "nosuchrun" in r.json()["detail"]
    # the instructor may name any session's runs
    r = client.post("/identify", json={"session_id": other_id, "runs": [run_id]},
                    headers={"Authorization": f"Bearer {TOKEN}"})
    assert r.status_code == 202, r.text
    client.delete(f"/jobs/{r.json()['job_id']}", headers={"Authorization": f"Bearer {TOKEN}"})


def test_unknown_identification_is_404(client: TestClient) -> None:
    assert client.get("/identify/nosuchjob").status_code == 404
    assert client.get("/identify/nosuchjob/params.yaml").status_code == 404

"""Every rule the OpenAPI schema declares (``x-mmlab-rules``) is enforced by the server, and is the rule.

For each declared rule a request that the schema itself accepts (checked with a JSON Schema validator
against the served ``/openapi.json``) but that breaks the rule: the declared check says it breaks, and the
server answers 422 naming one of the rule's fields. A rule without such a request here fails the test, as
does a request the schema already refuses (it would test the schema, not the rule).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import jsonschema
import pytest
from fastapi.testclient import TestClient

from app.api.declared_rules import RULES, request_honours
from app.server import create_app
from app.settings import Settings

TOKEN = "instructor-declared-rules-5150"
SESSION = "{session_id}"
LAW_TYPO = "tau = kp*e +"
"""A law that does not parse (a dangling operator)."""
CSV_NOT_A_LOG = "when,where\n1,2\n"

BREAKING: dict[str, tuple[str, str, Any]] = {
    "disturbance-window": ("POST", "/sessions/{session_id}/disturbances",
                           {"kind": "axis", "axis": "waist", "magnitude": 1.0, "t0": 0.5, "t1": 0.2}),
    "reference-ramp-window": ("PUT", "/sessions/{session_id}/reference/{axis}", {"kind": "ramp", "t0": 2.0, "t1": 1.0}),
    "reference-waypoint-times": ("PUT", "/sessions/{session_id}/reference/{axis}",
                                 {"kind": "waypoints", "waypoints": [[1.0, 0.1], [0.5, 0.2]]}),
    "reference-fourier-pairs": ("PUT", "/sessions/{session_id}/reference/{axis}",
                                {"kind": "fourier", "sine": [0.05], "cosine": [0.05, 0.02]}),
    "timing-periods": ("POST", "/scenarios/run", {"model": "arm", "timing": {"duration": 3000.0, "rate_hz": 1000.0}}),
    "scenario-disturbances-in-run": ("POST", "/scenarios/run", {
        "model": "arm", "timing": {"duration": 1.0},
        "disturbances": [{"kind": "axis", "axis": "waist", "magnitude": 1.0, "t0": 2.0, "t1": 3.0}]}),
    "scenario-locked-at-rest": ("POST", "/scenarios/run", {"model": "arm", "locked": ["waist"],
                                                           "initial": {"velocities": {"waist": 1.0}}}),
    "scenario-joint-targets": ("POST", "/scenarios/run", {"model": "arm",
                                                          "reference": {"shoulder": {"kind": "step", "target": 10.0}}}),
    "scenario-law": ("POST", "/scenarios/run", {"model": "arm", "controller": {"kind": "custom", "law": LAW_TYPO}}),
    "scenario-params": ("POST", "/scenarios/run", {"model": "arm", "params": {"arm.m3": -1.0}}),
    "controller-law": ("PUT", "/sessions/{session_id}/controller", {"kind": "custom", "law": LAW_TYPO}),
    "sweep-ranges": ("POST", "/sweeps", {"axis": "shoulder", "kp_min": 100.0, "kp_max": 50.0}),
    "sweep-size": ("POST", "/sweeps", {"axis": "shoulder", "points": 100, "rounds": 5, "duration": 60.0}),
    "sweep-law": ("POST", "/sweeps", {"axis": "shoulder", "controller": "custom", "law": "tau = e"}),
    "identify-log-count": ("POST", "/identify", {"session_id": SESSION, "runs": ["r"] * 11,
                                                 "csv": [{"text": CSV_NOT_A_LOG}] * 10}),
    "identify-csv-log": ("POST", "/identify", {"csv": [{"text": CSV_NOT_A_LOG}]}),
    "display-name": ("PUT", "/sessions/{session_id}/name", {"name": "x" * 61}),
    "live-pulse-width": ("POST", "/sessions/{session_id}/disturbances",
                         {"kind": "axis", "axis": "waist", "magnitude": 1.0, "t0": 0.0, "t1": 301.0}),
    "live-timing": ("POST", "/sessions", {"scenario": {"timing": {"rate_hz": 10_000.0, "substeps": 2}}}),
    "live-timing-scenario": ("PUT", "/sessions/{session_id}/scenario",
                             {"timing": {"control": "continuous", "integrator": "ros2"}}),
    "live-reference-joint-range": ("PUT", "/sessions/{session_id}/reference/{axis}", {"kind": "step", "target": 10.0}),
    "lab-name": ("PUT", "/labs/{name}", {"name": "another-lab", "title": "A lab", "steps": [
        {"title": "Run", "text": "Press Run.", "check": {"kind": "finished"}}]}),
    "lab-step-law": ("PUT", "/labs/{name}", {"title": "A lab", "steps": [
        {"title": "Run", "text": "Press Run.", "setup": {"controller": "custom", "law": ""}, "check": {"kind": "finished"}}]}),
    "run-cpu-budget": ("POST", "/scenarios/run", {"model": "arm", "timing": {"duration": 600.0, "control": "continuous",
                                                                             "substeps": 10}}),
}
"""Rule id -> (method, path template, a body the schema accepts that breaks the rule)."""


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path_factory.mktemp("rules"), console=False, instructor_token=TOKEN,
                        max_sessions=50, max_sessions_per_client=50, job_cpu_s=5.0)
    with TestClient(create_app(settings)) as client:
        yield client


@pytest.fixture(scope="module")
def openapi(api: TestClient) -> dict[str, Any]:
    return api.get("/openapi.json").json()


def declared(openapi: dict[str, Any]) -> dict[str, list[str]]:
    """Rule id -> its fields, as the served schema declares them (components and operations)."""
    found: dict[str, list[str]] = {}
    places = list(openapi["components"]["schemas"].values())
    places += [op for ops in openapi["paths"].values() for op in ops.values()]
    for place in places:
        for entry in place.get("x-mmlab-rules", []):
            found[entry["id"]] = entry["fields"]
            assert entry["rule"] and entry["id"] in place.get("description", ""), entry["id"]
    return found


def body_schema(openapi: dict[str, Any], method: str, path: str) -> dict[str, Any]:
    schema = openapi["paths"][path][method.lower()]["requestBody"]["content"]["application/json"]["schema"]
    return {**schema, "components": openapi["components"]}


def test_every_rule_is_declared_and_has_a_breaking_request(openapi: dict[str, Any]) -> None:
    assert set(declared(openapi)) == {r.id for r in RULES} == set(BREAKING)


@pytest.mark.parametrize("rule_id", sorted(BREAKING))
def test_a_request_breaking_a_declared_rule_gets_422_naming_its_field(api: TestClient, openapi: dict[str, Any],
                                                                      rule_id: str) -> None:
    method, path, body = BREAKING[rule_id]
    session = api.post("/sessions").json()
    headers = {"X-Session-Secret": session["secret"], "Authorization": f"Bearer {TOKEN}"}
    body = _fill(body, session["id"])
    jsonschema.Draft202012Validator(body_schema(openapi, method, path)).validate(body)  # the schema accepts it
    path_parameters = {"axis": "waist", "name": "my-lab"}
    assert not request_honours(openapi, method, path, body, path_parameters)  # the declared check sees it broken
    url = path.replace("{session_id}", session["id"]).replace("{axis}", "waist").replace("{name}", "my-lab")
    r = api.request(method, url, json=body, headers=headers)
    assert r.status_code == 422, (rule_id, r.status_code, r.text)
    fields = declared(openapi)[rule_id]
    detail = r.json()["detail"]
    assert any(re.search(rf"(^|[^a-z_]){re.escape(f)}([^a-z_]|$)", detail) for f in fields), (rule_id, detail)


def test_the_same_requests_with_the_rule_met_pass_the_declared_checks(openapi: dict[str, Any]) -> None:
    """The checks are not always false: a request that meets the rules is honoured."""
    assert request_honours(openapi, "POST", "/sessions/{session_id}/disturbances",
                           {"kind": "axis", "axis": "waist", "magnitude": 1.0, "t0": 0.2, "t1": 0.5})
    assert request_honours(openapi, "POST", "/scenarios/run", {"model": "arm", "timing": {"duration": 2.0},
                                                               "reference": {"shoulder": {"kind": "step", "target": 0.5}}})
    assert request_honours(openapi, "POST", "/sweeps", {"axis": "shoulder", "kp_min": 50.0, "kp_max": 100.0})


def _fill(body: Any, session_id: str) -> Any:
    if isinstance(body, dict):
        return {k: _fill(v, session_id) for k, v in body.items()}
    if isinstance(body, list):
        return [_fill(v, session_id) for v in body]
    return session_id if body == SESSION else body

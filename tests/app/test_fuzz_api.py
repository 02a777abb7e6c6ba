"""The REST API fuzzed from its own OpenAPI schema (schemathesis, in-process ASGI).

Every operation gets positive cases (data the schema allows) and negative
cases (data it does not), sent with rotating credentials: the instructor
token, the secret of the session in the path, another session's secret,
none, or the random ones schemathesis makes up. Path ids are mostly real ones (a fresh session per
case, a stored run, a finished sweep, a queued job, a shipped scenario or
test) so the cases reach past 401/403/404 into the handlers. Each response
must not be a server error, must have a documented status and must match the
documented schema.

Work a case queues (a headless run answered 202, a sweep) is cancelled right
after its response has been checked: the fuzz checks answers, and a queue of
long computations would only compete for the machine's two cores. The server
runs without robots, so the /hardware routes answer their documented 404.
"""

from __future__ import annotations

import os
import time
from collections import Counter, defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, example, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import Case, GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.python.asgi import get_client, shutdown_lifespans
from schemathesis.specs.openapi.checks import response_schema_conformance, status_code_conformance

from app.server import create_app
from app.settings import Settings
from robot.model.axes import AXES

TOKEN = "fuzz-instructor-token-7f3c2a9d"
CHECKS = [not_a_server_error, status_code_conformance, response_schema_conformance]
MIN_CASES = 1000
DEFAULT_EXAMPLES = int(os.environ.get("MMLAB_FUZZ_EXAMPLES", "18"))
"""Cases per operation and generation mode (hypothesis stops earlier when an operation has fewer distinct inputs);
``MMLAB_FUZZ_EXAMPLES=200`` for a deeper run."""
EXAMPLES: dict[str, int] = {
    "POST /sessions/{session_id}/advance": 10,  # a case simulates up to 20 s of the default session
    "POST /sessions/{session_id}/tests/{name}": 10,
}
TINY_RUN = {"name": "fuzz-tiny", "model": "arm", "timing": {"duration": 0.05}}
REAL = "<real>"
"""Marks an explicit case's path id or secret to be replaced by a real one."""
SHORT_ARM = {"name": "fuzz-arm", "model": "arm", "controller": {"kind": "pd", "gains": {"shoulder": {"kp": 100.0, "kd": 5.0}}},
             "reference": {"shoulder": {"kind": "step", "target": 0.5, "t0": 0.1}}, "timing": {"duration": 0.5}}
STIFF_ARM = {**SHORT_ARM, "name": "fuzz-stiff", "controller": {"kind": "pd", "gains": {"shoulder": {"kp": 1e7, "kd": 1e7}}}}
CUSTOM_ARM = {**SHORT_ARM, "name": "fuzz-custom", "controller": {
    "kind": "custom", "law": "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + friction*qd",
    "gains": {"shoulder": {"kp": 100.0, "kd": 20.0}}}}
NAN_ARM = {**SHORT_ARM, "name": "fuzz-nan-law", "controller": {"kind": "custom", "law": "tau = sqrt(e - 10)"}}
"""A law whose torque is NaN from the first sample: its run ends ``diverged``, answered 200."""
TINY_LOG = "t,base_linear,base_angular,tau_r,tau_l\n" + "".join(
    f"{0.005 * k!r},{0.01 * (0.005 * k) ** 2!r},0.0,1.0,1.0\n" for k in range(250))
"""A log POST /identify accepts: 250 samples over 1.245 s of a base under 1 N*m on both wheels."""
EXPLICIT: dict[str, list[dict[str, Any]]] = {
    "POST /sessions/{session_id}/disturbances": [
        {"body": {"kind": "axis", "axis": "waist", "magnitude": 2.0, "t0": 0.0, "t1": 0.1}},
        {"body": {"kind": "body", "body": "elbow_link", "force": [0.0, 0.0, 3.0], "point": "com", "t0": 0.0, "t1": 0.2},
         "query": {"start_in": 0.5}},
    ],
    "PUT /sessions/{session_id}/gains": [{"body": {"waist": {"kp": 300.0, "kd": 30.0}, "elbow": {"kp": 1e7, "kd": 0.0}}}],
    "PUT /sessions/{session_id}/reference/{axis}": [{"body": {"kind": "waypoints", "waypoints": [[0.5, 0.0], [1.5, 0.4]]}}],
    "PUT /sessions/{session_id}/scenario": [{"body": SHORT_ARM}],
    "POST /sessions/{session_id}/advance": [{"body": {"seconds": 0.3}}],
    "POST /sessions": [{"body": {"scenario": SHORT_ARM}}, {"body": {"test": "v6_base_turn"}}],
    "POST /scenarios/run": [{"body": SHORT_ARM}, {"body": STIFF_ARM}, {"body": CUSTOM_ARM}, {"body": NAN_ARM}],
    "PUT /sessions/{session_id}/controller": [{"body": {"kind": "custom", "law": "tau = kp*e + kd*de + G(q)"}}],
    "POST /identify": [{"body": {"csv": [{"name": "tiny.csv", "text": TINY_LOG}]}}],
}
"""Valid requests every positive run includes, so the handlers' success paths are fuzzed too."""
TINY_SWEEP = {"axis": "elbow", "points": 2, "rounds": 1, "duration": 0.05}
NO_SUCCESS_EXPECTED = {"POST /sweeps/{sweep_id}/resume", "PUT /labs/{name}", "POST /class/push", "DELETE /jobs/{job_id}"}
"""Besides the robots' routes (this server has none): only a sweep cut short resumes; a whole lab or a push
(instructor only, one of two fields) is not made up at random; a job is cancelled only with its own secret
while it still runs. Their successes: tests/app/test_labs.py, tests/app/test_classroom.py and
tests/app/test_fair_share.py."""
SUPPRESSED = [HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large]


@dataclass
class Lab:
    """The app under test, a client for set-up requests, and what the cases met."""

    app: Any
    schema: Any
    client: Any
    sweep_id: str
    identify_id: str
    statuses: Counter[tuple[str, int]] = field(default_factory=Counter)
    seconds: defaultdict[str, float] = field(default_factory=lambda: defaultdict(float))
    explicit_ok: int = 0

    @property
    def state(self) -> Any:
        return self.app.state

    @property
    def cases(self) -> int:
        return sum(self.statuses.values())

    def run_id(self) -> str:
        """A stored run (a new tiny one when an instructor case deleted them all)."""
        runs = self.state.store.list(None, 1)
        if runs:
            return runs[0].id
        return self.client.post("/scenarios/run", json=TINY_RUN).json()["run_id"]

    def job_id(self, index: int) -> str:
        """A job: the set-up sweep, or a headless run queued as a job (finished by now, or soon)."""
        if index % 2:
            return self.sweep_id
        return self.client.post("/scenarios/run?background=true", json=TINY_RUN).json()["job_id"]


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Lab]:
    options = Settings(data_dir=tmp_path_factory.mktemp("fuzz"), console=False, instructor_token=TOKEN,
                       max_sessions=500, max_sessions_per_client=500, max_jobs_per_client=1000, sync_timeout=1.0)
    app = create_app(options)
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)  # starts the app's lifespan, kept until shutdown
    try:
        client = get_client(app)
        sweep_id = client.post("/sweeps", json=TINY_SWEEP).json()["sweep_id"]
        deadline = time.monotonic() + 120.0
        while (state := client.get(f"/sweeps/{sweep_id}").json())["status"] != "done":
            assert state["status"] in ("queued", "running"), f"the set-up sweep ended {state}"
            assert time.monotonic() < deadline, f"the set-up sweep did not finish: {state}"
            time.sleep(0.05)
        client.post("/scenarios/run", json=TINY_RUN)
        identify_id = client.post("/identify", json={"csv": [{"name": "tiny.csv", "text": TINY_LOG}]}).json()["job_id"]
        while client.get(f"/identify/{identify_id}").json()["status"] in ("queued", "running"):
            assert time.monotonic() < deadline, "the set-up identification did not finish"
            time.sleep(0.05)
        yield Lab(app, schema, client, sweep_id, identify_id)
    finally:
        shutdown_lifespans()


# ----- one case -------------------------------------------------------------------------
def _aim(lab: Lab, case: Case, index: int) -> list[str]:
    """Point 3 cases in 4 (and explicit ones) at real ids and set the credentials; returns the sessions to close."""
    manager = lab.state.manager
    own, stranger = manager.create(owner="fuzz"), manager.create(owner="fuzz")
    explicit = (case.headers or {}).get("X-Session-Secret") == REAL
    if explicit:
        case.headers = {"X-Session-Secret": own.secret}
    if explicit or index % 4 != 3:
        path = case.path_parameters if case.path_parameters is not None else {}
        query = case.query if isinstance(case.query, dict) else {}
        if "session_id" in path:
            path["session_id"] = own.id
        if "session_id" in query and case.operation.path.startswith("/hardware"):
            query["session_id"] = own.id
        if "run_id" in path:
            path["run_id"] = lab.run_id()
        if "job_id" in path:
            path["job_id"] = lab.identify_id if case.operation.path.startswith("/identify") else lab.job_id(index)
        if "sweep_id" in path:
            path["sweep_id"] = lab.sweep_id
        if "axis" in path:
            path["axis"] = AXES["mobile_manipulator"][index % 5]
        if "name" in path:
            path["name"] = ("v4_base_forward" if case.operation.path.endswith("/tests/{name}") else
                            "trust-the-model" if "/labs/" in case.operation.path else "v1_arm_vertical")
        if "index" in path:
            path["index"] = 1 + index % 4
    credentials = [{"Authorization": f"Bearer {TOKEN}"}, {"X-Session-Secret": own.secret}, {},
                   {"X-Session-Secret": stranger.secret}, None]
    chosen = None if explicit else credentials[index % len(credentials)]
    if chosen is not None:  # else: keep the credentials schemathesis made up
        headers = {k: v for k, v in (case.headers or {}).items() if k.lower() not in ("authorization", "x-session-secret")}
        case.headers = {**headers, **chosen}
    return [own.id, stranger.id]


def _settle(lab: Lab, response: Any, sessions: list[str]) -> None:
    """Cancel the work a case queued and close the sessions it used or created."""
    if response is not None and response.status_code == 202:
        body = response.json()
        job = lab.state.jobs.get(body.get("job_id") or body.get("sweep_id") or "")
        if job is not None:
            job.cancel.set()
            assert job.done.wait(30.0), f"job {job.id} ignored its cancellation"
    if response is not None and response.status_code == 201 and "id" in response.json():
        sessions.append(response.json()["id"])
    for sid in sessions:
        session = lab.state.manager.get(sid)
        if session is not None:
            session.pause()
            lab.state.manager.delete(sid)


def _explicit(operation: Any) -> list[Case]:
    """The operation's EXPLICIT requests as cases (path ids and the secret filled in by ``_aim``)."""
    names = [p["name"] for p in operation.definition.raw.get("parameters", []) if p.get("in") == "path"]
    return [operation.Case(path_parameters={name: REAL for name in names}, headers={"X-Session-Secret": REAL},
                           media_type="application/json", **request)
            for request in EXPLICIT.get(operation.label, [])]


def _fuzz(lab: Lab, operation: Any, mode: GenerationMode, examples: int) -> None:
    @settings(max_examples=examples, derandomize=True, deadline=None, database=None, suppress_health_check=SUPPRESSED)
    @given(case=operation.as_strategy(generation_mode=mode))
    def run(case: Case) -> None:
        explicit = (case.headers or {}).get("X-Session-Secret") == REAL
        sessions = _aim(lab, case, lab.cases)
        response = None
        started = time.perf_counter()
        try:
            response = case.call()
            lab.statuses[(operation.label, response.status_code)] += 1
            case.validate_response(response, checks=CHECKS)
            if explicit:
                assert response.status_code < 300, response.text
                lab.explicit_ok += 1
        finally:
            _settle(lab, response, sessions)
            lab.seconds[operation.label] += time.perf_counter() - started

    if mode is GenerationMode.POSITIVE:
        for case in _explicit(operation):
            run = example(case=case)(run)
    run()


def _has_inputs(operation: Any) -> bool:
    """Whether a negative case can break something (a parameter, a body, or credentials)."""
    definition = operation.definition.raw
    return any(definition.get(key) for key in ("parameters", "requestBody", "security"))


def test_fuzz_every_operation(lab: Lab) -> None:
    started = time.perf_counter()
    operations = [result.ok() for result in lab.schema.get_all_operations()]
    failures: list[str] = []
    nothing_to_break: set[str] = set()
    for operation in operations:
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            try:
                _fuzz(lab, operation, mode, EXAMPLES.get(operation.label, DEFAULT_EXAMPLES))
            except Unsatisfiable:
                if mode is GenerationMode.POSITIVE:
                    raise
                nothing_to_break.add(operation.label)
            except (Exception, BaseExceptionGroup) as exc:
                inner = "; ".join(f"{type(e).__name__}: {e}" for e in getattr(exc, "exceptions", ()))
                failures.append(f"{operation.label} [{mode.value}]: {type(exc).__name__}: {str(exc)[:3000]}"
                                + (f" ({inner[:3000]})" if inner else ""))
    elapsed = time.perf_counter() - started
    print(f"\n{lab.cases} cases in {elapsed:.1f} s over {len(operations)} operations")
    for label, seconds in sorted(lab.seconds.items(), key=lambda kv: -kv[1])[:8]:
        print(f"  {seconds:6.2f} s  {label}")
    for (label, status), n in sorted(lab.statuses.items()):
        print(f"  {label}: {status} x {n}")
    assert not failures, "\n\n".join(failures)
    assert lab.cases >= MIN_CASES
    labels = {op.label for op in operations}
    assert len(labels) >= 35 and {label for label, _ in lab.statuses} == labels
    assert nothing_to_break == {op.label for op in operations if not _has_inputs(op)}
    assert lab.explicit_ok == sum(len(v) for v in EXPLICIT.values()), lab.explicit_ok
    answered = {label for (label, status) in lab.statuses if status < 300}
    allowed = {op.label for op in operations if "/hardware" in op.path} | NO_SUCCESS_EXPECTED
    assert labels - answered <= allowed, sorted(labels - answered - allowed)


def test_the_checks_catch_broken_answers(lab: Lab) -> None:
    """The checks above can fail: an undocumented status, a body off the schema and a 500 are all caught."""
    operation = next(r.ok() for r in lab.schema.get_all_operations() if r.ok().label == "GET /health")
    case = operation.Case()
    good = case.call()
    case.validate_response(good, checks=CHECKS)
    broken = [(418, good.content), (200, b'{"status": 1}'), (500, b'{"detail": "boom"}')]
    for status, content in broken:
        response = schemathesis.Response(status_code=status, headers={"content-type": ["application/json"]}, content=content,
                                         request=good.request, elapsed=good.elapsed, verify=True)
        with pytest.raises((AssertionError, BaseExceptionGroup)):
            case.validate_response(response, checks=CHECKS)


@pytest.fixture
def fresh(tmp_path: Any) -> Iterator[Any]:
    """A server of its own (the fuzz's may have been shut down by an instructor case)."""
    from fastapi.testclient import TestClient

    options = Settings(data_dir=tmp_path, console=False, instructor_token=TOKEN)
    with TestClient(create_app(options)) as client:
        yield client


def test_escape_attempts_are_refused_on_every_route_that_takes_a_law(fresh: Any) -> None:
    """Every escape attempt of the language's suite, through each route a law comes in by: 422 naming the field
    and the problem, never compiled; the server and the session then take a good law as before."""
    from tests.sim.test_custom_law_escape import ATTACKS

    client = fresh
    own = client.post("/sessions").json()
    session = {"X-Session-Secret": own["secret"]}
    instructor = {"Authorization": f"Bearer {TOKEN}"}

    def routes(law: str) -> list[tuple[str, str, dict[str, Any], dict[str, str], str]]:
        arm = {**SHORT_ARM, "controller": {"kind": "custom", "law": law}}
        step = {"title": "S", "text": "T", "setup": {"controller": "custom", "law": law},
                "check": {"kind": "finished"}}
        return [("PUT", f"/sessions/{own['id']}/controller", {"kind": "custom", "law": law}, session, "law"),
                ("POST", "/scenarios/run", arm, {}, "controller.law"),
                ("POST", "/sessions", {"scenario": arm}, {}, "controller.law"),
                ("POST", "/sweeps", {**TINY_SWEEP, "controller": "custom", "law": law}, {}, "law"),
                ("PUT", "/labs/escape", {"title": "Escape", "steps": [step]}, instructor, "steps.0.setup")]

    pending = client.app.state.jobs.pending()
    refused = 0
    for law, problem in ATTACKS:
        for method, path, body, headers, field_name in routes(law):
            r = client.request(method, path, json=body, headers=headers)
            detail = r.json().get("detail", "")
            assert r.status_code == 422, (method, path, law[:60], r.status_code, detail[:200])
            assert field_name in detail and (problem in detail or "at most 4000 characters" in detail), \
                (method, path, law[:60], detail[:300])
            refused += 1
    assert refused == 5 * len(ATTACKS)
    assert client.app.state.jobs.pending() == pending  # nothing queued
    assert client.get("/health").status_code == 200
    good = client.put(f"/sessions/{own['id']}/controller", json={"kind": "custom", "law": "tau = kp*e + kd*de"},
                          headers=session)
    assert good.status_code == 200, good.text
    client.delete(f"/sessions/{own['id']}", headers=session)

"""The freeze on every route that changes a student's state, read from the OpenAPI paths (the robots' routes
included): each operation that is not a read is classified here, and every one classified as a change answers
a student 423 while the class is frozen, on a server with (emulated) robots."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.server import create_app
from app.settings import Settings
from robot.hardware.safety import SafetyLimits
from sim.plants.lab_robots import LabRobots
from tests.app.test_class_freeze import CHANGES

TOKEN = "freeze-coverage-instructor-token"
INSTRUCTOR = {"Authorization": f"Bearer {TOKEN}"}
SHORT = {"name": "frozen-hw", "model": "arm", "timing": {"duration": 1.0, "rate_hz": 25.0}}
HARDWARE_CHANGES: list[tuple[str, str, dict[str, Any] | None]] = [
    ("POST", "/hardware/claim?session_id={sid}", None),
    ("POST", "/hardware/release?session_id={sid}", None),
    ("POST", "/hardware/run?session_id={sid}", SHORT),
]
"""The robots' routes that change what a student's session drives."""
OPEN_WHILE_FROZEN = {
    ("POST", "/sessions"): "opening a new session of one's own (it starts frozen like the others)",
    ("DELETE", "/sessions/{session_id}"): "leaving one's session",
    ("POST", "/sessions/{session_id}/hardware/estop"): "the emergency stop",
    ("POST", "/hardware/estop"): "the emergency stop",
    ("POST", "/hardware/stop"): "stopping the robots (safety)",
    ("POST", "/scenarios/run"): "a headless run changes no session",
    ("DELETE", "/jobs/{job_id}"): "cancelling one's own job",
    ("POST", "/identify"): "an identification changes no session",
    ("POST", "/sweeps"): "a gain sweep changes no session (applying its gains does: frozen)",
    ("POST", "/sweeps/{sweep_id}/resume"): "resuming a sweep changes no session",
    ("PUT", "/sessions/{session_id}/name"): "the student's display name changes no control",
}
"""Operations a student may still call while frozen, and why."""
INSTRUCTOR_ONLY = {("DELETE", "/runs/{run_id}"), ("PUT", "/labs/{name}"), ("POST", "/class/push"),
                   ("POST", "/class/freeze"), ("PUT", "/class/names/{session_id}")}
"""Operations only the instructor may call (a student gets 401/403 frozen or not)."""


def _template(method: str, path: str) -> tuple[str, str]:
    """The OpenAPI operation a concrete request of the tables names."""
    parts = path.split("?")[0].strip("/").split("/")
    names = {"sessions": "session_id", "tests": "name", "labs": "name", "steps": "index", "from-sweep": "sweep_id",
             "reference": "axis"}
    out = []
    for i, part in enumerate(parts):
        before = parts[i - 1] if i else ""
        out.append("{" + names[before] + "}" if before in names and part not in ("hardware",) else part)
    return method, "/" + "/".join(out)


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    service = LabRobots("emulated", limits=SafetyLimits(late_periods=50))
    settings = Settings(data_dir=Path(tmp_path_factory.mktemp("freeze")), viser_port=0, instructor_token=TOKEN,
                        console=False, max_sessions_per_client=100)
    with TestClient(create_app(settings, hardware=service)) as c:
        yield c


def test_every_operation_that_is_not_a_read_is_classified(client: TestClient) -> None:
    operations = {(m.upper(), p) for p, ops in client.app.openapi()["paths"].items() for m in ops
                  if m.upper() not in ("GET", "HEAD")}
    assert ("POST", "/hardware/run") in operations  # the robots' routes are there
    changes = {_template(m, p) for m, p, _ in [*CHANGES, *HARDWARE_CHANGES]}
    assert changes <= operations, changes - operations
    classified = changes | set(OPEN_WHILE_FROZEN) | INSTRUCTOR_ONLY
    assert operations - classified == set(), "classify these: frozen, open while frozen or instructor only"


def test_every_change_is_refused_to_a_student_while_frozen(client: TestClient) -> None:
    r = client.post("/sessions")
    sid, h = r.json()["id"], {"X-Session-Secret": r.json()["secret"]}
    assert client.post("/class/freeze", json={"frozen": True}, headers=INSTRUCTOR).status_code == 200
    try:
        for method, path, body in [*CHANGES, *HARDWARE_CHANGES]:
            answer = client.request(method, path.format(sid=sid), json=body, headers=h)
            assert answer.status_code == 423, (method, path, answer.status_code, answer.text)
            assert "frozen by the instructor" in answer.json()["detail"]
    finally:
        assert client.post("/class/freeze", json={"frozen": False}, headers=INSTRUCTOR).status_code == 200
    # unfrozen, the same student's robot routes act (the answer that must pass)
    assert client.post(f"/hardware/claim?session_id={sid}", headers=h).status_code == 200
    assert client.post(f"/hardware/release?session_id={sid}", headers=h).status_code == 200

"""The instructor's freeze holds on every REST path that changes a student's session: 423 naming the
freeze, the session untouched; reading stays allowed, the instructor's own calls still act, and
everything acts again once the class is unfrozen."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tests.app.test_api import INSTRUCTOR, lab, new_session

SCENARIO = {"name": "frozen-arm", "model": "arm", "controller": {"kind": "pd", "gains": {"shoulder": {"kp": 100, "kd": 5}}},
            "reference": {"shoulder": {"kind": "step", "target": 0.5}}, "timing": {"duration": 5}}
CHANGES: list[tuple[str, str, dict[str, Any] | None]] = [
    ("PUT", "/sessions/{sid}/controller", {"kind": "ctp_decoupled"}),
    ("PUT", "/sessions/{sid}/gains", {"shoulder": {"kp": 150, "kd": 9}}),
    ("PUT", "/sessions/{sid}/reference/waist", {"kind": "step", "target": 0.8, "t0": 1.0}),
    ("PUT", "/sessions/{sid}/sensor", {"kind": "encoder", "noise_counts": 3}),
    ("PUT", "/sessions/{sid}/speed", {"speed": 2}),
    ("POST", "/sessions/{sid}/disturbances", {"kind": "axis", "axis": "elbow", "magnitude": 2.0, "t0": 0, "t1": 0.1}),
    ("POST", "/sessions/{sid}/run", None),
    ("POST", "/sessions/{sid}/pause", None),
    ("POST", "/sessions/{sid}/advance", {"seconds": 0.5}),
    ("POST", "/sessions/{sid}/reset", None),
    ("POST", "/sessions/{sid}/tests/v4_base_forward", None),
    ("PUT", "/sessions/{sid}/scenario", SCENARIO),
    ("PUT", "/sessions/{sid}/base-model", {"base_model": "slip"}),
    ("POST", "/sessions/{sid}/labs/trust-the-model/steps/1/setup", None),
    ("POST", "/sessions/{sid}/labs/trust-the-model/steps/1/check", None),
    ("POST", "/sessions/{sid}/gains/from-sweep/no-such-sweep", None),
    ("POST", "/sessions/{sid}/hardware", None),
    ("DELETE", "/sessions/{sid}/hardware", None),
]
ALLOWED_WHILE_FROZEN = {("DELETE", "/sessions/{session_id}"), ("POST", "/sessions/{session_id}/hardware/estop"),
                        ("PUT", "/sessions/{session_id}/name")}  # a display name changes no control
"""Leaving one's session and the emergency stop stay open to everyone."""


def _matches(route: tuple[str, str], method: str, path: str) -> bool:
    if method != route[0]:
        return False
    concrete = path.replace("{sid}", "S").strip("/").split("/")
    template = route[1].strip("/").split("/")
    return len(concrete) == len(template) and all(t.startswith("{") or t == c for t, c in zip(template, concrete, strict=True))


def _state(client: Any, sid: str, h: dict[str, str]) -> tuple[Any, ...]:
    view = client.get(f"/sessions/{sid}", headers=h).json()
    return (view["version"], view["status"], view["t"], view["controller"], view["speed"], view["scenario"])


def test_every_change_is_refused_while_frozen_and_reading_stays(tmp_path: Path) -> None:
    with lab(tmp_path, console=False) as client:
        sid, h = new_session(client)
        client.post(f"/sessions/{sid}/advance", json={"seconds": 0.2}, headers=h)
        before = _state(client, sid, h)
        assert client.post("/class/freeze", json={"frozen": True}, headers=INSTRUCTOR).json()["frozen"] is True
        for method, path, body in CHANGES:
            r = client.request(method, path.format(sid=sid), json=body, headers=h)
            assert r.status_code == 423, (method, path, r.status_code, r.text)
            assert "frozen by the instructor" in r.json()["detail"], r.text
        assert _state(client, sid, h) == before  # nothing acted
        # Reading stays allowed.
        assert client.get(f"/sessions/{sid}", headers=h).status_code == 200
        assert client.get(f"/sessions/{sid}/stability", headers=h).status_code == 200
        assert client.get(f"/sessions/{sid}/labs", headers=h).status_code == 200
        assert client.get("/runs", params={"session_id": sid}).status_code == 200
        # The instructor's own calls still act on the student's session.
        r = client.put(f"/sessions/{sid}/gains", json={"shoulder": {"kp": 150, "kd": 9}}, headers=INSTRUCTOR)
        assert r.status_code == 200 and r.json()["scenario"]["controller"]["gains"]["shoulder"]["kp"] == 150
        assert client.post(f"/sessions/{sid}/tests/v4_base_forward", headers=INSTRUCTOR).json()["test"] == "v4_base_forward"
        # Unfrozen: the student's calls act again.
        assert client.post("/class/freeze", json={"frozen": False}, headers=INSTRUCTOR).json()["frozen"] is False
        assert client.post(f"/sessions/{sid}/reset", headers=h).status_code == 200
        assert client.put(f"/sessions/{sid}/speed", json={"speed": 2}, headers=h).json()["speed"] == 2


def test_the_freeze_outlives_a_restart(tmp_path: Path) -> None:
    with lab(tmp_path, console=False) as client:
        assert client.post("/class/freeze", json={"frozen": True}, headers=INSTRUCTOR).status_code == 200
    with lab(tmp_path, console=False) as client:
        sid, h = new_session(client)
        assert client.post(f"/sessions/{sid}/run", headers=h).status_code == 423


def test_every_route_that_changes_a_session_is_covered(tmp_path: Path) -> None:
    """A new route that changes a session must be in CHANGES (so frozen) or knowingly left open."""
    with lab(tmp_path, console=False) as client:
        paths = client.app.openapi()["paths"]  # every route of every included router
    changing = {(m.upper(), path) for path, ops in paths.items() if path.startswith("/sessions/{session_id}")
                for m in ops if m.upper() not in ("GET", "HEAD")}
    assert ("PUT", "/sessions/{session_id}/controller") in changing  # the routes were found
    covered = {r for m, p, _ in CHANGES for r in changing if _matches(r, m, p)}
    assert changing - covered - ALLOWED_WHILE_FROZEN == set()

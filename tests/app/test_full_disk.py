"""A full disk never gives a 500: a route that needs to write answers 507 saying the disk is full, live control
that needs no write goes on, and the connection stays open for the next request.

Two ways to fill the disk: a fault injected at the store layer (SQLite's own ``OperationalError('database or
disk is full')`` on every write, and ``OSError(ENOSPC)``), and a real tmpfs of 2 MB filled to the last byte
(root only: skipped elsewhere).
"""

from __future__ import annotations

import errno
import http.client
import json
import sqlite3
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.lab.store import RunStore
from bench._harness import TOKEN, running_server
from tests.app.test_api import lab, new_session

INSTRUCTOR = {"Authorization": f"Bearer {TOKEN}"}

WRITES = ("INSERT", "UPDATE", "DELETE", "REPLACE", "CREATE")
LAB = {"name": "full-disk-lab", "title": "A lab", "steps": [{"title": "s", "text": "t", "check": {"kind": "finished"}}]}
SHORT_RUN = {"name": "short", "model": "arm", "timing": {"duration": 0.2}}
LIVE_CONTROL: list[tuple[str, str, Any]] = [
    ("PUT", "/sessions/{sid}/gains", {"shoulder": {"kp": 150, "kd": 9}}),
    ("PUT", "/sessions/{sid}/speed", {"speed": 2}),
    ("POST", "/sessions/{sid}/advance", {"seconds": 0.2}),
    ("POST", "/sessions/{sid}/run", None),
    ("POST", "/sessions/{sid}/pause", None),
    ("POST", "/sessions/{sid}/reset", None),
]
"""Session actions that need no write: they act on a full disk."""


class _FullConnection:
    """A real SQLite connection whose every write fails as on a full disk."""

    def __init__(self, real: sqlite3.Connection) -> None:
        self._real = real

    def _check(self, sql: str) -> None:
        words = sql.lstrip().upper()
        if words.startswith(WRITES) or any(f"\n{w}" in words or f"; {w}" in words for w in WRITES):
            raise sqlite3.OperationalError("database or disk is full")

    def execute(self, sql: str, *args: Any) -> Any:
        self._check(sql)
        return self._real.execute(sql, *args)

    def executemany(self, sql: str, *args: Any) -> Any:
        self._check(sql)
        return self._real.executemany(sql, *args)

    def executescript(self, sql: str) -> Any:
        self._check(sql)
        return self._real.executescript(sql)

    def __enter__(self) -> _FullConnection:
        self._real.__enter__()
        return self

    def __exit__(self, *exc: Any) -> Any:
        return self._real.__exit__(*exc)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._real, name)


def _fill_store(monkeypatch: pytest.MonkeyPatch) -> None:
    """From now on every SQLite write fails with 'database or disk is full' (the run store's cached
    connections too)."""
    real_connect = sqlite3.connect
    monkeypatch.setattr(sqlite3, "connect", lambda *a, **k: _FullConnection(real_connect(*a, **k)))
    monkeypatch.setattr(RunStore, "_connect", lambda self: _FullConnection(real_connect(self.path, timeout=1.0)))


def _assert_full(r: Any, what: str) -> None:
    assert r.status_code == 507, (what, r.status_code, r.text)
    assert "full" in r.json()["detail"], (what, r.text)


def test_store_fault_writes_507_and_live_control_goes_on(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with lab(tmp_path, console=False, instructor_token=TOKEN) as client:
        sid, h = new_session(client)
        _fill_store(monkeypatch)
        for method, path, body in LIVE_CONTROL:
            r = client.request(method, path.format(sid=sid), json=body, headers=h)
            assert r.status_code == 200, (method, path, r.status_code, r.text)
        _assert_full(client.post("/scenarios/run", json=SHORT_RUN), "POST /scenarios/run")
        _assert_full(client.put(f"/labs/{LAB['name']}", json=LAB, headers=INSTRUCTOR), "PUT /labs")
        _assert_full(client.post("/class/freeze", json={"frozen": True}, headers=INSTRUCTOR), "POST /class/freeze")
        assert client.put(f"/sessions/{sid}/gains", json={"shoulder": {"kp": 120, "kd": 9}}, headers=h).status_code == 200
        assert client.get("/runs").status_code == 200  # reading goes on
        monkeypatch.undo()  # space again: the same writes work
        assert client.post("/class/freeze", json={"frozen": False}, headers=INSTRUCTOR).status_code == 200
        assert client.put(f"/labs/{LAB['name']}", json=LAB, headers=INSTRUCTOR).status_code in (200, 201)


def test_no_space_left_on_device_is_507(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def no_space(*_: Any, **__: Any) -> str:
        raise OSError(errno.ENOSPC, "No space left on device")

    with lab(tmp_path, console=False, instructor_token=TOKEN) as client:
        monkeypatch.setattr(RunStore, "add", no_space)
        monkeypatch.setattr(RunStore, "add_archive", no_space)  # what a headless job saves through
        _assert_full(client.post("/scenarios/run", json=SHORT_RUN), "POST /scenarios/run (ENOSPC)")
        assert client.get("/health").status_code == 200


def _request(conn: http.client.HTTPConnection, method: str, path: str, body: Any = None,
             headers: dict[str, str] | None = None) -> tuple[int, Any]:
    data = None if body is None else json.dumps(body)
    conn.request(method, path, body=data, headers={"Content-Type": "application/json", **(headers or {})})
    r = conn.getresponse()
    return r.status, json.loads(r.read() or b"null")


@pytest.fixture
def tiny_disk(tmp_path: Path) -> Iterator[Path]:
    """A 2 MB tmpfs mounted for the test (root only)."""
    mount = tmp_path / "tiny"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def _fill(folder: Path) -> Path:
    filler = folder / "filler"
    with filler.open("wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * 512)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
    return filler


def test_a_really_full_disk_on_one_connection(tiny_disk: Path) -> None:
    """On a real uvicorn server: every answer on one kept-alive connection, none a 500, the socket never reset."""
    with running_server(data_dir=tiny_disk, console=False) as (base, _):
        port = int(base.rsplit(":", 1)[1])
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        conn.connect()
        conn.auto_open = 0  # a closed connection raises instead of silently reconnecting
        status, created = _request(conn, "POST", "/sessions")
        assert status == 201
        sid, h = created["id"], {"X-Session-Secret": created["secret"]}
        sock = conn.sock
        filler = _fill(tiny_disk)
        for method, path, body in LIVE_CONTROL:
            status, answer = _request(conn, method, path.format(sid=sid), body, h)
            assert status == 200, (method, path, status, answer)
        for method, path, body, headers in [("POST", "/scenarios/run", SHORT_RUN, {}),
                                            ("PUT", f"/labs/{LAB['name']}", LAB, INSTRUCTOR),
                                            ("POST", "/class/freeze", {"frozen": True}, INSTRUCTOR)]:
            status, answer = _request(conn, method, path, body, headers)
            assert status == 507 and "full" in answer["detail"], (method, path, status, answer)
            assert _request(conn, "GET", "/health")[0] == 200
        assert conn.sock is sock  # the same socket answered everything
        filler.unlink()
        assert _request(conn, "POST", "/class/freeze", {"frozen": False}, INSTRUCTOR)[0] == 200
        assert _request(conn, "POST", "/scenarios/run", SHORT_RUN)[0] == 200
        conn.close()

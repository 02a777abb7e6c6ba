"""The real server: uvicorn on a free port, viser on port 0; clean shutdown; `mmlab serve`."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import uvicorn

from app.server import create_app
from app.settings import Settings
from tests.app.support.net import port_open

OUR_THREADS = ("mmlab-sessions", "mmlab-job", "mmlab-console")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_until(predicate: Callable[[], bool], timeout: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def test_real_server_serves_both_ports_and_stops_cleanly(tmp_path: Path) -> None:
    before = {t.ident for t in threading.enumerate()}
    port = _free_port()
    app = create_app(Settings(data_dir=tmp_path, port=port, viser_port=0, instructor_token="server-test-token"))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, name="uvicorn-test")
    thread.start()
    try:
        assert _wait_until(lambda: server.started), "uvicorn did not start"
        base = f"http://127.0.0.1:{port}"
        health = httpx.get(f"{base}/health").json()
        viser_port = health["viser_port"]
        assert viser_port and viser_port != port and health["console_url"] == f"http://127.0.0.1:{viser_port}"
        landing = httpx.get(f"{base}/")
        assert landing.status_code == 200 and f"http://127.0.0.1:{viser_port}" in landing.text and "/docs" in landing.text
        assert httpx.get(f"{base}/docs").status_code == 200
        viewer = httpx.get(f"http://127.0.0.1:{viser_port}/")
        assert viewer.status_code == 200 and "<html" in viewer.text.lower()
        created = httpx.post(f"{base}/sessions").json()
        r = httpx.post(f"{base}/sessions/{created['id']}/run", headers={"X-Session-Secret": created["secret"]})
        assert r.json()["status"] == "running"
        assert _wait_until(lambda: app.state.manager.get(created["id"]).sim.t > 0.05, 5.0)
    finally:
        server.should_exit = True
        thread.join(15.0)
    assert not thread.is_alive(), "uvicorn did not stop"
    assert _wait_until(lambda: not [t for t in threading.enumerate()
                                    if t.ident not in before and t.name.startswith(OUR_THREADS)], 5.0)
    def leftover() -> list[str]:
        return [t.name for t in threading.enumerate() if t.ident not in before and not t.daemon]

    assert _wait_until(lambda: not leftover(), 5.0), leftover()
    assert not port_open(viser_port)


def test_mmlab_serve_command(tmp_path: Path) -> None:
    port = _free_port()
    env = {**os.environ, "MMLAB_INSTRUCTOR_TOKEN": "cli-test-token-123", "MMLAB_MAX_SESSIONS": "3"}
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--viser-port", "0",
                             "--data", str(tmp_path / "d"), "--log-level", "warning"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        def up() -> bool:
            try:
                return httpx.get(f"http://127.0.0.1:{port}/health", timeout=0.5).status_code == 200
            except httpx.HTTPError:
                return False

        assert _wait_until(up, 30.0), "mmlab serve did not come up"
        health = httpx.get(f"http://127.0.0.1:{port}/health").json()
        assert health["max_sessions"] == 3 and health["viser_port"] > 0
        assert (tmp_path / "d" / "runs.db").exists()
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=15)
    assert proc.returncode in (0, -signal.SIGTERM), out  # uvicorn re-raises the signal after a graceful stop
    assert "Server stopped" in out  # the lifespan's shutdown ran (viser stopped)
    assert "cli-test-token-123" not in out


BLAS_PROBE = """
import json, sys, tempfile
from pathlib import Path
from fastapi.testclient import TestClient
from threadpoolctl import threadpool_info
from app.server import create_app
from app.settings import Settings
assert "scipy.linalg" not in sys.modules, "the probe must start without scipy"
app = create_app(Settings(data_dir=Path(tempfile.mkdtemp()), console=False, instructor_token="t"))
with TestClient(app) as c:
    auth = {"Authorization": "Bearer t"}
    sid = c.post("/sessions", headers=auth).json()["id"]
    assert c.get(f"/sessions/{sid}/stability", headers=auth).status_code == 200  # the route that uses scipy
    print(json.dumps([(i["filepath"], i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"]))
"""


def test_every_blas_library_runs_one_thread_while_serving() -> None:
    """scipy loads its own OpenBLAS lazily; an unlimited one spins a second thread after every stability check."""
    import json

    out = subprocess.run([sys.executable, "-c", BLAS_PROBE], capture_output=True, text=True, timeout=120,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.returncode == 0, out.stderr[-2000:]
    libs = json.loads(out.stdout.strip().splitlines()[-1])
    assert any("scipy_openblas" in path and "64" not in Path(path).name for path, _ in libs), libs  # scipy's own is loaded
    assert libs and all(threads == 1 for _, threads in libs), libs

"""The console in a process of its own: its tabs get sessions of the server's manager, and either
process dying leaves the other in order."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.console.process import ConsoleProcess, ConsoleStartError
from app.lab.session_manager import SessionManager
from app.lab.store import RunStore
from tests.app.support.fake_browser import FakeBrowser
from tests.app.support.net import port_open
from tests.app.support.polling import wait_for

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def manager(tmp_path: Any) -> Iterator[SessionManager]:
    m = SessionManager(RunStore(tmp_path / "runs.db"), max_sessions=2)
    m.start()
    yield m
    m.stop()


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:  # a zombie child of this process counts as gone once reaped
        return os.waitpid(pid, os.WNOHANG)[0] == pid
    except ChildProcessError:
        return False


def test_tabs_get_sessions_of_the_server_and_see_them_move(manager: SessionManager) -> None:
    console = ConsoleProcess(manager, port=0)
    try:
        assert console.alive and console.port and port_open(console.port)
        first, second = FakeBrowser(console.port), FakeBrowser(console.port)
        wait_for(lambda: len(manager.list()) == 2, what="a session per tab")
        assert sorted(console.session_ids()) == sorted(s.id for s in manager.list())
        third = FakeBrowser(console.port)  # max_sessions=2: refused, and no session made for it
        time.sleep(1.0)
        assert len(manager.list()) == 2
        session = manager.get(console.session_ids()[0])
        assert session is not None
        session.run()
        before = first.received + second.received
        wait_for(lambda: first.received + second.received > before + 20, what="frames of the running robot")
        first.close()
        wait_for(lambda: len(manager.list()) == 1, what="the closed tab's session deleted")
        third.close()
        second.close()
        wait_for(lambda: not manager.list(), what="every session deleted")
    finally:
        console.stop()
    assert not console.alive
    wait_for(lambda: not port_open(console.port or 0), what="the console port closed")


def test_a_console_process_that_dies_frees_its_sessions_and_comes_back(manager: SessionManager,
                                                                        caplog: pytest.LogCaptureFixture) -> None:
    console = ConsoleProcess(manager, port=0, max_restarts=1)
    port, first_pid = console.port or 0, console.pid
    browser = FakeBrowser(port)
    try:
        wait_for(lambda: len(manager.list()) == 1, what="the tab's session")
        assert first_pid is not None
        os.kill(first_pid, signal.SIGKILL)
        wait_for(lambda: not manager.list(), what="the session freed")
        # the sessions are freed first, then the line is written
        wait_for(lambda: "console process ended" in caplog.text, what="the log line of the ended console")
        again = manager.create()  # the manager is unharmed
        assert manager.get(again.id) is again
        manager.delete(again.id)
        wait_for(lambda: console.alive and console.pid != first_pid, timeout=60.0, what="a new console process")
        assert console.port == port and console.restarts == 1
        browser.close()
        browser = FakeBrowser(port)  # as viser's page does when its socket drops: it connects again
        wait_for(lambda: len(manager.list()) == 1, what="a session for the reconnected tab")
        second_pid = console.pid
        assert second_pid is not None
        os.kill(second_pid, signal.SIGKILL)  # no restarts left: the console stays off, the sessions are freed
        wait_for(lambda: not manager.list(), what="the session freed again")
        wait_for(lambda: "browser console is off" in caplog.text, what="the log line of the console left off")
        time.sleep(2.0)  # and no restart follows
        assert not console.alive and console.pid == second_pid
    finally:
        browser.close()
        console.stop()


def test_health_reports_a_dead_console_and_the_api_goes_on(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from app.server import create_app
    from app.settings import Settings

    settings = Settings(data_dir=tmp_path, viser_port=0, instructor_token="t" * 16)
    with TestClient(create_app(settings)) as client:
        health = client.get("/health").json()
        assert health["console"] is True and health["viser_port"] > 0
        console = client.app.state.console  # type: ignore[attr-defined]
        console.restarts_left = 0
        os.kill(console.pid, signal.SIGKILL)
        wait_for(lambda: client.get("/health").json()["console"] is False, what="health to see the console gone")
        made = client.post("/sessions", headers={"Authorization": "Bearer " + "t" * 16})
        assert made.status_code in (200, 201) and client.get(f"/sessions/{made.json()['id']}",
                                                           headers={"X-Session-Secret": made.json()["secret"]}).status_code == 200


def test_the_console_process_exits_when_the_server_is_killed(tmp_path: Path) -> None:
    script = (
        "import sys, time\n"
        "from app.console.process import ConsoleProcess\n"
        "from app.lab.session_manager import SessionManager\n"
        "console = ConsoleProcess(SessionManager(), port=0)\n"
        "print('PID', console.pid, flush=True)\n"
        "time.sleep(120)\n")
    server = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        lines = iter(server.stdout.readline, "") if server.stdout else iter(())
        line = next((x for x in lines if x.startswith("PID ")), "")
        assert line, "the server did not start its console"
        pid = int(line.split()[1])
        os.kill(server.pid, signal.SIGKILL)
        server.wait(10.0)
        deadline = time.monotonic() + 15.0
        while not _gone(pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _gone(pid), "the console process outlived the server"
    finally:
        server.kill()


def test_a_console_that_cannot_start_says_why(manager: SessionManager) -> None:
    # refused, not timed out: a timeout says "did not start within 60 s"
    with pytest.raises(ConsoleStartError, match=r"could not serve 256\.0\.0\.1"):
        ConsoleProcess(manager, host="256.0.0.1", port=0, start_timeout=60.0)

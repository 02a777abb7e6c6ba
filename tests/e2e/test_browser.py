"""The console in a real browser: Playwright driving Debian's headless Chromium.

Opens the page viser serves, clicks a thesis check by its label, and reads
viser's test hooks (scene nodes, uPlot charts) to see the robot move and
the plots fill. A screenshot goes to $MMLAB_ARTIFACT_DIR (or pytest's tmp dir).
"""

from __future__ import annotations

import os
import re
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
import viser

from app.console.process import ConsoleProcess
from app.console.tabs import attach_console
from app.lab.session_manager import SessionManager
from app.lab.store import RunStore

CHROMIUM = os.environ.get("MMLAB_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--no-first-run", "--disable-sync"]
TEST_LABEL = "Both wheels forward (+1/+1 N·m)"

ROBOT_X = "() => { const n = window.__viserMutable?.nodeRefFromName?.['/mmlab/robot']; return n ? n.position.x : null; }"
PLOT_POINTS = """() => {
  const plots = window.__viserTestpoints?.uplots;
  if (!plots) return null;
  return Object.values(plots).map((p) => (p.chart.data && p.chart.data[0] ? p.chart.data[0].length : 0));
}"""
PLOT_T_END = """() => Object.values(window.__viserTestpoints?.uplots || {}).map((p) => {
  const x = p.chart.data[0] || []; return x.length ? x[x.length - 1] : 0; })"""
X_RANGES = """() => Object.values(window.__viserTestpoints?.uplots || {}).map((p) => {
  const x = p.chart.data[0] || [];
  return [x.length, x[0], x[x.length - 1], p.chart.scales.x.min, p.chart.scales.x.max];
})"""

Y_TICKS = """() => Object.values(window.__viserTestpoints?.uplots || {})
  .filter((p) => p.chart.root.offsetParent !== null && p.chart.axes[1]._values)
  .map((p) => p.chart.axes[1]._values.map(String))"""


def _playwright() -> Any:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install playwright)")
    if not (Path(CHROMIUM).exists() or shutil.which(CHROMIUM)):
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    return sync_playwright


@contextmanager
def served_console(tmp_path: Path, own_process: bool = False) -> Iterator[tuple[int, SessionManager]]:
    """(console port, the sessions' manager) on a fresh run store: viser in this process, or in a console
    process of its own."""
    manager = SessionManager(RunStore(tmp_path / "runs.db"))
    manager.start()
    try:
        if own_process:
            process = ConsoleProcess(manager, port=0)
            try:
                yield process.port or 0, manager
            finally:
                process.stop()
        else:
            server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
            console = attach_console(server, manager)
            try:
                yield server.get_port(), manager
            finally:
                console.stop()
                server.stop()
    finally:
        manager.stop()


@pytest.fixture(params=["console_in_server", "console_process"])
def lab(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[int, SessionManager]]:
    """(console port, the sessions' manager): viser in this process, or in a console process of its own."""
    with served_console(tmp_path, own_process=request.param == "console_process") as served:
        yield served


def open_console(browser: Any, port: int, manager: SessionManager, height: int = 960,
                 session_timeout: float = 30.0) -> tuple[Any, Any]:
    """A new page on the console, once connected, and the session its tab was given."""
    page = browser.new_page(viewport={"width": 1600, "height": height})
    page.goto(f"http://127.0.0.1:{port}/", wait_until="domcontentloaded")
    page.wait_for_function("() => document.body && !document.body.innerText.includes('Connecting')",
                           timeout=30_000)
    return page, _poll(lambda: next(iter(manager.list()), None), session_timeout, "the tab's session")


def _poll(fn: Any, timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = fn()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def test_console_in_chromium(lab: tuple[int, SessionManager], tmp_path: Path) -> None:
    sync_playwright = _playwright()
    port, manager = lab
    out_dir = Path(os.environ.get("MMLAB_ARTIFACT_DIR", tmp_path))
    out_dir.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page, session = open_console(browser, port, manager)
            button = page.get_by_role("button", name=TEST_LABEL)
            button.wait_for(timeout=120_000)
            page.wait_for_function(f"() => ({ROBOT_X})() !== null", timeout=30_000)
            x0 = page.evaluate(ROBOT_X)
            session.set_speed(2.0)  # as the REST API would; the GUI follows
            button.click(timeout=120_000)  # a bound against a hang: a loaded machine's page may take long to answer
            _poll(lambda: session.snapshot()["test"] == "v4_base_forward", 30.0, "the test to load")
            assert session.snapshot()["status"] in ("running", "finished")
            page.wait_for_function(f"() => ({PLOT_POINTS})()?.some((n) => n > 1)", timeout=30_000)
            first = max(page.evaluate(PLOT_T_END))
            page.wait_for_function(f"() => ({ROBOT_X})() > {x0} + 0.05", timeout=30_000)
            page.screenshot(path=str(out_dir / "console.png"))
            # the plots go on filling (their last time grows; the count of points may drop as the rows thin)
            page.wait_for_function(f"() => Math.max(...({PLOT_T_END})()) > {first}", timeout=30_000)
            assert page.evaluate(ROBOT_X) > x0 + 0.05
            # Every chart's time axis spans the whole run, 0 to the check's duration, and holds its data (the error
            # and ITAE plots change layout with the model).
            duration = session.scenario.timing.duration
            for n, t0, t1, lo, hi in page.evaluate(X_RANGES):
                if n > 1:
                    assert (lo, hi) == (0.0, duration) and t0 == pytest.approx(0.0, abs=0.05) and t1 <= hi, (t0, t1, lo, hi)
            # What the student reads matches the state: the status line and the check's message.
            # (the status line and the message line change in one frame: read both from one copy of the page)
            page.wait_for_function("() => / · t = [0-9.]+ \\/ /.test(document.body.innerText)", timeout=30_000)
            text = page.inner_text("body")
            shown = re.search(r"(running|paused|ready|finished|diverged) · t = ([0-9.]+) /", text)
            assert shown, text[-2000:]
            assert shown.group(1) in ("running", "finished")
            assert ("Running check" in text) == (shown.group(1) == "running"), text[-2000:]
            # Every visible chart's y tick labels are distinct (no "0.5", "0.5" on a settled signal).
            # (a chart redraws its axes a frame after its data: wait until one has moved past a single tick)
            page.wait_for_function(f"() => ({Y_TICKS})().some((labels) => labels.length >= 2)", timeout=30_000)
            ticks = page.evaluate(Y_TICKS)
            for labels in ticks:
                assert len(labels) == len(set(labels)), labels
        finally:
            browser.close()


# ----- the instructor's class view ---------------------------------------------------------------------------
CLASS_TOKEN = "class-view-token-0123456789"
ROW_TIMES = ("() => Object.fromEntries([...document.querySelectorAll('#rows tr')]"
             ".map((tr) => [tr.dataset.session, parseFloat(tr.children[4].innerText)]))")


@pytest.fixture
def class_server(tmp_path: Path) -> Iterator[tuple[str, Any]]:
    """(base URL, app) of the REST server (no console) served by uvicorn on a free port."""
    import socket
    import threading

    import uvicorn

    from app.server import create_app
    from app.settings import Settings

    app = create_app(Settings(data_dir=tmp_path, console=False, instructor_token=CLASS_TOKEN,
                              max_sessions_per_client=100))  # a class of 8 from one address
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    _poll(lambda: server.started, 60.0, "uvicorn to start")
    yield f"http://127.0.0.1:{port}", app
    server.should_exit = True
    thread.join(timeout=10.0)


def test_class_view_in_chromium(class_server: tuple[str, Any]) -> None:
    import httpx

    base, app = class_server
    sessions = [httpx.post(f"{base}/sessions", json={}, timeout=30.0).json() for _ in range(8)]
    for k, s in enumerate(sessions):
        httpx.post(f"{base}/sessions/{s['id']}/run", headers={"X-Session-Secret": s["secret"]}, timeout=30.0)
        httpx.put(f"{base}/sessions/{s['id']}/name", json={"name": f"Student {k}"},
                  headers={"X-Session-Secret": s["secret"]}, timeout=30.0)
    with _playwright()() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(f"{base}/class/view", wait_until="domcontentloaded")
            page.fill("#token", "wrong")
            page.click("#connect")
            _poll(lambda: "401" in page.inner_text("#problem") or "403" in page.inner_text("#problem"), 60.0,
                  "the refusal of a wrong token")
            page.fill("#token", CLASS_TOKEN)
            page.click("#connect")
            _poll(lambda: page.locator("#rows tr").count() == 8, 60.0, "eight session rows")
            # the table stays live: it redraws again and again, and the run times it shows advance (its rate in
            # wall-clock time, >= 2 redraws per second, is measured by bench/class_view.py, not asserted here)
            first = int(page.evaluate("document.body.dataset.updates || 0"))
            shown = page.evaluate(ROW_TIMES)
            _poll(lambda: int(page.evaluate("document.body.dataset.updates")) >= first + 2
                  and any(t > shown.get(sid, t) for sid, t in page.evaluate(ROW_TIMES).items()), 60.0,
                  "two more redraws showing a session's run time advanced")
            assert sorted(page.locator("#rows tr td:nth-child(2)").all_inner_texts()) == [f"Student {k}" for k in range(8)]
            times = page.locator("#rows tr td:nth-child(5)").all_inner_texts()
            assert len(times) == 8 and any(float(x.split(" / ")[0]) > 0.0 for x in times)  # running sessions advance

            page.select_option("#test", "v4_base_forward")
            page.click("#push-test")
            _poll(lambda: page.locator("#rows tr td:nth-child(7)").all_inner_texts() == ["v4_base_forward"] * 8, 60.0,
                  "the check loaded in every session")
            assert {s.test_name for s in app.state.manager.list()} == {"v4_base_forward"}
            page.click("#freeze")
            _poll(lambda: page.evaluate("document.body.dataset.frozen") == "true", 30.0, "frozen")
            assert "FROZEN" in page.inner_text("#summary")
            page.select_option("#lab", "pd-vs-ctp")
            page.click("#push-lab")
            _poll(lambda: "lab pushed: pd-vs-ctp" in page.inner_text("#summary"), 30.0, "the lab pushed")
            with page.expect_download(timeout=60_000) as download:
                page.click("#export")
            text = Path(download.value.path()).read_text()
            assert text.startswith("session,student,owner,run,name,status,controller,lab,step,check_passed,run_id,axis,")
        finally:
            browser.close()

"""The console's "Lab (guided)" folder in a real browser (Playwright, Debian's headless Chromium): every step of
the shipped labs worked through on a fresh server as a student would.

Chromium opens each lab from the dropdown, shows each step's text, and its "Load this step" and "Check my result"
buttons are clicked; the page must then say the step passed and the progress count must advance, and the run
store must hold the finished steps under the tab's session. Two parts are driven on the tab's session in the
server instead of through the page, to keep the file short on a small machine: the step's "change" (the gains
or the CTP model scale the step names, set as the Gains and "Model error and actuator limits" folders set them)
and the run to its end (``advance_now``, the simulated seconds at once, as the other browser tests run checks).
Lab 2's heat map is ``mmlab tune`` outside the console; its step is run at the valley's gains it names.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.lab.labs import LabBook, shipped_labs
from app.lab.session_manager import SessionManager
from tests.e2e.test_browser import ARGS, CHROMIUM, _playwright, _poll, open_console, served_console

pytestmark = pytest.mark.slow

LABS = shipped_labs()


def _change(session: Any, lab: str, step: int) -> None:
    """The step's "change" as its text names it (none for the others)."""
    if (lab, step) == ("tune-pd-by-itae", 2):
        session.set_gains({"shoulder": {"kp": 1000.0, "kd": 30.0}})
    elif (lab, step) == ("pd-vs-ctp", 3):
        elbow = session.scenario.controller.gains["elbow"]
        assert elbow.kd == 2.0  # the step starts from the lightly damped elbow
        session.set_gains({"elbow": {"kp": elbow.kp, "kd": 14.0}})
    elif (lab, step) == ("write-the-control-law", 1):
        session.set_controller("custom", "tau = kp*e + kd*de + G(q)")
    elif (lab, step) == ("write-the-control-law", 2):
        session.set_controller("custom", "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + friction*qd")
    elif (lab, step) == ("write-the-control-law", 3):  # gravity-compensated CTP: beats PD on the manoeuvre
        session.set_controller("custom", "tau = M(q) @ (qdd_ref + kd*de + kp*e) + G(q)")
    elif (lab, step) == ("model-error-and-wholebody", 2):
        sc = session.scenario
        session.load(sc.model_copy(update={"controller": sc.controller.model_copy(update={"model_scale": 1.2})}))
    else:
        return
    session.reset()


def _run_to_end(session: Any, check_loaded: bool) -> None:
    """Run the step to its end (a loaded check runs at once and may have ended already; else Reset first if
    the previous run ended, as the student presses Reset and Run)."""
    with session.lock:
        if session.status in ("finished", "diverged") and not check_loaded:
            session.reset()
        if session.status not in ("finished", "diverged"):
            session.advance_now(max(0.0, session.scenario.timing.duration - session.t) + 0.01)
    _poll(lambda: session.snapshot()["status"] in ("finished", "diverged"), 60.0, "the run to end")
    assert session.snapshot()["status"] == "finished"


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[tuple[int, SessionManager]]:
    with served_console(tmp_path) as served:
        yield served


def test_every_step_of_every_lab_in_chromium(lab: tuple[int, SessionManager]) -> None:
    sync_playwright = _playwright()
    port, manager = lab
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page, session = open_console(browser, port, manager, height=1400, session_timeout=180.0)
            folder = page.get_by_text("Lab (guided)", exact=True)
            folder.wait_for(timeout=120_000)
            choice = page.get_by_role("combobox", name="Lab", exact=True)
            if not choice.is_visible():  # the folder is shown closed
                folder.click()
            for name, lab_def in LABS.items():
                n = len(lab_def.steps)
                choice.click()
                page.get_by_role("option", name=lab_def.title, exact=True).click()
                for i, step in enumerate(lab_def.steps, start=1):
                    heading = f"Step {i} of {n} · {step.title}"
                    page.get_by_text(heading).wait_for(timeout=60_000)
                    assert f"Passed {i - 1} of {n} steps." in page.inner_text("body")
                    page.get_by_role("button", name="Load this step").click()
                    if step.setup.test is not None:  # the click's one action (each step loads a check of its own)
                        _poll(lambda t=step.setup.test: session.snapshot()["test"] == t, 60.0, "the check to load")
                    else:  # the page says so once the click's handler has applied all of the setup (a
                        # controller already chosen by the previous step says nothing of how far it got)
                        page.get_by_text(f"Step {i} loaded").first.wait_for(timeout=60_000)
                        if step.setup.controller is not None:
                            assert session.scenario.controller.kind == step.setup.controller
                        if step.setup.sensor is not None:
                            assert session.scenario.sensor == step.setup.sensor
                    _change(session, name, i)
                    _run_to_end(session, step.setup.test is not None)
                    page.get_by_role("button", name="Check my result").click()
                    try:
                        page.wait_for_function(
                            f"() => ['Passed {i} of {n} steps.', 'Not yet:'].some((s) => document.body.innerText.includes(s))",
                            timeout=60_000)
                    except Exception as exc:
                        raise AssertionError(f"{name} step {i}: no verdict on the page after 60 s "
                                             f"(session {session.snapshot()['status']}, {len(session.results)} results); "
                                             f"the page says:\n{page.inner_text('body')[-3000:]}") from exc
                    text = page.inner_text("body")
                    verdict = re.search(r"(✅ Step passed|✖ Not yet)[^\n]*", text)
                    assert verdict and "Step passed" in verdict.group(0), f"{name} step {i}: {verdict and verdict.group(0)}"
                    assert f"Passed {i} of {n} steps." in text
                    if i < n:
                        assert f"Step {i + 1} of {n} · {lab_def.steps[i].title}" in text
                assert re.search(rf"Lab complete: all {n} steps passed", page.inner_text("body"))
            store_path = manager.store.path
        finally:
            browser.close()
    done = LabBook(store_path).finished_steps(session.id)
    assert sorted((r["lab"], r["step"]) for r in done) == sorted(
        (name, i) for name, lab_def in LABS.items() for i in range(1, len(lab_def.steps) + 1))
    assert all(r["session_id"] == session.id and r["run_id"] for r in done)

"""The instructor's freeze in headless Chromium, frozen in the middle of a run: the tab says it is frozen for as
long as the freeze lasts (through the run's end), and each widget used meanwhile says it refused and why, the
field showing the value in force again; unfrozen, the notice goes and the controls act."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.console.gui import FROZEN_MESSAGE
from app.lab.labs import LabBook, set_class_state
from app.lab.session_manager import SessionManager
from tests.e2e.test_browser import ARGS, CHROMIUM, TEST_LABEL, _playwright, _poll, open_console, served_console

pytestmark = pytest.mark.slow

FIELD_ID = """([folder, label]) => {
  const head = [...document.querySelectorAll('div')].find((e) => e.firstChild?.nodeType === 3 && e.firstChild.textContent === folder);
  const box = head.closest('.mantine-Paper-root').parentElement;
  const input = [...box.querySelectorAll('input')].find((i) => document.querySelector(`label[for="${i.id}"]`)?.textContent === label);
  return input ? input.id : null;
}"""


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[tuple[int, SessionManager]]:
    with served_console(tmp_path) as served:
        yield served


def _says(page: Any, text: str, what: str, timeout: float = 30.0) -> None:
    _poll(lambda: text in page.inner_text("body"), timeout, what)


def test_a_freeze_mid_run_shows_until_it_ends_and_each_refusal_says_why(lab: tuple[int, SessionManager]) -> None:
    port, manager = lab
    book = LabBook(manager.store.path)
    with _playwright()() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page, session = open_console(browser, port, manager, height=1400, session_timeout=180.0)
            page.get_by_role("button", name="Arm falls from vertical", exact=True).click(timeout=120_000)
            _poll(lambda: session.snapshot()["status"] == "running", 60.0, "the check running")
            set_class_state(book, frozen=True)
            _says(page, FROZEN_MESSAGE, "the freeze notice")
            with session.lock:  # the rest of the run at once: it ends while frozen
                session.advance_now(session.scenario.timing.duration - session.t + 0.01)
            _says(page, "finished", "the run's end on the page")
            _poll(lambda: "Running check" not in page.inner_text("body"), 30.0, "the check's message cleared")
            assert FROZEN_MESSAGE in page.inner_text("body")  # the notice outlives the run's messages

            page.get_by_role("button", name="Reset", exact=True).click()
            _says(page, "Refused: Simulation · Reset — the instructor has frozen", "Reset's refusal")
            assert session.snapshot()["status"] == "finished"

            page.get_by_text("Gains · shoulder", exact=True).click()
            field = page.evaluate(FIELD_ID, ["Gains · shoulder", "Kp"])
            assert field, "no Kp field in the shoulder's gains"
            before = page.input_value(f"[id='{field}']")
            page.fill(f"[id='{field}']", "555")
            page.press(f"[id='{field}']", "Enter")
            page.locator(f"[id='{field}']").blur()
            _says(page, "Refused: Kp of shoulder", "the Kp field's refusal")
            _poll(lambda: page.input_value(f"[id='{field}']") == before, 30.0, "the field back at the value in force")
            gains = session.scenario.controller.gains.get("shoulder")  # the check runs open loop: no gains, 0
            assert (gains.kp if gains is not None else 0.0) == float(before) != 555.0

            page.get_by_role("button", name=TEST_LABEL, exact=True).click()
            _says(page, f"Refused: {TEST_LABEL}", "the check button's refusal")
            assert session.test_name == "v1_arm_vertical" and FROZEN_MESSAGE in page.inner_text("body")

            set_class_state(book, frozen=False)
            _says(page, "Controls are yours again", "the unfreeze")
            assert FROZEN_MESSAGE not in page.inner_text("body")
            page.get_by_role("button", name="Reset", exact=True).click()
            _poll(lambda: session.snapshot()["status"] == "ready", 30.0, "Reset acting again")
        finally:
            browser.close()

"""The console's "Identify model" folder in a real browser (Playwright, Debian's headless Chromium): a stored
excitation run of the tab's session identified by clicks, the table read off the page, and the identified model
made the session's CTP model. A screenshot goes to $MMLAB_ARTIFACT_DIR (or pytest's tmp dir).

The truth is annex A.1's m3 = 1.300 kg, typed here."""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.console.identify_panel import FOLDER_TITLE
from app.lab.session_manager import SessionManager
from experiments.shipped_scenarios import load_named
from tests.e2e.test_browser import ARGS, CHROMIUM, _playwright, _poll, open_console, served_console

M3 = 1.300


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[tuple[int, SessionManager]]:
    with served_console(tmp_path) as served:
        yield served


def test_identify_model_in_chromium(lab: tuple[int, SessionManager], tmp_path: Path) -> None:
    sync_playwright = _playwright()
    port, manager = lab
    out_dir = Path(os.environ.get("MMLAB_ARTIFACT_DIR", tmp_path))
    out_dir.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page, session = open_console(browser, port, manager, height=1400)
            sc = load_named("identify_arm_excitation")
            session.load(sc.model_copy(update={"timing": sc.timing.model_copy(update={"duration": 8.0})}))
            session.advance_now(8.01)
            _poll(lambda: session.stored_runs(), 30.0, "the stored run")
            folder = page.get_by_text(FOLDER_TITLE, exact=True)
            folder.wait_for(timeout=120_000)
            folder.click()
            page.get_by_role("button", name="Refresh run list").click()
            page.get_by_role("button", name="Identify", exact=True).click()
            page.wait_for_function("() => document.body.innerText.includes('condition number')", timeout=120_000)
            text = page.inner_text("body")
            m3 = re.search(r"arm\.m3\s+([0-9.]+)", text)
            assert m3 is not None, text[-2000:]
            assert abs(float(m3.group(1)) - M3) / M3 < 0.05
            assert "not identifiable" in text  # arm.m1: the waist rod lies on its axis
            use = page.get_by_role("button", name="Use as the CTP model")
            page.wait_for_function("() => [...document.querySelectorAll('button')].some("
                                   "(b) => b.innerText.includes('Use as the CTP model') && !b.disabled)", timeout=30_000)
            use.click()  # first what it changes: a table, nothing applied
            page.wait_for_function("() => document.body.innerText.includes('What changes')", timeout=30_000)
            assert "arm.m3" in page.inner_text("body") and session.scenario.controller.model_params == {}
            assert "diagnostics" in page.inner_text("body").lower()  # passed, failed or none available: said
            page.get_by_role("button", name="Confirm: use this model").click()
            model = _poll(lambda: session.scenario.controller.model_params, 30.0, "the identified model")
            assert abs(model["arm.m3"] - M3) / M3 < 0.05 and session.scenario.params == {}
            page.screenshot(path=str(out_dir / "identify_panel.png"), full_page=True)
        finally:
            browser.close()

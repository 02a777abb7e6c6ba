"""The robot stays in view for every check, in a real browser: each thesis check (and v10) is run with
"Camera follows the base" on, and at its end the base's world position, projected with the camera the
browser renders with (three.js, ``window.__viserMutable.camera``), lands inside the view and on the 3D
canvas itself (``document.elementFromPoint`` there is viser's canvas, not the control panel).

Each check is clicked in the console (v10 has no button: started as REST would); most of its run is
jumped over at once and its last second plays live at 4x, so the camera follows real motion at the end.
"""

from __future__ import annotations

import contextlib
from typing import Any

import pytest

from app.lab.session_manager import SessionManager
from experiments.validation import ALL_TESTS
from tests.e2e.test_browser import ARGS, CHROMIUM, _playwright, _poll, lab, open_console  # noqa: F401  (lab: the fixture)

LIVE_TAIL_S = 1.0
"""Simulated seconds of each check's end that play live (the rest is advanced at once)."""

IN_VIEW = """() => {
  const m = window.__viserMutable;
  const node = m?.nodeRefFromName?.['/mmlab/robot'];
  const camera = m?.camera;
  const canvas = m?.canvas;
  if (!node || !camera || !canvas) return null;
  const p = node.getWorldPosition(node.position.clone());
  const world = [p.x, p.y, p.z];
  camera.updateMatrixWorld();
  p.project(camera);
  const box = canvas.getBoundingClientRect();
  const px = box.left + (p.x + 1) / 2 * box.width, py = box.top + (1 - p.y) / 2 * box.height;
  const hit = document.elementFromPoint(px, py);
  return {world, ndc: [p.x, p.y, p.z], px, py, onCanvas: hit === canvas || (hit !== null && hit === m.canvas2d),
          hit: hit ? hit.tagName + '.' + hit.className : null};
}"""


def _in_view(v: dict[str, Any] | None) -> bool:
    if not v:
        return False
    x, y, z = v["ndc"]
    return abs(x) <= 0.95 and abs(y) <= 0.95 and -1.0 < z < 1.0 and bool(v["onCanvas"])


@pytest.mark.parametrize("lab", ["console_process"], indirect=True)
def test_the_robot_stays_in_view_for_every_check(lab: tuple[int, SessionManager]) -> None:  # noqa: F811
    sync_playwright = _playwright()
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    port, manager = lab
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page, session = open_console(browser, port, manager)
            page.get_by_role("button", name=ALL_TESTS[0].title).wait_for(timeout=120_000)
            follow = page.get_by_role("checkbox", name="Camera follows the base")
            assert follow.is_checked()
            session.set_speed(4.0)
            report = []
            for test in ALL_TESTS:
                button = page.get_by_role("button", name=test.title)
                if button.count():
                    button.click()
                else:  # not a console button (v10): started as POST /sessions/{id}/tests/{name} would
                    session.start_test(test.name)
                _poll(lambda n=test.name: session.snapshot()["test"] == n, 20.0, f"{test.name} to load")
                duration = session.scenario.timing.duration
                with session.lock:
                    session.advance_now(max(0.0, duration - LIVE_TAIL_S - session.t))
                    session.run()
                _poll(lambda: session.snapshot()["status"] == "finished", 30.0, f"{test.name} to finish")
                snap = session.snapshot()
                with contextlib.suppress(PlaywrightTimeout):  # not in view after 10 s: reported below with the numbers
                    page.wait_for_function(f"() => {{ const v = ({IN_VIEW})(); return v && Math.abs(v.ndc[0]) <= 0.95 && "
                                           "Math.abs(v.ndc[1]) <= 0.95 && v.ndc[2] > -1 && v.ndc[2] < 1 && v.onCanvas; }",
                                           timeout=10_000)
                view = page.evaluate(IN_VIEW)
                report.append((test.name, snap.get("base_xy"), view))
                assert _in_view(view), (test.name, snap.get("base_xy"), str(view))
            moved = [r for r in report if r[1] is not None and max(abs(c) for c in r[1]) > 0.5]
            assert moved, report  # the base really left its start in some checks (v4-v6, v10)
        finally:
            browser.close()

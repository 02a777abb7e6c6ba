"""The live plots in headless Chromium, read as a student reads them: every visible y axis carries three or
more distinct labelled ticks, its label and tick labels fit (measured in the page's own fonts), the whole run
shows from t = 0 after it ends (the step at t = 1 s included), Reset leaves the time axis on the run's span
(not on where the last run stopped), and an open-loop check draws no reference line."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.lab.session_manager import SessionManager
from tests.e2e.test_browser import ARGS, CHROMIUM, _playwright, _poll, open_console, served_console

pytestmark = pytest.mark.slow

PLOTS = """() => {
  const ctx = document.createElement('canvas').getContext('2d');
  const width = (text, font) => { ctx.font = font; return ctx.measureText(text).width; };
  return Object.values(window.__viserTestpoints?.uplots || {}).filter((p) => p.chart.root.offsetParent !== null)
    .map((p) => { const u = p.chart; const y = u.axes[1]; const x = u.data[0] || [];
      return {title: u.root.querySelector('.u-title')?.textContent, ticks: (y._values || []).map(String),
              label: y.label, labelWidth: width(y.label, y.labelFont[0]), height: u.bbox.height / devicePixelRatio,
              tickWidth: Math.max(0, ...(y._values || []).map((v) => width(String(v), y.font[0]))), size: y._size,
              xmin: u.scales.x.min, xmax: u.scales.x.max, ymin: u.scales.y.min, ymax: u.scales.y.max,
              n: x.length, t0: x[0], t1: x[x.length - 1],
              series: u.series.slice(1).map((s) => [String(s.label), s.show])}; });
}"""


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[tuple[int, SessionManager]]:
    with served_console(tmp_path) as served:
        yield served


def _plots(page: Any) -> list[dict[str, Any]]:
    return page.evaluate(PLOTS)


def _readable(plots: list[dict[str, Any]]) -> None:
    assert plots
    for p in plots:
        assert len(p["ticks"]) >= 3 and len(set(p["ticks"])) == len(p["ticks"]), p
        assert p["labelWidth"] <= p["height"], p  # the y label runs along the plot: it must fit its height
        assert p["tickWidth"] <= p["size"] - 15, p  # tick labels beside their ticks (uPlot's 10 px tick + gap)


def _finish(session: Any) -> None:
    with session.lock:
        session.advance_now(session.scenario.timing.duration - session.t + 0.01)


def test_plots_read_whole_runs_and_reset(lab: tuple[int, SessionManager]) -> None:
    port, manager = lab
    with _playwright()() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page, session = open_console(browser, port, manager, height=1400, session_timeout=180.0)
            page.get_by_text("Live plots").first.wait_for(timeout=120_000)
            _finish(session)  # the default 20 s run with its steps at t = 1 s
            _poll(lambda: all(p["n"] > 100 and p["t1"] > 19.9 for p in _plots(page)), 60.0, "the whole run drawn")
            done = _plots(page)
            _readable(done)
            for p in done:
                assert p["t0"] == pytest.approx(0.0, abs=0.05) and (p["xmin"], p["xmax"]) == (0.0, 20.0), p

            page.get_by_role("button", name="Reset", exact=True).click()
            _poll(lambda: all(p["n"] < 5 for p in _plots(page)), 60.0, "the plots emptied by Reset")
            for p in _plots(page):
                assert (p["xmin"], p["xmax"]) == (0.0, 20.0), p  # the run's span, not where the last one stopped
            _readable(_plots(page))

            page.get_by_role("button", name="Arm falls from vertical", exact=True).click()  # open loop, 30 s
            _poll(lambda: session.test_name == "v1_arm_vertical", 60.0, "the check loaded")
            _finish(session)
            _poll(lambda: any(p["t1"] > 29.9 for p in _plots(page)), 60.0, "the check's whole run drawn")
            checked = _plots(page)
            _readable(checked)
            for p in checked:
                assert (p["xmin"], p["xmax"]) == (0.0, 30.0), p
                if "position and reference" in (p["title"] or ""):
                    assert ["position", True] in p["series"] and not any(s[0].startswith("reference") and s[1]
                                                                        for s in p["series"]), p
            shoulder = next(p for p in checked if (p["title"] or "").startswith("shoulder"))
            assert shoulder["ymin"] <= -1.571 and any(float(t.replace("−", "-")) <= -1.5 for t in shoulder["ticks"]), \
                shoulder  # "watch the shoulder settle at -1.571 rad": a tick to read it by
        finally:
            browser.close()

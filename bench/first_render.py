"""First render of the console in headless Chromium: page open -> connected -> robot drawn -> controls ready,
for one tab and then for several opened at once, beside the machine's sleep-loop baseline measured in the
same run (a 10 ms sleep's lateness, idle and while the tabs open) and the load average.

    python bench/first_render.py                 # one tab, then four at once
    python bench/first_render.py --tabs 1,4 --repeats 2

Stages, per tab, in seconds from the page's request:

* ``html``: DOMContentLoaded (viser's single-file client: its script parsed);
* ``connected``: the page no longer says "Connecting..." (the websocket is open);
* ``robot``: the robot's scene node exists (``/mmlab/robot/...`` visuals, via viser's test hook);
* ``buttons``: the thesis checks' buttons are on the page (the tab's GUI built);
* ``controls``: and the status line is live (the tab's first status frame published): controls ready.

Targets (issue 24, a quiet machine): one tab <= 3 s, the fourth of four opened together <= 8 s.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench._harness import SleepLoop, running_server
from bench._options import counts, positive

CHROMIUM = os.environ.get("MMLAB_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--no-first-run", "--disable-sync"]
ROBOT = ("() => Object.keys(window.__viserMutable?.nodeRefFromName || {})"
         ".some((n) => n.startsWith('/mmlab/robot/base_link_visual'))")
BUTTONS = "() => document.body.innerText.includes('Arm falls from vertical')"
STATUS = "() => / · t = [0-9.]+ \\/ /.test(document.body.innerText)"


async def _one_tab(browser: object, url: str, timeout: float) -> dict[str, float]:
    page = await browser.new_page(viewport={"width": 1600, "height": 1000})  # type: ignore[attr-defined]
    t0 = time.perf_counter()
    stages: dict[str, float] = {}
    try:
        await page.goto(url, wait_until="domcontentloaded", timeout=timeout * 1e3)
        stages["html"] = time.perf_counter() - t0
        await page.wait_for_function("() => document.body && !document.body.innerText.includes('Connecting')",
                                     timeout=timeout * 1e3)
        stages["connected"] = time.perf_counter() - t0
        await page.wait_for_function(ROBOT, timeout=timeout * 1e3)
        stages["robot"] = time.perf_counter() - t0
        await page.wait_for_function(BUTTONS, timeout=timeout * 1e3)
        stages["buttons"] = time.perf_counter() - t0
        await page.wait_for_function(STATUS, timeout=timeout * 1e3)
        stages["controls"] = time.perf_counter() - t0
    finally:
        stages["_page"] = page  # type: ignore[assignment]
    return stages


async def _round(url: str, tabs: int, timeout: float) -> list[dict[str, float]]:
    from playwright.async_api import async_playwright

    async with async_playwright() as pw:
        browser = await pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            results = await asyncio.gather(*(_one_tab(browser, url, timeout) for _ in range(tabs)))
            for r in results:
                await r.pop("_page").close()  # type: ignore[attr-defined]
            return list(results)
        finally:
            await browser.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Time the console's first render in headless Chromium.")
    parser.add_argument("--tabs", type=counts(8), default=[1, 4], help="tabs opened at once per round (default 1,4)")
    parser.add_argument("--repeats", type=positive(int, 10), default=1, help="rounds per tab count (default 1)")
    parser.add_argument("--timeout", type=positive(float, 600.0), default=300.0, help="s a tab may take (default 300)")
    args = parser.parse_args(argv)
    if not Path(CHROMIUM).exists():
        parser.error(f"no Chromium at {CHROMIUM} (apt-get install chromium, or set MMLAB_CHROMIUM)")
    with SleepLoop() as idle:
        time.sleep(2.0)
    print(f"machine: load average {os.getloadavg()[0]:.2f}; sleep-loop baseline idle: {idle.summary()}")
    with running_server(max_sessions=12, max_sessions_per_client=12) as (_base, app):
        port = app.state.viser_port
        url = f"http://127.0.0.1:{port}/"
        for n in args.tabs:
            for k in range(int(args.repeats)):
                with SleepLoop() as during:
                    start = time.perf_counter()
                    results = asyncio.run(_round(url, int(n), float(args.timeout)))
                    took = time.perf_counter() - start
                ordered = sorted(results, key=lambda r: r["controls"])
                for i, r in enumerate(ordered, 1):
                    print(f"{n} tab(s) at once, round {k + 1}, tab {i} (by finish): html {r['html']:.2f} s, "
                          f"connected {r['connected']:.2f} s, robot drawn {r['robot']:.2f} s, buttons {r['buttons']:.2f} s, "
                          f"controls ready (status line live) {r['controls']:.2f} s")
                print(f"{n} tab(s): last controls ready {ordered[-1]['controls']:.2f} s (round {took:.1f} s); "
                      f"sleep-loop meanwhile: {during.summary()}; load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

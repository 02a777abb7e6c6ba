"""The instructor's class view with a class of live sessions: how often the page in headless Chromium
redraws its table (target >= 2 Hz with 8 sessions) and how fresh the run times it shows are.

Starts an mmlab server in this process (loopback, free port, no console), opens ``--sessions`` live
sessions over REST and runs them in real time, then opens ``/class/view`` with the instructor token
and counts the page's redraws (``body.dataset.updates``) over ``--seconds``. The machine's baseline is
measured in the same run: how late a bare 10 ms sleep loop in this process wakes up.

    python bench/class_view.py [--sessions 8] [--seconds 10]
"""

from __future__ import annotations

import argparse
import itertools
import os
import shutil
import sys
import threading
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _harness import INSTRUCTOR, TOKEN, percentile, running_server
from _options import positive

CHROMIUM = os.environ.get("MMLAB_CHROMIUM", "/usr/bin/chromium")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--no-first-run", "--disable-sync"]
ROWS = """() => [...document.querySelectorAll('#rows tr')].map((tr) => [tr.dataset.session, tr.children[3].innerText])"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=positive(int, 11), default=8)
    parser.add_argument("--seconds", type=positive(float, 120.0), default=10.0)
    args = parser.parse_args()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("error: playwright is not installed (pip install playwright)", file=sys.stderr)
        return 2
    if not (Path(CHROMIUM).exists() or shutil.which(CHROMIUM)):
        print(f"error: no Chromium at {CHROMIUM} (apt-get install chromium, or set MMLAB_CHROMIUM)", file=sys.stderr)
        return 2
    with running_server(console=False, max_sessions_per_client=100) as (base, app), \
            httpx.Client(base_url=base, timeout=30.0) as http:
        for _ in range(args.sessions):
            s = http.post("/sessions", json={}).json()
            http.post(f"/sessions/{s['id']}/run", headers={"X-Session-Secret": s["secret"]})
        running = sum(s.status == "running" for s in app.state.manager.list())
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
            try:
                page = browser.new_page(viewport={"width": 1400, "height": 900})
                page.goto(f"{base}/class/view", wait_until="domcontentloaded")
                page.fill("#token", TOKEN)
                page.click("#connect")
                page.wait_for_function(f"() => document.querySelectorAll('#rows tr').length === {args.sessions}",
                                       timeout=60_000)
                end = time.perf_counter() + args.seconds
                late = [0.0]

                def probe() -> None:
                    last = time.perf_counter()
                    while time.perf_counter() < end:
                        time.sleep(0.01)
                        now = time.perf_counter()
                        late.append(now - last - 0.01)
                        last = now

                prober = threading.Thread(target=probe, daemon=True)
                prober.start()
                first = int(page.evaluate("document.body.dataset.updates || 0"))
                t0 = time.perf_counter()
                seen: list[tuple[float, int]] = []
                staleness: list[float] = []
                while time.perf_counter() < end:
                    n = int(page.evaluate("document.body.dataset.updates || 0"))
                    if not seen or n != seen[-1][1]:
                        seen.append((time.perf_counter(), n))
                        shown = page.evaluate(ROWS)
                        truth = {s.id: s.t for s in app.state.manager.list()}
                        staleness.extend(truth[sid] - float(text.split(" / ")[0]) for sid, text in shown if sid in truth)
                    time.sleep(0.02)
                wall = time.perf_counter() - t0
                updates = int(page.evaluate("document.body.dataset.updates")) - first
                prober.join()
            finally:
                browser.close()
        # one timed read of the page's data source alone, beside the page
        reads = []
        for _ in range(20):
            t = time.perf_counter()
            http.get("/class", headers=INSTRUCTOR)
            reads.append(time.perf_counter() - t)
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(seen)]
    print(f"class view in headless Chromium: {args.sessions} live sessions ({running} running), {wall:.1f} s")
    print(f"machine baseline: a bare 10 ms sleep loop in the same process woke up p99 {1e3 * percentile(late, 99):.1f} ms, "
          f"max {1e3 * max(late):.1f} ms late")
    print(f"redraws: {updates / wall:.2f} per second (target >= 2; the page asks 4 per second); gap between redraws "
          f"seen p50 {1e3 * percentile(gaps, 50):.0f} ms, max {1e3 * max(gaps, default=float('nan')):.0f} ms")
    print(f"run time shown behind the sessions' own (simulated s at 1x): p50 {percentile(staleness, 50):.2f} s, "
          f"max {max(staleness, default=float('nan')):.2f} s")
    print(f"GET /class alone: p50 {1e3 * percentile(reads, 50):.1f} ms, max {1e3 * max(reads):.1f} ms")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    return 0 if updates / wall >= 2.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())

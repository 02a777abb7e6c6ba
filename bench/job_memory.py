"""Memory per job: the server's RSS while concurrent max-size headless jobs run and are saved.

Starts a server in this process (loopback, REST only) with as many job workers as jobs, submits ``--jobs``
runs of the largest size a run may have (2,000,000 samples of the whole robot: 1999.999 s at 1 kHz) with
``POST /scenarios/run?background=true``, and samples the process's RSS every 20 ms until they are all
stored. Prints the RSS of the idle server (the baseline, same run), the peak, and the growth per concurrent
job (target <= 200 MB). ``--in-memory`` also runs one job the old way (every sample in memory, then packed
into one buffer) for comparison.

    python bench/job_memory.py [--jobs 2] [--in-memory]
"""

from __future__ import annotations

import argparse
import gc
import sys
import threading
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench._harness import INSTRUCTOR, rss_mb, running_server
from bench._options import positive

MAX_RUN = {"name": "max-size", "timing": {"duration": 1999.999, "rate_hz": 1000.0}}


class PeakRss:
    """The process's highest RSS (MB) while the block runs, sampled every 20 ms."""

    def __init__(self) -> None:
        self.peak = rss_mb()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)

    def _watch(self) -> None:
        while not self._stop.wait(0.02):
            self.peak = max(self.peak, rss_mb())

    def __enter__(self) -> PeakRss:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=positive(int, 8), default=2, help="max-size jobs at once")
    parser.add_argument("--in-memory", action="store_true", help="also one job the old way, every sample in memory")
    args = parser.parse_args()
    jobs = int(args.jobs)
    with running_server(console=False, job_workers=max(2, jobs), max_jobs_per_client=jobs) as (base, app):
        with httpx.Client(base_url=base, timeout=120.0, headers=INSTRUCTOR) as http:
            assert http.post("/scenarios/run", json={**MAX_RUN, "timing": {"duration": 1.0}}).status_code == 200
            gc.collect()
            time.sleep(1.0)
            idle = rss_mb()
            started = time.perf_counter()
            with PeakRss() as peak:
                ids = []
                for _ in range(jobs):
                    r = http.post("/scenarios/run", json=MAX_RUN, params={"background": True})
                    assert r.status_code == 202, r.text
                    ids.append(r.json()["job_id"])
                views = []
                for job_id in ids:
                    while (view := http.get(f"/jobs/{job_id}").json())["status"] in ("queued", "running"):
                        time.sleep(0.2)
                    views.append(view)
            wall = time.perf_counter() - started
            for view in views:
                assert view["status"] == "done", view
                stored = app.state.store.get(view["result_url"].rsplit("/", 1)[1])
                assert stored is not None and stored.metrics["samples"] == 2_000_000, stored
            growth = peak.peak - idle
            print(f"idle server RSS {idle:.0f} MB (baseline); {jobs} concurrent 2,000,000-sample whole-robot jobs "
                  f"run and stored in {wall:.0f} s: peak RSS {peak.peak:.0f} MB, growth {growth:.0f} MB = "
                  f"{growth / jobs:.0f} MB per job (target <= 200 MB)", flush=True)
        if args.in_memory:
            from app.lab.jobs import run_headless
            from sim.scenario import Scenario

            gc.collect()
            before = rss_mb()
            with PeakRss() as peak:
                trace = run_headless(Scenario.model_validate(MAX_RUN))
                app.state.store.add(trace)
                del trace
            print(f"the old way (every sample in memory, packed into one buffer), one job: growth "
                  f"{peak.peak - before:.0f} MB", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""A class in real time with the console publishing: each session's max lag behind real time
(target <= 100 ms), the server's and the console's CPU use, and what each tab receives.

Starts an mmlab server in this process (loopback, free ports). With the
console available, ``--sessions`` headless websocket clients (bench/tabs.py,
in a child process, as browsers would be) connect to the viser port (each
tab gets its own session and GUI from the console, and receives every
scene/plot update, like a browser); without it the sessions
come from POST /sessions. Every session then gets a long whole-robot
scenario over REST (instructor token) and runs for ``--seconds`` under the
manager's tick thread. Lag of a session = wall time since its run started
(taken just before POST /run) minus simulated time, sampled every 20 ms.
The figures include whatever else the machine runs: the load average and a bare sleep loop's
lateness (the baseline) are printed beside them. The session cap is raised to the sessions asked
for plus the instructor's reserved places, so every tab gets a session.

    python bench/sessions_load.py [--sessions 8] [--seconds 60]
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _harness import INSTRUCTOR, percentile, process_cpu, running_server
from _options import positive
from tabs import TabsProcess

from app.settings import Settings


def long_scenario(seconds: float, k: int) -> dict[str, Any]:
    """Whole robot, PD at 1 kHz, encoder noise, steps on every axis (varied per session)."""
    return {
        "name": f"load-{k}", "model": "mobile_manipulator",
        "controller": {"kind": "ctp_wholebody" if k % 2 else "pd", "gains": {
            "base_linear": {"kp": 40.0, "kd": 68.0}, "base_angular": {"kp": 880.0, "kd": 72.0},
            "waist": {"kp": 100.0, "kd": 10.0}, "shoulder": {"kp": 100.0, "kd": 5.0}, "elbow": {"kp": 50.0, "kd": 2.0}}},
        "reference": {"base_linear": {"kind": "step", "target": 1.0}, "waist": {"kind": "step", "target": 0.2 + 0.05 * k},
                      "shoulder": {"kind": "step", "target": 0.5}, "elbow": {"kind": "step", "target": -0.5}},
        "sensor": {"kind": "encoder", "noise_counts": 3, "seed": k},
        "timing": {"duration": seconds + 10.0, "control": "discrete", "rate_hz": 1000.0},
    }


def _open_sessions(app: Any, http: httpx.Client, n: int, seconds: float, console: bool) -> tuple[TabsProcess | None, list[str]]:
    """``n`` sessions, each with a ``seconds``-long scenario: headless console tabs (``console`` and a console
    running) or POST /sessions; the tabs' process (None without) and the session ids."""
    tabs: TabsProcess | None = None
    if app.state.console is not None and console:
        tabs = TabsProcess(app.state.viser_port, n)
        deadline = time.monotonic() + 60.0  # the first start on a machine compiles the kernels
        while len(app.state.console.session_ids()) < n and time.monotonic() < deadline:
            time.sleep(0.05)
        ids = app.state.console.session_ids()
        print(f"console: {len(ids)} headless tabs connected, each with its own session")
    else:
        ids = [http.post("/sessions", headers=INSTRUCTOR).json()["id"] for _ in range(n)]
        print("console not available: sessions created over REST, no publishing")
    for k, sid in enumerate(ids):
        r = http.put(f"/sessions/{sid}/scenario", json=long_scenario(seconds, k), headers=INSTRUCTOR)
        assert r.status_code == 200, r.text
    return tabs, ids


def _report_publishing(received: list, wall: float, console_cpu: float) -> None:
    """Print what the console sent each tab (messages/s, MB/s) and its CPU per tab over ``wall`` seconds."""
    tabs_n = len(received)
    msgs = sum(m for m, _, _ in received)
    mb = sum(b for _, b, _ in received) / 1e6
    per_tab = [b / wall / 1e6 for _, b, _ in received]
    print(f"console published {msgs / wall / tabs_n:.0f} messages/s and {mb / wall / tabs_n:.3f} MB/s per tab "
          f"(largest tab {max(per_tab):.3f} MB/s; target <= 0.2 MB/s)")
    print(f"console CPU per tab: {100 * console_cpu / wall / tabs_n:.2f} % of one core "
          f"({1e3 * console_cpu / wall / tabs_n:.1f} ms per s)")
    errors = {e for _, _, e in received if e}
    if errors:
        print(f"client errors: {errors}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=positive(int, 64), default=8)
    parser.add_argument("--seconds", type=positive(float, 600.0), default=60.0)
    parser.add_argument("--no-console", action="store_true", help="REST sessions only, no viser console")
    parser.add_argument("--switch-interval", type=positive(float, 0.1),
                        help="override sys.setswitchinterval (s) for the experiment")
    args = parser.parse_args()
    if args.switch_interval:
        sys.setswitchinterval(args.switch_interval)
    defaults = Settings.model_fields
    reserved = int(defaults["instructor_slots"].default)  # places only the instructor may take
    cap = max(int(defaults["max_sessions"].default), args.sessions + reserved)
    server = running_server(max_sessions=cap, console=not args.no_console)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores before the run")
    with server as (base, app), httpx.Client(base_url=base, timeout=10.0) as http:
        tabs, ids = _open_sessions(app, http, args.sessions, args.seconds, not args.no_console)
        sessions = [app.state.manager.get(sid) for sid in ids]
        console_pid = getattr(app.state.console, "pid", None)
        cpu0, console0, wall0 = os.times(), process_cpu(console_pid), time.perf_counter()
        starts = {}
        for s in sessions:
            starts[s.id] = time.perf_counter()  # before the request: a conservative (larger) lag
            http.post(f"/sessions/{s.id}/run", headers=INSTRUCTOR)
        lags: dict[str, list[float]] = {s.id: [] for s in sessions}
        end = time.perf_counter() + args.seconds
        jitter = [0.0]

        def probe() -> None:
            """Baseline in the same run: how late does a bare 10 ms sleep wake up on this machine?"""
            last = time.perf_counter()
            while time.perf_counter() < end:
                time.sleep(0.01)
                now = time.perf_counter()
                jitter[0] = max(jitter[0], now - last - 0.01)
                last = now

        prober = threading.Thread(target=probe, daemon=True)
        prober.start()
        while time.perf_counter() < end:
            now = time.perf_counter()
            for s in sessions:
                lags[s.id].append((now - starts[s.id]) * s.speed - s.sim.t)
            time.sleep(0.02)
        wall = time.perf_counter() - wall0
        cpu1, console1 = os.times(), process_cpu(console_pid)
        statuses = [s.status for s in sessions]
        received = tabs.stop() if tabs is not None else []

    server_cpu = (cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)
    print(f"{len(sessions)} sessions for {wall:.1f} s (statuses: {', '.join(sorted(set(statuses)))})")
    print(f"machine baseline: a bare 10 ms sleep loop in the same process woke up to {1e3 * jitter[0]:.1f} ms late")
    worst = 0.0
    for i, s in enumerate(sessions):
        values = lags[s.id]
        worst = max(worst, max(values))
        at = 0.02 * values.index(max(values))
        print(f"  session {i} ({s.scenario.controller.kind:<13}) max lag {1e3 * max(values):6.1f} ms (at ~{at:4.1f} s)   "
              f"p99 {1e3 * percentile(values, 99):6.1f} ms   median {1e3 * percentile(values, 50):5.1f} ms")
    print(f"worst lag {1e3 * worst:.1f} ms (target <= 100 ms)")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    console_cpu = console1 - console0
    console_part = "" if console_pid is None else f", console process {100 * console_cpu / wall:.0f} %"
    print(f"CPU: server {100 * server_cpu / wall:.0f} % of one core{console_part} ({os.cpu_count()} cores; "
          "the tabs run in another process)")
    if received:
        _report_publishing(received, wall, console_cpu)
    if len(sessions) < args.sessions:
        print(f"only {len(sessions)} of {args.sessions} sessions started: the measurement does not count")
    ok = len(sessions) == args.sessions and worst <= 0.100 and all(st == "running" for st in statuses)
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

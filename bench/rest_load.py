"""REST under load: scripted traffic at a steady rate while N live sessions stream to their console tabs.

Starts an mmlab server in this process (loopback, free ports; bench/_harness.py)
and, as bench/sessions_load.py does, ``--sessions`` headless websocket tabs
(bench/tabs.py, in a child process) on the console (each gets its own session, GUI and every scene/plot update) running
a long whole-robot scenario in real time. A separate client process then sends
REST requests on an open-loop schedule: request i is due at start + i / rate,
whatever happened to the earlier ones, and its latency is counted from that due
time, so a stalled server shows up as latency instead of as fewer requests
(no coordinated omission). The mix: session snapshot (GET), gains (PUT), stored
runs (GET), stability check (GET), disturbance (POST), each on a random session
with the instructor token.

Printed: REST latency p50/p99/max (ms) from each request's due time and from
the moment it was sent, errors (any non-2xx or exception), how late the client
itself sent (its own health), the wake-up lateness of a 10 ms sleep loop in a
process of its own (the machine's baseline), and each session's max lag behind
real time (wall time since its run started minus simulated time, sampled every
20 ms). Target: 0 errors, p99 < 100 ms at 50 requests/s with 8 sessions.
Real time is judged two ways: strictly (no lag sample over 100 ms, which this
machine's own stalls can break for an idle process) and by pace (p99 and final
lag <= 100 ms). ``--find-max`` runs 20 s steps at 4, 6, 8, 10, 12 sessions (a
fresh server each, stopping at the first step that loses pace) and reports the
largest count meeting each.
The figures include whatever else the machine runs: note its load.

    pip install -e ".[test,bench]"   # the client uses aiohttp
    python bench/rest_load.py [--sessions 8] [--rate 50] [--seconds 60] [--no-console]
    python bench/rest_load.py --find-max [--steps 4,6,8,10,12] [--step-seconds 20]
"""

from __future__ import annotations

import argparse
import asyncio
import importlib.util
import multiprocessing as mp
import os
import random
import sys
import threading
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from _options import counts, positive

BENCH = Path(__file__).resolve().parent
LAG_TARGET_S = 0.100
P99_TARGET_S = 0.100
MIX: tuple[tuple[str, float], ...] = (("snapshot", 0.40), ("gains", 0.20), ("runs", 0.15), ("stability", 0.15),
                                      ("disturbance", 0.10))
"""Request kinds and their shares of the traffic."""
BASE_GAINS = {"waist": (100.0, 10.0), "shoulder": (100.0, 5.0), "elbow": (50.0, 2.0)}
"""Arm gains of the bench scenario (kp, kd); PUT /gains scales them by 0.8-1.25."""


# ----- the client process (no server imports: it only speaks HTTP) -----------------------------------------
def plan(ids: list[str], rate: float, seconds: float, seed: int = 1) -> list[tuple[float, str, str, str, Any]]:
    """The schedule: (due time after start (s), kind, method, path, JSON body or None) per request."""
    rng = random.Random(seed)
    kinds, weights = zip(*MIX, strict=True)
    out = []
    for i in range(int(rate * seconds)):
        sid = rng.choice(ids)
        kind = rng.choices(kinds, weights)[0]
        if kind == "snapshot":
            req = ("GET", f"/sessions/{sid}", None)
        elif kind == "gains":
            axis = rng.choice(tuple(BASE_GAINS))
            kp, kd = BASE_GAINS[axis]
            scale = rng.uniform(0.8, 1.25)
            req = ("PUT", f"/sessions/{sid}/gains", {axis: {"kp": kp * scale, "kd": kd * scale}})
        elif kind == "runs":
            req = ("GET", "/runs?limit=50", None)
        elif kind == "stability":
            req = ("GET", f"/sessions/{sid}/stability", None)
        else:
            axis = rng.choice(tuple(BASE_GAINS))
            req = ("POST", f"/sessions/{sid}/disturbances", {"kind": "axis", "axis": axis, "magnitude": rng.uniform(-0.5, 0.5),
                                                            "t0": 0.0, "t1": 0.05})
        out.append((i / rate, kind, *req))
    return out


async def _drive(base: str, headers: dict[str, str], schedule: list[tuple[float, str, str, str, Any]],
                 timeout: float) -> dict[str, Any]:
    import aiohttp  # C-accelerated HTTP: the client's own cost must stay small beside the server's

    latencies: list[float] = []
    served: list[float] = []
    send_late: list[float] = []
    errors: dict[str, int] = {}
    per_kind: dict[str, list[float]] = {}
    connector = aiohttp.TCPConnector(limit=200)
    async with aiohttp.ClientSession(base, headers=headers, connector=connector,
                                     timeout=aiohttp.ClientTimeout(total=timeout)) as client:
        async with client.get("/health") as r:  # open a connection before the clock starts
            await r.read()

        async def fire(due: float, kind: str, method: str, path: str, body: Any) -> None:
            sent = time.perf_counter()
            send_late.append(sent - due)
            try:
                async with client.request(method, path, json=body) as r:
                    await r.read()
                    ok, what = 200 <= r.status < 300, f"{kind}: HTTP {r.status}"
            except Exception as exc:  # counted, the schedule goes on
                ok, what = False, f"{kind}: {type(exc).__name__}"
            now = time.perf_counter()
            elapsed = now - due
            latencies.append(elapsed)
            served.append(now - sent)
            per_kind.setdefault(kind, []).append(elapsed)
            if not ok:
                errors[what] = errors.get(what, 0) + 1

        start = time.perf_counter() + 0.1
        tasks = []
        for offset, kind, method, path, body in schedule:
            due = start + offset
            delay = due - time.perf_counter()
            if delay > 0:
                await asyncio.sleep(delay)
            tasks.append(asyncio.create_task(fire(due, kind, method, path, body)))
        await asyncio.gather(*tasks)
        wall = time.perf_counter() - start
    return {"latencies": latencies, "served": served, "send_late": send_late, "errors": errors, "per_kind": per_kind, "wall": wall}


def client_main(conn: Connection, base: str, headers: dict[str, str], ids: list[str], rate: float, seconds: float,
                timeout: float) -> None:
    """Child process: wait for "go", run the schedule, send the results back.

    The collector is off while it runs: the client's own pauses must not count as the server's latency."""
    import gc

    schedule = plan(ids, rate, seconds)
    import aiohttp  # noqa: F401  (imported before the clock starts)

    gc.collect()
    gc.freeze()
    gc.disable()
    conn.send("ready")
    conn.recv()
    conn.send(asyncio.run(_drive(base, headers, schedule, timeout)))


def machine_probe_main(conn: Connection, seconds: float) -> None:
    """Child process: sleep 10 ms at a time for ``seconds``; send back how late each wake-up was (s).

    Nothing of the server runs in it: its lateness is this machine's own (stalled virtual CPUs, scheduling)."""
    late = []
    last = time.perf_counter()
    end = last + seconds
    while last < end:
        time.sleep(0.01)
        now = time.perf_counter()
        late.append(now - last - 0.01)
        last = now
    conn.send(late)


# ----- the server side --------------------------------------------------------------------------------------
@dataclass
class StepResult:
    """One load step: sessions, REST figures (s) and per-session max lag (s)."""

    sessions: int
    rate: float
    seconds: float
    latencies: list[float]
    served: list[float]
    """Latency from the moment the client sent each request (s): the server's response time alone."""
    send_late: list[float]
    errors: dict[str, int]
    per_kind: dict[str, list[float]]
    max_lags: list[float]
    p99_lags: list[float]
    """Per session: the 99th percentile of its lag samples (s)."""
    end_lags: list[float]
    """Per session: its lag at the last sample (s); a session that fell behind for good shows it here."""
    statuses: list[str]
    controllers: list[str]
    tab_errors: set[str] = field(default_factory=set)
    load: float = 0.0
    server_cpu: float = 0.0
    """CPU seconds per wall second of the server process, over the traffic."""
    probe_late: float = 0.0
    """Latest wake-up of a bare 10 ms sleep loop in the server process (s): the machine and GIL baseline."""
    machine_late: list[float] = field(default_factory=list)
    """Wake-up lateness of a 10 ms sleep loop in a process of its own (s): the machine alone."""
    console_cpu: float | None = None
    """CPU seconds per wall second of the console process (None: the console runs in the server's)."""
    tabs_cpu: float = 0.0
    """CPU seconds per wall second of the headless tabs' process (what browsers elsewhere would spend)."""

    @property
    def error_count(self) -> int:
        return sum(self.errors.values())

    @property
    def worst_lag(self) -> float:
        return max(self.max_lags, default=float("inf"))

    @property
    def worst_p99_lag(self) -> float:
        return max(self.p99_lags, default=float("inf"))

    def _healthy(self) -> bool:
        return self.error_count == 0 and len(self.max_lags) == self.sessions and all(s == "running" for s in self.statuses)

    def holds(self) -> bool:
        """Strict real time: no lag sample over 100 ms, every session still running, 0 REST errors."""
        return self._healthy() and self.worst_lag <= LAG_TARGET_S

    def keeps_pace(self) -> bool:
        """Real time up to the machine's own stalls: p99 lag and end lag <= 100 ms, running, 0 errors."""
        return self._healthy() and self.worst_p99_lag <= LAG_TARGET_S and max(self.end_lags, default=0.0) <= LAG_TARGET_S


def _prepare_sessions(app: Any, http: Any, sessions: int, seconds: float) -> tuple[Any, list[str], list[Any]]:
    """``sessions`` sessions ready to run: headless console tabs (or POST /sessions without a console), each
    with a long scenario, three stored runs for GET /runs, and every route called once (not measured).
    Returns the tabs' process (None without a console), the session ids and the live sessions."""
    sys.path.insert(0, str(BENCH))
    from _harness import INSTRUCTOR
    from sessions_load import long_scenario
    from tabs import TabsProcess

    tabs: TabsProcess | None = None
    console_pid = getattr(app.state.console, "pid", None)
    if app.state.console is not None:
        tabs = TabsProcess(app.state.viser_port, sessions)
        deadline = time.monotonic() + 30.0
        while len(app.state.console.session_ids()) < sessions and time.monotonic() < deadline:
            time.sleep(0.05)
        ids = app.state.console.session_ids()
        where = "a process of its own" if console_pid is not None else "the server's process"
        print(f"  console (in {where}): {len(ids)} headless tabs connected, each with its own session", flush=True)
    else:
        ids = [http.post("/sessions", headers=INSTRUCTOR).json()["id"] for _ in range(sessions)]
        print("  console not available: sessions created over REST, no publishing", flush=True)
    for k, sid in enumerate(ids):
        r = http.put(f"/sessions/{sid}/scenario", json=long_scenario(min(290.0, 2.0 * seconds + 20.0), k), headers=INSTRUCTOR)
        assert r.status_code == 200, r.text
    seed = {"name": "seed", "model": "arm", "timing": {"duration": 0.5}}
    for _ in range(3):  # something for GET /runs to list
        assert http.post("/scenarios/run", json=seed).status_code == 200
    live = [app.state.manager.get(sid) for sid in ids]
    warm_up = {kind: (method, path, body) for _, kind, method, path, body in reversed(plan(ids, 200.0, 1.0, seed=2))}
    for method, path, body in warm_up.values():  # every route once before the clock starts, not measured
        http.request(method, path, json=body, headers=INSTRUCTOR)
    return tabs, ids, live


def run_step(sessions: int, rate: float, seconds: float, timeout: float, console: bool = True,
             console_process: bool = True) -> StepResult:
    """A fresh server, ``sessions`` tabs running, ``seconds`` of REST traffic at ``rate`` requests/s
    (``console=False``: sessions from POST /sessions, nothing published; ``console_process=False``: the
    console in the server's process)."""
    import httpx

    sys.path.insert(0, str(BENCH))
    from _harness import INSTRUCTOR, percentile, process_cpu, running_server

    with running_server(max_sessions=max(12, sessions), console=console, console_process=console_process) as (base, app), \
            httpx.Client(base_url=base, timeout=30.0) as http:
        console_pid = getattr(app.state.console, "pid", None)
        tabs, ids, live = _prepare_sessions(app, http, sessions, seconds)

        ctx = mp.get_context("spawn")
        here, there = ctx.Pipe()
        client = ctx.Process(target=client_main, args=(there, base, INSTRUCTOR, ids, rate, seconds, timeout),
                             name="rest-load-client", daemon=True)
        client.start()
        if not here.poll(60.0) or here.recv() != "ready":
            raise RuntimeError("the load client did not start")
        starts: dict[str, float] = {}
        for s in live:
            starts[s.id] = time.perf_counter()  # before the request: a conservative (larger) lag
            http.post(f"/sessions/{s.id}/run", headers=INSTRUCTOR)
        probe_here, probe_there = ctx.Pipe()
        machine = ctx.Process(target=machine_probe_main, args=(probe_there, seconds), name="machine-probe", daemon=True)
        machine.start()
        here.send("go")
        tabs_pid = None if tabs is None else tabs.pid
        cpu0, console0, tabs0, wall0 = os.times(), process_cpu(console_pid), process_cpu(tabs_pid), time.perf_counter()
        lags: dict[str, list[float]] = {s.id: [] for s in live}
        late = [0.0]
        done = threading.Event()

        def probe() -> None:
            last = time.perf_counter()
            while not done.is_set():
                time.sleep(0.01)
                now = time.perf_counter()
                late[0] = max(late[0], now - last - 0.01)
                last = now

        prober = threading.Thread(target=probe, name="bench-probe", daemon=True)
        prober.start()
        while not here.poll(0.02):
            now = time.perf_counter()
            for s in live:
                if s.status == "running":
                    lags[s.id].append((now - starts[s.id]) * s.speed - s.sim.t)
        out = here.recv()
        cpu1, console1, tabs1 = os.times(), process_cpu(console_pid), process_cpu(tabs_pid)
        wall = time.perf_counter() - wall0
        done.set()
        client.join(10.0)
        machine_late = probe_here.recv() if probe_here.poll(30.0) else []
        machine.join(10.0)
        statuses = [s.status for s in live]
        controllers = [s.scenario.controller.kind for s in live]
        tab_errors = {e for _, _, e in (tabs.stop() if tabs is not None else []) if e}
    cpu = (cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)
    return StepResult(sessions, rate, seconds, out["latencies"], out["served"], out["send_late"], out["errors"], out["per_kind"],
                      [max(lags[s.id], default=0.0) for s in live], [percentile(lags[s.id], 99) for s in live],
                      [lags[s.id][-1] if lags[s.id] else 0.0 for s in live], statuses, controllers, tab_errors,
                      os.getloadavg()[0], cpu / wall, late[0], machine_late,
                      None if console_pid is None else (console1 - console0) / wall, (tabs1 - tabs0) / wall)


def ms(x: float) -> str:
    return f"{1e3 * x:6.1f}"


def report(step: StepResult, per_session: bool = True) -> None:
    from _harness import percentile

    lat = step.latencies
    print(f"  REST: {len(lat)} requests due at {step.rate:g}/s over {step.seconds:g} s: p50 {ms(percentile(lat, 50))} ms   "
          f"p99 {ms(percentile(lat, 99))} ms   max {ms(max(lat, default=float('nan')))} ms   errors {step.error_count}")
    for kind, values in sorted(step.per_kind.items()):
        print(f"    {kind:<12} n={len(values):<5} p50 {ms(percentile(values, 50))} ms   p99 {ms(percentile(values, 99))} ms   "
              f"max {ms(max(values))} ms")
    if step.errors:
        print(f"    errors: {', '.join(f'{k} x{v}' for k, v in sorted(step.errors.items()))}")
    srv = step.served
    print(f"  from the moment each was sent (the server's response time): p50 {ms(percentile(srv, 50))} ms   "
          f"p99 {ms(percentile(srv, 99))} ms   max {ms(max(srv, default=float('nan')))} ms")
    print(f"  client sent up to {ms(max(step.send_late, default=0.0)).strip()} ms after the due time "
          f"(p99 {ms(percentile(step.send_late, 99)).strip()} ms): above a few ms the client itself was stalled")
    ml = step.machine_late
    print(f"  machine baseline: a 10 ms sleep loop in a process of its own woke up p50 {ms(percentile(ml, 50)).strip()} ms, "
          f"p99 {ms(percentile(ml, 99)).strip()} ms, max {ms(max(ml, default=float('nan'))).strip()} ms late")
    if per_session:
        for i, (lag, p99, kind, status) in enumerate(zip(step.max_lags, step.p99_lags, step.controllers, step.statuses,
                                                         strict=True)):
            print(f"  session {i:2d} ({kind:<13}) max lag {ms(lag)} ms   p99 {ms(p99)} ms   {status}")
    print(f"  worst session lag {ms(step.worst_lag).strip()} ms, worst p99 lag {ms(step.worst_p99_lag).strip()} ms, "
          f"worst lag at the end {ms(max(step.end_lags, default=0.0)).strip()} ms (target <= {LAG_TARGET_S * 1e3:.0f} ms)")
    print(f"  server process CPU {100 * step.server_cpu:.0f} % of one core; a bare 10 ms sleep loop in it woke up to "
          f"{ms(step.probe_late).strip()} ms late; load average {step.load:.2f} on {os.cpu_count()} cores")
    if step.console_cpu is not None:
        print(f"  console process CPU {100 * step.console_cpu:.0f} % of one core")
    if step.tabs_cpu:
        print(f"  headless tabs' process CPU {100 * step.tabs_cpu:.0f} % of one core (browsers on other machines in a class)")
    if step.tab_errors:
        print(f"  tab errors: {step.tab_errors}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=positive(int, 64), default=8)
    parser.add_argument("--rate", type=positive(float, 1000.0), default=50.0, help="REST requests per second (open loop)")
    parser.add_argument("--seconds", type=positive(float, 600.0), default=60.0, help="length of the REST traffic (s)")
    parser.add_argument("--timeout", type=positive(float, 60.0), default=10.0,
                        help="per-request timeout (s); a timeout is an error")
    parser.add_argument("--no-console", action="store_true", help="REST sessions only, no viser console (to separate costs)")
    parser.add_argument("--console-in-server", action="store_true",
                        help="the console in the server's process (as with MMLAB_CONSOLE_PROCESS=false), to compare")
    parser.add_argument("--find-max", action="store_true", help="step up the sessions; report the most that hold real time")
    parser.add_argument("--steps", type=counts(64), default=[4, 6, 8, 10, 12], help="--find-max: session counts to try, in order")
    parser.add_argument("--step-seconds", type=positive(float, 600.0), default=20.0, help="--find-max: seconds per step")
    args = parser.parse_args()
    if importlib.util.find_spec("aiohttp") is None:
        parser.exit(2, "rest_load: the load client needs aiohttp, from the bench extra: pip install -e '.[test,bench]'\n")
    sys.path.insert(0, str(BENCH))
    from _harness import percentile

    if not args.find_max:
        print(f"{args.sessions} sessions, REST at {args.rate:g} requests/s for {args.seconds:g} s", flush=True)
        step = run_step(args.sessions, args.rate, args.seconds, args.timeout, not args.no_console, not args.console_in_server)
        report(step)
        due, sent = percentile(step.latencies, 99), percentile(step.served, 99)
        rest_ok = step.error_count == 0 and due < P99_TARGET_S
        print(f"REST target (0 errors, p99 < {P99_TARGET_S * 1e3:.0f} ms): {'PASS' if rest_ok else 'FAIL'} from the due times "
              f"(p99 {1e3 * due:.1f} ms); {'PASS' if step.error_count == 0 and sent < P99_TARGET_S else 'FAIL'} from the "
              f"send times (p99 {1e3 * sent:.1f} ms)")
        print(f"real time: {'holds' if step.holds() else 'does not hold'} strictly (every lag sample <= "
              f"{LAG_TARGET_S * 1e3:.0f} ms); {'keeps' if step.keeps_pace() else 'does not keep'} pace (p99 and final lag "
              f"<= {LAG_TARGET_S * 1e3:.0f} ms)")
        return 0 if rest_ok else 1
    strict: int | None = None
    pace: int | None = None
    for n in args.steps:
        print(f"step: {n} sessions, REST at {args.rate:g} requests/s for {args.step_seconds:g} s", flush=True)
        step = run_step(n, args.rate, args.step_seconds, args.timeout, not args.no_console, not args.console_in_server)
        report(step, per_session=False)
        print(f"  -> real time {'held' if step.holds() else 'not held'} strictly, pace {'kept' if step.keeps_pace() else 'lost'}",
              flush=True)
        if step.holds() and strict == pace:
            strict = n
        if not step.keeps_pace():
            break
        pace = n
    none = "none of the steps"
    print(f"largest session count with 0 REST errors at {args.rate:g} requests/s that keeps pace (p99 and final lag <= "
          f"{LAG_TARGET_S * 1e3:.0f} ms): {pace if pace is not None else none}; that holds every lag sample <= "
          f"{LAG_TARGET_S * 1e3:.0f} ms: {strict if strict is not None else none}")
    return 0 if pace is not None else 1


if __name__ == "__main__":
    sys.exit(main())

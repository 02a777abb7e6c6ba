"""Fair share under abuse: /health and a light client's latency while one client attacks a running server.

Runs a server in this process (loopback, REST only) and, one at a time: the stiff adaptive job (whole-body
CTP, gains 1e7, ROS2 at rtol 1e-10 over 3600 s) with another client's short run beside it; three 10 MB
bodies; 2 sessions x 25 concurrent 300 s advances; 8 heavy live sessions at 4x beside a light one;
two downloads of a 2,000,000-sample run at once; hostile control laws (escapes refused with 422) with a fresh
law near the size limit to compile every few requests. Prints /health p50/p99 during each, with the same
probe on the idle server and a bare 10 ms sleep loop as the machine's baseline (measured in the same run:
on a shared machine the figures move with its load). The attacker and the light client come from
different loopback addresses (127.0.0.1 and 127.0.0.2), so the server sees two clients.

    python bench/abuse.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench._harness import INSTRUCTOR, SleepLoop, max_size_run, percentile, rss_mb, running_server
from bench._options import positive

LIGHT = "127.0.0.2"
HOSTILE_LAWS = [
    "tau = __import__('os')", "tau = ().__class__", "x = q.__class__.__bases__\ntau = e",
    "__import__('os').system('true')\ntau = e", "x = [y for y in q]\ntau = e", "f = lambda z: z\ntau = e",
    "tau = e ** 99999", "x = 9 ** 9 ** 9\ntau = e", "tau = " + " + ".join(["e"] * 100_000),
    "tau = " + "(" * 500 + "e" + ")" * 500, "tau = max(" + ", ".join(["e"] * 1000) + ")",
    "A = M(q)\n" + "A = A @ A @ A @ A\n" * 20 + "tau = A @ e", "tau = foo", "tau = eval('1')",
    "tau = open('/etc/passwd')", "tau = getattr(q, 'x')", "import os\ntau = e",
    "for i in q:\n    pass\ntau = e", "x = f'{q}'\ntau = e",
]
"""Escape attempts of the language's test suite (tests/sim/test_custom_law_escape.py), each refused with 422:
the issue's list (``__import__``, attribute access, comprehension, lambda, huge exponents, a 10^5-term
expression, deep nesting, unknown names) and the calls, imports, loops and strings a student might try."""


class Probe:
    """GET /health every 20 ms from the light client's address; latencies in s. Also the sleep-loop baseline."""

    def __init__(self, base: str) -> None:
        self.base = base
        self.samples: list[float] = []
        self.baseline = SleepLoop()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._health, daemon=True)]

    def _health(self) -> None:
        transport = httpx.HTTPTransport(local_address=LIGHT)
        with httpx.Client(base_url=self.base, transport=transport, timeout=60.0) as http:
            while not self._stop.is_set():
                t0 = time.perf_counter()
                http.get("/health")
                self.samples.append(time.perf_counter() - t0)
                self._stop.wait(0.02)

    def __enter__(self) -> Probe:
        self.baseline.__enter__()
        for t in self._threads:
            t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(60)
        self.baseline.__exit__(*exc)

    def line(self, name: str) -> str:
        s = self.samples
        return (f"{name:<34} /health p50 {1e3 * percentile(s, 50):6.1f} ms  p99 {1e3 * percentile(s, 99):7.1f} ms  "
                f"max {1e3 * max(s, default=float('nan')):7.1f} ms  ({len(s)} probes; sleep-loop baseline p99 "
                f"{1e3 * percentile(self.baseline.late, 99):5.1f} ms late)")


def attack_job_scenario() -> dict[str, Any]:
    from app.lab.session import default_scenario

    data = default_scenario().model_dump(mode="json")
    data["controller"] = {"kind": "ctp_wholebody", "gains": {a: {"kp": 1e7, "kd": 1e7} for a in data["controller"]["gains"]}}
    data["sensor"] = {"kind": "encoder"}
    data["timing"] = {"duration": 3600, "rate_hz": 500, "control": "continuous", "integrator": "ros2", "rtol": 1e-10, "atol": 1e-14}
    return data


SHORT = {"name": "short", "model": "arm", "timing": {"duration": 1.0}}


def send_bodies(job: tuple[str, float]) -> list[int]:
    """POST 10 MB bodies to /sweeps for ``seconds``, one after the other; their statuses."""
    base, seconds = job
    big = b'{"axis": "elbow", "pad": "' + b"x" * (10 * 1024 * 1024) + b'"}'
    codes = []
    end = time.perf_counter() + seconds
    with httpx.Client(base_url=base, timeout=60.0) as c:
        while time.perf_counter() < end:
            try:
                codes.append(c.post("/sweeps", content=big, headers={"Content-Type": "application/json"}).status_code)
            except httpx.HTTPError:  # the connection closed mid-send (the server answered 413 and closed it)
                codes.append(0)
    return codes


def during(base: str, name: str, attack: Callable[[], str]) -> None:
    with Probe(base) as probe:
        extra = attack()
    print(probe.line(name) + (f"\n    {extra}" if extra else ""), flush=True)


@dataclass
class Attackers:
    """The running server and the two clients of the attacks: ``attacker`` (127.0.0.1) and ``light`` (127.0.0.2)."""

    base: str
    app: Any
    attacker: httpx.Client
    light: httpx.Client
    seconds: float
    """Length of each timed attack (s)."""


def job_attack(a: Attackers) -> str:
    """1: the stiff adaptive job, with another client's short run beside it."""
    t0 = time.perf_counter()
    job = a.attacker.post("/scenarios/run", json=attack_job_scenario(), params={"background": True}).json()
    time.sleep(1.0)
    s0 = time.perf_counter()
    short = a.light.post("/scenarios/run", json=SHORT)
    short_s = time.perf_counter() - s0
    while (view := a.attacker.get(f"/jobs/{job['job_id']}").json())["status"] in ("queued", "running"):
        time.sleep(0.2)
    return (f"attack job: {view['status']} after {time.perf_counter() - t0:.1f} s ({view['error']}); "
            f"another client's 1 s run answered {short.status_code} in {short_s:.2f} s")


def body_attack(a: Attackers) -> str:
    """2: 10 MB bodies from 3 processes of their own."""
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    with context.Pool(3) as pool:  # the attacker in processes of its own: its sending is not this process's
        codes = [c for batch in pool.map(send_bodies, [(a.base, a.seconds)] * 3) for c in batch]
    counts = {c: codes.count(c) for c in sorted(set(codes))}
    return f"{len(codes)} bodies of 10 MB from 3 processes: statuses {counts} (0: connection closed mid-send)"


def advance_attack(a: Attackers) -> str:
    """4: 2 sessions x 25 concurrent long advances."""
    ids = []
    for _ in range(2):
        r = a.attacker.post("/sessions").json()
        timing = {"duration": 300.0, "control": "continuous", "integrator": "radau", "substeps": 10}
        scenario = {**r["session"]["scenario"], "timing": timing}
        h = {"X-Session-Secret": r["secret"]}
        a.attacker.put(f"/sessions/{r['id']}/scenario", json=scenario, headers=h)
        ids.append((r["id"], h))
    codes: list[int] = []

    def advance(sid: str, h: dict[str, str], seconds: float) -> None:
        with httpx.Client(base_url=a.base, timeout=600.0) as c:
            r = c.post(f"/sessions/{sid}/advance", json={"seconds": seconds}, headers=h)
            codes.append((seconds, r.status_code))

    # the report's 300 s (over the request budget) and 100 s (under it: the work pool admits or says busy)
    threads = [threading.Thread(target=advance, args=(*ids[i % 2], 300.0 if i % 4 < 2 else 100.0)) for i in range(50)]
    for t in threads:
        t.start()
    time.sleep(a.seconds)
    for sid, h in ids:
        a.attacker.delete(f"/sessions/{sid}", headers=h)
    a.app.state.stopping.set()  # the advances still running stop at their next slice
    for t in threads:
        t.join()
    a.app.state.stopping.clear()
    counts = {f"{seconds:g} s -> {code}": codes.count((seconds, code)) for seconds, code in sorted(set(codes))}
    return f"50 advances: {counts} (200s cut short at the end of the attack)"


def sessions_attack(a: Attackers) -> str:
    """5: 8 heavy live sessions at 4x beside a light one; how far the light one falls behind real time."""
    heavy = []
    for _ in range(8):
        r = a.attacker.post("/sessions", headers=INSTRUCTOR).json()
        scenario = {**r["session"]["scenario"], "timing": {"duration": 300.0, "rate_hz": 1000.0, "substeps": 10}}
        a.attacker.put(f"/sessions/{r['id']}/scenario", json=scenario, headers=INSTRUCTOR)
        a.attacker.put(f"/sessions/{r['id']}/speed", json={"speed": 4.0}, headers=INSTRUCTOR)
        heavy.append(r["id"])
    r = a.light.post("/sessions").json()
    light_session = a.app.state.manager.get(r["id"])
    a.light.put(f"/sessions/{r['id']}/scenario", headers={"X-Session-Secret": r["secret"]},
              json={**r["session"]["scenario"], "timing": {"duration": 300.0}})
    for sid in heavy:
        a.attacker.post(f"/sessions/{sid}/run", headers=INSTRUCTOR)
    start = time.perf_counter()
    a.light.post(f"/sessions/{r['id']}/run", headers={"X-Session-Secret": r["secret"]})
    lags, heavy_lags = [], []
    end = start + a.seconds
    while light_session.t == 0.0 and time.perf_counter() < end:
        time.sleep(0.001)
    start, t_start = time.perf_counter(), light_session.t  # from its first tick on
    while time.perf_counter() < end:
        lags.append(time.perf_counter() - start - (light_session.t - t_start))
        heavy_lags.append(max(a.app.state.manager.get(s).lag for s in heavy))
        time.sleep(0.02)
    behind = [max(0.0, x) for x in lags]
    for sid in [*heavy, r["id"]]:
        a.attacker.delete(f"/sessions/{sid}", headers=INSTRUCTOR)
    return (f"light session behind real time: p99 {1e3 * percentile(behind, 99):.1f} ms, max {1e3 * max(behind):.1f} ms "
            f"(target 100 ms); heavy sessions' reported lag up to {max(heavy_lags):.2f} s")


def download_attack(a: Attackers) -> str:
    """3: two downloads of a 2,000,000-sample run at once; first byte, throughput and peak RSS."""
    run_id = max_size_run(a.app.state.store)
    import gc

    gc.collect()
    before = rss_mb()
    peak = [before]
    first: list[float] = []
    sizes: list[int] = []
    stop = threading.Event()

    def watch() -> None:
        while not stop.is_set():
            peak[0] = max(peak[0], rss_mb())
            stop.wait(0.05)

    def download(path: str) -> None:
        t0 = time.perf_counter()
        size = 0
        with httpx.Client(base_url=a.base, timeout=600.0) as c, c.stream("GET", path) as r:
            for chunk in r.iter_bytes():
                if not size:
                    first.append(time.perf_counter() - t0)
                size += len(chunk)
                if time.perf_counter() - t0 > a.seconds * 3:
                    break  # enough to see memory and throughput
        sizes.append(size)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    t0 = time.perf_counter()
    threads = [threading.Thread(target=download, args=(f"/runs/{run_id}/{kind}",)) for kind in ("csv", "trace")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    stop.set()
    return (f"2 downloads of a 2,000,000-sample run (CSV, JSON): first byte after {max(first):.2f} s, "
            f"{sum(sizes) / 1e6 / wall:.1f} MB/s together ({sum(sizes) / 1e6:.0f} MB in {wall:.0f} s); process RSS "
            f"{before:.0f} MB before, peak {peak[0]:.0f} MB (server and this client; target < 1500 MB)")


def law_attack(a: Attackers) -> str:
    """6: hostile control laws (refused with 422) and, every tenth request, a new law near the size limit."""
    r = a.attacker.post("/sessions").json()
    sid, h = r["id"], {"X-Session-Secret": r["secret"]}
    hostile = HOSTILE_LAWS
    codes: list[int] = []
    compiles: list[float] = []
    light_runs: list[str] = []
    end = time.perf_counter() + a.seconds
    i = 0
    while time.perf_counter() < end:
        if i % 10 == 9:  # a new law near the size limit: compiled in the work pool
            big = "A = M(q)\n" + "A = A @ A + B\n" * 6 + f"tau = A @ e + 0 * {time.time_ns() % 10**9}"
            t0 = time.perf_counter()
            codes.append(a.attacker.put(f"/sessions/{sid}/controller", json={"kind": "custom", "law": big},
                                      headers=h).status_code)
            compiles.append(time.perf_counter() - t0)
            light_runs.append(a.light.post("/scenarios/run", json=SHORT).json().get("status", "?"))
        else:  # each escape through each route a law comes in by, in turn
            law = hostile[i % len(hostile)]
            route = (i // len(hostile)) % 3
            if route == 0:
                r = a.attacker.put(f"/sessions/{sid}/controller", json={"kind": "custom", "law": law}, headers=h)
            elif route == 1:
                r = a.attacker.post("/scenarios/run", json={**SHORT, "controller": {"kind": "custom", "law": law}})
            else:
                r = a.attacker.post("/sweeps", json={"axis": "elbow", "controller": "custom", "law": law,
                                                     "points": 2, "rounds": 1, "duration": 0.05})
            codes.append(r.status_code)
        i += 1
    refused = sum(c == 422 for c in codes)
    return (f"{len(codes)} law requests: {refused} refused with 422, {sum(c == 200 for c in codes)} accepted "
            f"(new laws compiled in {min(compiles, default=0):.2f}-{max(compiles, default=0):.2f} s); the light "
            f"client's runs meanwhile: {', '.join(sorted(set(light_runs))) or 'none'}")


ATTACKS: tuple[tuple[int, str, Callable[[Attackers], str]], ...] = (
    (1, "1. the stiff adaptive job", job_attack),
    (2, "2. 10 MB bodies from 3 processes", body_attack),
    (4, "4. 2 sessions x 25 advances", advance_attack),
    (5, "5. 8 heavy live sessions at 4x", sessions_attack),
    (6, "6. hostile and heavy control laws", law_attack),
    (3, "3. two 2M-sample downloads", download_attack),
)
"""(number, line, attack) in the order they run (the downloads last: they leave the largest heap)."""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=positive(float, 600.0), default=10.0, help="length of the timed attacks (s)")
    parser.add_argument("--only", nargs="*", type=int, choices=range(1, 7),
                        help="run only these attacks (1 to 6; the idle baseline always)")
    args = parser.parse_args()
    with running_server(console=False, max_sessions=12) as (base, app):
        attacker = httpx.Client(base_url=base, timeout=120.0)
        light = httpx.Client(base_url=base, timeout=120.0, transport=httpx.HTTPTransport(local_address=LIGHT))
        light.post("/scenarios/run", json=SHORT)  # the first run of a model builds it
        clients = Attackers(base, app, attacker, light, args.seconds)
        during(base, "idle server (baseline)", lambda: time.sleep(args.seconds) or "")
        for number, name, attack in ATTACKS:
            if not args.only or number in args.only:
                during(base, name, lambda attack=attack: attack(clients))
        attacker.close()
        light.close()
    return 0

if __name__ == "__main__":
    raise SystemExit(main())

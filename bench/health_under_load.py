"""/health under load: its latency during four max-size CSV downloads, 2 x 25 concurrent advances and a
slowloris of 500 connections, beside the machine's baseline measured in the same run.

Runs a server in this process (loopback, REST only, built as ``mmlab serve`` builds it); everything else runs
in processes of its own, so the server process holds only the server: the /health probe (GET every 20 ms on
a kept-alive connection), a bare 10 ms sleep loop (the machine's baseline: how late a sleeping process wakes
on this machine now), and the attack. Target: /health p99 within 50 ms of the sleep loop's p99 in each case.

- ``downloads``: four concurrent streams of ``/runs/{id}/csv`` of a 2,000,000-sample whole-robot run;
- ``advances``: two sessions (continuous, Radau, 10 sub-steps) x 25 concurrent ``POST advance`` of 30 s each,
  each sent again when it is answered (after the ``Retry-After`` a 503 asks for);
- ``slowloris``: 500 connections that send a request's headers and then its body at 1 byte/s, reconnecting
  whenever the server closes one.

    python bench/health_under_load.py [--seconds 10] [--only downloads advances slowloris]
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench._harness import INSTRUCTOR, max_size_run, percentile, running_server
from bench._options import positive

CASES = ("downloads", "advances", "slowloris")
TARGET_MS = 50.0


# ----- in processes of their own ----------------------------------------------------------------------------
def probe(base: str, seconds: float) -> list[float]:
    """GET /health every 20 ms for ``seconds``: latencies (s); a failed request counts as 60 s."""
    out = []
    end = time.perf_counter() + seconds
    with httpx.Client(base_url=base, timeout=60.0) as http:
        while time.perf_counter() < end:
            t0 = time.perf_counter()
            try:
                ok = http.get("/health").status_code == 200
            except httpx.HTTPError:
                ok = False
            out.append(time.perf_counter() - t0 if ok else 60.0)
            time.sleep(0.02)
    return out


def sleep_loop(seconds: float) -> list[float]:
    """How late a 10 ms sleep wakes (s), for ``seconds``."""
    late = []
    end = time.perf_counter() + seconds
    last = time.perf_counter()
    while last < end:
        time.sleep(0.01)
        now = time.perf_counter()
        late.append(now - last - 0.01)
        last = now
    return late


def downloads(base: str, run_id: str, seconds: float) -> str:
    """Four concurrent CSV downloads of ``run_id`` for ``seconds`` (each starts again when it ends)."""
    sizes: list[int] = []
    codes: list[int] = []
    end = time.perf_counter() + seconds

    def one() -> None:
        with httpx.Client(base_url=base, timeout=60.0) as http:
            while time.perf_counter() < end:
                with http.stream("GET", f"/runs/{run_id}/csv") as r:
                    codes.append(r.status_code)
                    for chunk in r.iter_bytes():
                        sizes.append(len(chunk))
                        if time.perf_counter() > end:
                            break

    threads = [threading.Thread(target=one) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return f"4 CSV downloads: statuses {sorted(set(codes))}, {sum(sizes) / 1e6 / seconds:.1f} MB/s together"


def advances(base: str, sessions: list[tuple[str, str]], seconds: float) -> str:
    """2 sessions x 25 concurrent POST advance of 30 s, each sent again when it answers (a 503 after its
    ``Retry-After``), for ``seconds``."""
    codes: list[int] = []
    end = time.perf_counter() + seconds

    def one(sid: str, secret: str) -> None:
        with httpx.Client(base_url=base, timeout=600.0) as http:
            while time.perf_counter() < end:
                r = http.post(f"/sessions/{sid}/advance", json={"seconds": 30.0}, headers={"X-Session-Secret": secret})
                codes.append(r.status_code)
                if r.status_code == 409:  # the run ended: start it again
                    http.post(f"/sessions/{sid}/reset", headers={"X-Session-Secret": secret})
                if r.status_code == 503:  # the work pool is full: wait as the server asks
                    time.sleep(float(r.headers.get("Retry-After", "1")))

    threads = [threading.Thread(target=one, args=sessions[i % 2]) for i in range(50)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return f"50 advancing clients: statuses {{{', '.join(f'{c}: {codes.count(c)}' for c in sorted(set(codes)))}}}"


def slowloris(port: int, seconds: float, connections: int = 500) -> str:
    """``connections`` sockets sending headers, then a body at 1 byte/s; reconnect when the server closes one."""
    head = (b"POST /sessions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Content-Length: 100000\r\n\r\n")
    closed = [0]
    refused = [0]

    async def one(end: float) -> None:
        while time.perf_counter() < end:
            try:
                reader, writer = await asyncio.open_connection("127.0.0.1", port)
            except OSError:
                refused[0] += 1
                await asyncio.sleep(1.0)
                continue
            try:
                writer.write(head)
                await writer.drain()
                while time.perf_counter() < end:
                    writer.write(b" ")
                    await writer.drain()
                    try:
                        if await asyncio.wait_for(reader.read(1), 1.0) == b"":
                            break
                        break  # the server answered (408): it closes next
                    except TimeoutError:
                        continue
            except OSError:
                pass
            finally:
                closed[0] += 1
                writer.close()

    async def crowd() -> None:
        end = time.perf_counter() + seconds
        await asyncio.gather(*(one(end) for _ in range(connections)))

    asyncio.run(crowd())
    return f"{connections} slow connections: {closed[0] - connections} closed by the server and reopened, {refused[0]} refused"


# ----- the run --------------------------------------------------------------------------------------------
def measure(pool: ProcessPoolExecutor, base: str, seconds: float, name: str, attack: Future[str] | None,
            then: Callable[[], None] | None = None) -> None:
    """The probe and the sleep loop for ``seconds`` beside ``attack``; ``then()`` once they end (to stop it)."""
    health = pool.submit(probe, base, seconds)
    machine = pool.submit(sleep_loop, seconds)
    s, late = health.result(), machine.result()
    if then is not None:
        then()
    extra = attack.result() if attack is not None else ""
    p99, base99 = 1e3 * percentile(s, 99), 1e3 * percentile(late, 99)
    verdict = "within" if p99 - base99 <= TARGET_MS else "NOT within"
    print(f"{name:<26} /health p50 {1e3 * percentile(s, 50):6.1f} ms  p99 {p99:7.1f} ms  max {1e3 * max(s):7.1f} ms  "
          f"({len(s)} probes) | sleep-loop baseline p99 {base99:5.1f} ms late | p99 - baseline {p99 - base99:6.1f} ms: "
          f"{verdict} {TARGET_MS:g} ms" + (f"\n    {extra}" if extra else ""), flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=positive(float, 600.0), default=10.0, help="length of each case (s)")
    parser.add_argument("--only", nargs="*", choices=CASES, help="run only these cases (the idle baseline always)")
    args = parser.parse_args()
    cases = args.only or CASES
    seconds = float(args.seconds)
    with running_server(console=False, max_sessions=12) as (base, app), \
            ProcessPoolExecutor(8, mp_context=get_context("spawn")) as pool:
        port = int(base.rsplit(":", 1)[1])
        for f in [pool.submit(sleep_loop, 0.1) for _ in range(8)]:
            f.result()  # the processes started before anything is timed
        measure(pool, base, seconds, "idle server", None)
        if "downloads" in cases:
            run_id = max_size_run(app.state.store)
            measure(pool, base, seconds, "4 CSV downloads (2M)", pool.submit(downloads, base, run_id, seconds))
        if "advances" in cases:
            sessions = []
            with httpx.Client(base_url=base, timeout=60.0) as http:
                for _ in range(2):
                    r = http.post("/sessions", headers=INSTRUCTOR).json()
                    timing = {"duration": 300.0, "control": "continuous", "integrator": "radau", "substeps": 10}
                    http.put(f"/sessions/{r['id']}/scenario", json={**r["session"]["scenario"], "timing": timing},
                             headers=INSTRUCTOR).raise_for_status()
                    sessions.append((r["id"], r["secret"]))
            attack = pool.submit(advances, base, sessions, seconds)
            measure(pool, base, seconds, "2 x 25 advances", attack,
                    then=app.state.stopping.set)  # the advances still running stop at their next slice
            app.state.stopping.clear()
        if "slowloris" in cases:
            measure(pool, base, seconds, "slowloris, 500 at 1 B/s", pool.submit(slowloris, port, seconds))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

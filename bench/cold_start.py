"""Cold start: ``mmlab serve`` with an empty compile cache, to its first ``/health`` and its first answered
short run (``POST /scenarios/run``, 1 s of the arm under PD, the default discrete timing).

Prints each time beside this machine's sleep-loop baseline (:class:`bench._harness.SleepLoop`, measured in
the same run) and the load average before and after; the server's own progress lines are echoed with the
second they arrived. It waits for the whole warm-up (every entry point ready), then stops the server.

    python bench/cold_start.py [--timeout 300] [--keep-cache]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._harness import TOKEN, SleepLoop, free_port  # noqa: E402
from sim.warmup import ORDER  # noqa: E402

SHORT_RUN = {
    "name": "cold-start", "model": "arm",
    "controller": {"kind": "pd", "gains": {a: {"kp": 200.0, "kd": 3.0} for a in ("waist", "shoulder", "elbow")}},
    "reference": {"shoulder": {"kind": "step", "target": 0.3}},
    "timing": {"duration": 1.0},
}
"""1 s of the arm under PD (default timing: discrete at 1 kHz)."""
ALL_READY = f"{len(ORDER)}/{len(ORDER)}"
"""The server's progress line once every entry point of :data:`sim.warmup.ORDER` is ready."""


def _get(url: str, timeout: float = 2.0) -> tuple[int, dict]:
    request = urllib.request.Request(url, headers={"Authorization": f"Bearer {TOKEN}"})
    with urllib.request.urlopen(request, timeout=timeout) as response:
        return response.status, json.loads(response.read() or b"{}")


def _post(url: str, body: dict, timeout: float) -> tuple[int, dict]:
    request = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST", headers={
        "Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=timeout) as response:
        return response.status, json.loads(response.read() or b"{}")


def _first_health(base: str, started: float, deadline: float) -> float:
    while time.monotonic() < deadline:
        try:
            if _get(base + "/health", 1.0)[0] == 200:
                return time.monotonic() - started
        except (urllib.error.URLError, ConnectionError, TimeoutError, OSError):
            pass
        time.sleep(0.05)
    raise TimeoutError("no /health answer before the time-out")


def _first_run(base: str, started: float, deadline: float) -> tuple[float, dict]:
    status, body = _post(base + "/scenarios/run", SHORT_RUN, max(1.0, deadline - time.monotonic()))
    while status == 202:  # queued as a job (it waited longer than the sync time-out): poll it
        time.sleep(0.05)
        if time.monotonic() > deadline:
            raise TimeoutError("the short run did not finish before the time-out")
        _, job = _get(base + body["status_url"])
        if job["status"] in ("done", "failed", "cancelled"):
            if job["status"] != "done":
                raise RuntimeError(f"the short run ended {job['status']}: {job.get('error')}")
            return time.monotonic() - started, job["result"] or {}
    return time.monotonic() - started, body


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timeout", type=float, default=300.0, help="give up after this many seconds (default 300)")
    parser.add_argument("--keep-cache", action="store_true", help="keep the compile cache folder (its path is printed)")
    args = parser.parse_args(argv)
    cache = Path(tempfile.mkdtemp(prefix="mmlab-cold-cache-"))
    data = Path(tempfile.mkdtemp(prefix="mmlab-cold-data-"))
    port = free_port()
    env = {**os.environ, "MMLAB_CACHE_DIR": str(cache), "MMLAB_INSTRUCTOR_TOKEN": TOKEN, "PYTHONPATH": str(ROOT),
           "PYTHONUNBUFFERED": "1"}
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("MMLAB_SKIP_WARMUP", None)
    load_before = os.getloadavg()
    print(f"load average before: {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f} "
          f"({os.cpu_count()} cores); empty cache {cache}", flush=True)
    lines: list[tuple[float, str]] = []
    all_ready = threading.Event()
    with SleepLoop() as sleep_loop:
        started = time.monotonic()
        server = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--viser-port", "0",
                                   "--data", str(data), "--log-level", "warning"], cwd=ROOT, env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

        def echo() -> None:
            assert server.stdout is not None
            for line in server.stdout:
                at = time.monotonic() - started
                lines.append((at, line.rstrip()))
                print(f"  [{at:6.1f} s] {line.rstrip()}", flush=True)
                if ALL_READY in line:
                    all_ready.set()

        reader = threading.Thread(target=echo, daemon=True)
        reader.start()
        deadline = started + args.timeout
        base = f"http://127.0.0.1:{port}"
        try:
            health_s = _first_health(base, started, deadline)
            print(f"first /health after {health_s:.1f} s", flush=True)
            run_s, result = _first_run(base, started, deadline)
            print(f"first answered 1 s arm run after {run_s:.1f} s (run {result.get('run_id', '?')})", flush=True)
            all_ready.wait(max(0.0, deadline - time.monotonic()))
            warm_s = time.monotonic() - started if all_ready.is_set() else float("nan")
        finally:
            server.terminate()
            try:
                server.wait(30.0)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
    load_after = os.getloadavg()
    print()
    print(f"cold start, empty MMLAB_CACHE_DIR: first /health {health_s:.1f} s, first answered 1 s arm run "
          f"{run_s:.1f} s, every entry point ready {warm_s:.1f} s")
    print(f"sleep-loop baseline over the same time: {sleep_loop.summary()}")
    print(f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f} (1 min); {os.cpu_count()} cores")
    if not args.keep_cache:
        import shutil

        shutil.rmtree(cache, ignore_errors=True)
    else:
        print(f"cache kept in {cache}")
    import shutil

    shutil.rmtree(data, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Gain change to changed torque: time from PUT /sessions/{id}/gains (REST, running session)
to the first simulated sample whose applied torque uses the new gain. Target <= 50 ms.

Starts an mmlab server in this process (loopback, free ports), runs one arm
session in real time (the manager's tick thread) and flips the waist's Kp
``--trials`` times. With Kd = 0 the waist's applied torque is exactly
Kp (r - p_measured), so each simulated sample says which gain produced it
(the waist follows a ramp, so the error never vanishes).
The time of a sample is when the tick thread produced it (wall clock).

    python bench/console_latency.py [--trials 40]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _harness import running_server
from _options import positive

SCENARIO = {
    "name": "latency", "model": "arm",
    "controller": {"kind": "pd", "gains": {"waist": {"kp": 100.0, "kd": 0.0}, "shoulder": {"kp": 100.0, "kd": 5.0},
                                           "elbow": {"kp": 50.0, "kd": 2.0}}},
    "reference": {"waist": {"kind": "ramp", "rate": 0.2, "t0": 0.0}},  # keeps a steady error b*rate/Kp
    "timing": {"duration": 120.0, "control": "discrete", "rate_hz": 1000.0},
}
GAINS = (100.0, 140.0)


def _first_new_torque(samples: list[tuple[float, np.ndarray, np.ndarray]], guard: threading.Lock, kp: float,
                      timeout: float = 1.0) -> float | None:
    """Wall time (s) of the first recorded chunk whose waist torque is ``kp`` times its error (the new gain
    in force), polled for up to ``timeout`` s; None if none came."""
    deadline = time.perf_counter() + timeout
    while time.perf_counter() < deadline:
        with guard:
            for wall, err, tau in samples:
                hit = (np.abs(err) > 1e-4) & (np.abs(tau - kp * err) <= 1e-9 * np.maximum(1.0, np.abs(tau)))
                if hit.any():
                    return wall
        time.sleep(0.001)
    return None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=positive(int, 1000), default=40)
    parser.add_argument("--gap", type=positive(float, 10.0), default=0.25, help="seconds between gain changes")
    args = parser.parse_args()
    with running_server() as (base, app), httpx.Client(base_url=base, timeout=10.0) as http:
        created = http.post("/sessions", json={"scenario": SCENARIO}).json()
        sid, headers = created["id"], {"X-Session-Secret": created["secret"]}
        live = app.state.manager.get(sid)
        waist = live.axes.index("waist")
        samples: list[tuple[float, np.ndarray, np.ndarray]] = []  # (wall time, error column, torque column)
        guard = threading.Lock()
        ingest = live._ingest

        def recording_ingest(chunk: dict[str, np.ndarray]) -> None:
            now = time.perf_counter()
            ingest(chunk)
            if chunk["t"].size:
                with guard:
                    samples.append((now, chunk["r"][:, waist] - chunk["pm"][:, waist], chunk["tau"][:, waist].copy()))

        live._ingest = recording_ingest  # type: ignore[method-assign]
        http.post(f"/sessions/{sid}/run", headers=headers)
        time.sleep(0.5)
        latencies, round_trips, missed = [], [], 0
        late: list[float] = []
        done = threading.Event()

        def probe() -> None:
            """Baseline in the same run: how late does a bare 10 ms sleep wake up on this machine?"""
            last = time.perf_counter()
            while not done.is_set():
                time.sleep(0.01)
                now = time.perf_counter()
                late.append(now - last - 0.01)
                last = now

        prober = threading.Thread(target=probe, daemon=True)
        prober.start()
        for k in range(args.trials):
            kp_new = GAINS[(k + 1) % 2]
            with guard:
                samples.clear()
            sent = time.perf_counter()
            r = http.put(f"/sessions/{sid}/gains", json={"waist": {"kp": kp_new, "kd": 0.0}}, headers=headers)
            round_trips.append(time.perf_counter() - sent)
            assert r.status_code == 200, r.text
            seen = _first_new_torque(samples, guard, kp_new)
            if seen is None:
                missed += 1
            else:
                latencies.append(max(0.0, seen - sent))
            time.sleep(args.gap)
        done.set()
        prober.join()
        status = http.get(f"/sessions/{sid}", headers=headers).json()["status"]

    ms = sorted(1e3 * x for x in latencies)
    rt = sorted(1e3 * x for x in round_trips)

    def pct(values: list[float], q: float) -> float:
        return values[min(len(values) - 1, round(q / 100 * (len(values) - 1)))] if values else math.nan

    print(f"gain change -> first sample with the new torque ({len(ms)} of {args.trials} seen, {missed} missed; session {status})")
    print(f"  latency  median {pct(ms, 50):6.1f} ms   p95 {pct(ms, 95):6.1f} ms   max {pct(ms, 100):6.1f} ms   (target <= 50 ms)")
    print(f"  REST PUT round trip median {pct(rt, 50):6.1f} ms   max {pct(rt, 100):6.1f} ms")
    lt = sorted(1e3 * x for x in late)
    print(f"  machine baseline: a bare 10 ms sleep loop in the same process woke up p99 {pct(lt, 99):.1f} ms, "
          f"max {pct(lt, 100):.1f} ms late (load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")
    ok = missed == 0 and ms and pct(ms, 100) <= 50.0
    print("  PASS" if ok else "  FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

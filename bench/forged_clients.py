"""One client posing as many: per-client caps under rotated forwarding headers, on a server built as ``mmlab
serve`` builds it (no trusted proxies).

Prints, for each of ``X-Forwarded-For``, ``Forwarded`` and ``X-Real-IP``: the statuses of eleven POST
/sessions from 127.0.0.1, each claiming another address; then how long another client's (127.0.0.2) 1 s run
takes while 127.0.0.1 holds two long jobs under two claimed addresses, beside the same run on the idle server
(the baseline, same run).

    python bench/forged_clients.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench._harness import running_server

HEADERS = {"X-Forwarded-For": "10.0.0.{}", "Forwarded": "for=10.0.1.{}", "X-Real-IP": "10.0.2.{}"}
SHORT = {"name": "short", "model": "arm", "timing": {"duration": 1.0}}
LONG = {"name": "long", "model": "mobile_manipulator", "timing": {"duration": 1999.0, "control": "continuous",
                                                                  "integrator": "radau", "substeps": 10}}


def timed_run(light: httpx.Client) -> tuple[int, float]:
    t0 = time.perf_counter()
    r = light.post("/scenarios/run", json=SHORT)
    return r.status_code, time.perf_counter() - t0


def main() -> int:
    with running_server(console=False) as (base, _), httpx.Client(base_url=base, timeout=120.0) as attacker, \
            httpx.Client(base_url=base, timeout=120.0, transport=httpx.HTTPTransport(local_address="127.0.0.2")) as light:
        for header, value in HEADERS.items():
            opened, codes = [], []
            for i in range(11):
                r = attacker.post("/sessions", headers={header: value.format(i + 1)})
                codes.append(r.status_code)
                if r.status_code == 201:
                    opened.append((r.json()["id"], r.json()["secret"]))
            print(f"11 POST /sessions, rotated {header}: {codes.count(201)} x 201, {codes.count(503)} x 503 "
                  f"(the per-client cap is {4})", flush=True)
            for sid, secret in opened:
                attacker.delete(f"/sessions/{sid}", headers={"X-Session-Secret": secret})
        timed_run(light)  # the first run of a model builds it
        idle = timed_run(light)
        jobs = [attacker.post("/scenarios/run", json=LONG, params={"background": True},
                              headers={"X-Forwarded-For": f"10.9.9.{i}"}) for i in (1, 2)]
        time.sleep(1.0)
        busy = timed_run(light)
        print(f"another client's 1 s run: {idle[0]} in {idle[1]:.2f} s on the idle server (baseline), {busy[0]} in "
              f"{busy[1]:.2f} s beside two long jobs under two claimed addresses (statuses "
              f"{[j.status_code for j in jobs]})", flush=True)
        for j in jobs:
            if j.status_code == 202:
                attacker.delete(f"/jobs/{j.json()['job_id']}", headers={"X-Job-Secret": j.json()["secret"]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

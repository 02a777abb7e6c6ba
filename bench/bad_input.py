"""Bad input over REST: NaN/Infinity, negative and huge gains, unknown axis/body/test/controller,
malformed JSON, wrong types. Counts 422 against anything else (target: all 422, no 500),
and checks the session still answers and runs afterwards.

    python bench/bad_input.py [--rounds 20]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _harness import running_server
from _options import positive

CASES: list[tuple[str, str, str]] = [
    ("PUT", "gains", '{"waist": {"kp": NaN, "kd": 1}}'),
    ("PUT", "gains", '{"waist": {"kp": Infinity}}'),
    ("PUT", "gains", '{"waist": {"kp": -Infinity}}'),
    ("PUT", "gains", '{"waist": {"kp": 1e400}}'),
    ("PUT", "gains", '{"waist": {"kp": -1, "kd": 1}}'),
    ("PUT", "gains", '{"waist": {"kp": 1, "kd": -0.5}}'),
    ("PUT", "gains", '{"waist": {"kp": 1e30, "kd": 1}}'),
    ("PUT", "gains", '{"wrist": {"kp": 1, "kd": 1}}'),
    ("PUT", "gains", '{"waist": {"kp": "high"}}'),
    ("PUT", "gains", '{"waist": [1, 2]}'),
    ("PUT", "gains", '{"waist": {"kp": 1'),
    ("PUT", "gains", "{'waist': 1}"),
    ("PUT", "gains", "null"),
    ("PUT", "gains", ""),
    ("PUT", "controller", '{"kind": "lqr"}'),
    ("PUT", "controller", '{"kind": null}'),
    ("PUT", "reference/wrist", '{"kind": "step"}'),
    ("PUT", "reference/waist", '{"kind": "step", "target": NaN}'),
    ("PUT", "reference/waist", '{"kind": "bounce"}'),
    ("PUT", "sensor", '{"kind": "encoder", "noise_counts": 1e9}'),
    ("PUT", "speed", '{"speed": NaN}'),
    ("PUT", "speed", '{"speed": 100}'),
    ("PUT", "speed", '"fast"'),
    ("PUT", "scenario", '{"model": "tank"}'),
    ("POST", "disturbances", '{"kind": "axis", "axis": "wrist", "magnitude": 1, "t1": 0.1}'),
    ("POST", "disturbances", '{"kind": "body", "body": "hand", "t1": 0.1}'),
    ("POST", "disturbances", '{"kind": "axis", "axis": "waist", "magnitude": NaN, "t1": 0.1}'),
    ("POST", "tests/v0_nothing", ""),
    ("POST", "advance", '{"seconds": NaN}'),
    ("POST", "advance", '{"seconds": -3}'),
    ("POST", "advance", '{"seconds": 1e12}'),
]
RUN_CASES = [
    '{"model": "arm", "controller": {"kind": "pd", "gains": {"waist": {"kp": NaN}}}}',
    '{"model": "arm", "timing": {"duration": 1e9}}',
    '{"model": "arm", "params": {"arm.m2": Infinity}}',
    '{"model": "arm", "reference": {"wheel": {}}}',
    "[1, 2, 3]",
    "{",
]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=positive(int, 1000), default=20)
    args = parser.parse_args()
    codes: Counter[int] = Counter()
    others: list[str] = []
    with running_server() as (base, _app), httpx.Client(base_url=base, timeout=10.0) as http:
        created = http.post("/sessions").json()
        sid, secret = created["id"], created["secret"]
        headers = {"X-Session-Secret": secret, "content-type": "application/json"}
        http.post(f"/sessions/{sid}/run", headers=headers)
        start = time.perf_counter()
        for _ in range(args.rounds):
            for method, path, body in CASES:
                r = http.request(method, f"/sessions/{sid}/{path}", content=body, headers=headers)
                codes[r.status_code] += 1
                if r.status_code != 422:
                    others.append(f"{method} {path} {body!r} -> {r.status_code} {r.text[:120]}")
            for body in RUN_CASES:
                r = http.post("/scenarios/run", content=body, headers={"content-type": "application/json"})
                codes[r.status_code] += 1
                if r.status_code != 422:
                    others.append(f"POST /scenarios/run {body!r} -> {r.status_code} {r.text[:120]}")
        elapsed = time.perf_counter() - start
        after = http.get(f"/sessions/{sid}", headers=headers).json()
    total = sum(codes.values())
    print(f"{total} bad requests in {elapsed:.1f} s ({1e3 * elapsed / total:.1f} ms each): "
          + ", ".join(f"{code}: {n}" for code, n in sorted(codes.items())))
    print(f"422: {codes[422]}   other: {total - codes[422]}   500: {codes[500]}   (target: all 422, zero 500)")
    print(f"session afterwards: {after['status']} at t = {after['t']:.2f} s")
    for line in sorted(set(others))[:10]:
        print("  unexpected:", line)
    ok = codes[422] == total and after["status"] == "running"
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

"""Run one scenario with PD and with computed-torque control (CTP) on a running mmlab server
and print ITAE and settling time per axis side by side.

    mmlab serve &                       # in another terminal
    python examples/compare_pd_ctp.py   # --url http://127.0.0.1:8000 --ctp ctp_decoupled --noise

Both runs use the discrete 1 kHz loop (as on the hardware) with gains it can
hold: the thesis's own gains are far too stiff for it (see the digest's
"Numerical pitfalls"). PD uses the console's default gains; CTP places the
error dynamics e'' + Kd e' + Kp e = 0 at a double pole -omega (Kp = omega^2,
Kd = 2 omega). The reference is the thesis's steep exponential
q_d = q_f (1 - exp(-(t - 1)/0.1)) on every axis. Standard library only.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import urllib.error
import urllib.request
from typing import Any

TARGETS = {"base_linear": 1.0, "base_angular": 0.5, "waist": 0.5, "shoulder": 0.5, "elbow": -0.5}
UNITS = {"base_linear": "m·s"}
PD_GAINS = {"base_linear": {"kp": 40.0, "kd": 68.0}, "base_angular": {"kp": 880.0, "kd": 72.0},
            "waist": {"kp": 100.0, "kd": 10.0}, "shoulder": {"kp": 100.0, "kd": 5.0}, "elbow": {"kp": 50.0, "kd": 2.0}}


def scenario(kind: str, gains: dict[str, dict[str, float]], duration: float, noise: bool) -> dict[str, Any]:
    """The shared scenario, with one controller."""
    return {
        "name": f"compare-{kind}", "model": "mobile_manipulator",
        "controller": {"kind": kind, "gains": gains},
        "reference": {a: {"kind": "exponential", "target": q, "t0": 1.0, "tau": 0.1} for a, q in TARGETS.items()},
        "sensor": {"kind": "encoder", "noise_counts": 3, "seed": 1} if noise else {"kind": "ideal"},
        "timing": {"duration": duration, "control": "discrete", "rate_hz": 1000.0},
    }


def call(url: str, method: str = "GET", body: Any = None) -> tuple[int, Any]:
    """JSON request; returns (status, decoded body). Exits with the server's message on errors."""
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method, headers={"content-type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=60) as resp:
            return resp.status, json.loads(resp.read())
    except urllib.error.HTTPError as exc:
        sys.exit(f"{method} {url}: {exc.code} {json.loads(exc.read()).get('detail', '')}")
    except urllib.error.URLError as exc:
        sys.exit(f"cannot reach {url}: {exc.reason} (is `mmlab serve` running?)")


def run(base: str, spec: dict[str, Any]) -> dict[str, Any]:
    """POST /scenarios/run; follow the job if the server queued it."""
    status, body = call(f"{base}/scenarios/run", "POST", spec)
    if status == 202:
        while True:
            _, job = call(base + body["status_url"])
            if job["status"] not in ("queued", "running"):
                break
            print(f"  {spec['name']}: {100 * job['progress']:.0f} %", end="\r", file=sys.stderr)
            time.sleep(0.5)
        if job["status"] != "done":
            sys.exit(f"{spec['name']}: job {job['status']}: {job['error']}")
        body = job["result"]
    if body["status"] != "finished":
        print(f"warning: {spec['name']} {body['status']} at t = {body['t_fail']} s", file=sys.stderr)
    return body


def settling(value: float | None) -> str:
    return "N.E." if value is None else f"{value:.3f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="the mmlab server")
    parser.add_argument("--ctp", default="ctp_wholebody", choices=("ctp_wholebody", "ctp_decoupled"),
                        help="whole-body CTP (one model) or the thesis's separate arm and base CTPs")
    parser.add_argument("--omega", type=float, default=40.0, help="CTP error-dynamics pole (1/s); Kd*dt must stay well below 2")
    parser.add_argument("--duration", type=float, default=10.0, help="run length (s)")
    parser.add_argument("--noise", action="store_true", help="encoders with 3 counts of error (thesis 3.4)")
    args = parser.parse_args()
    base = args.url.rstrip("/")
    ctp_gains = {a: {"kp": args.omega**2, "kd": 2.0 * args.omega} for a in TARGETS}
    pd = run(base, scenario("pd", PD_GAINS, args.duration, args.noise))
    ctp = run(base, scenario(args.ctp, ctp_gains, args.duration, args.noise))

    print(f"PD vs {args.ctp} (omega = {args.omega:g} 1/s), 1 kHz discrete, {'encoder noise' if args.noise else 'ideal sensors'}; "
          f"runs {pd['run_id']} / {ctp['run_id']}")
    print(f"{'axis':<14}{'ITAE PD':>12}{'ITAE CTP':>12}{'ratio':>8}{'t_s PD [s]':>12}{'t_s CTP [s]':>13}   unit")
    for axis in TARGETS:
        a, b = pd["metrics"]["axes"][axis], ctp["metrics"]["axes"][axis]
        ratio = b["itae"] / a["itae"] if a["itae"] else float("nan")
        print(f"{axis:<14}{a['itae']:>12.4e}{b['itae']:>12.4e}{ratio:>8.3f}{settling(a['settling_time']):>12}"
              f"{settling(b['settling_time']):>13}   {UNITS.get(axis, 'rad·s')}")
    better = sum(pd["metrics"]["axes"][a]["itae"] > ctp["metrics"]["axes"][a]["itae"] for a in TARGETS)
    print(f"CTP has the lower ITAE on {better} of {len(TARGETS)} axes (settling: within 2 % of the step; N.E. = never)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

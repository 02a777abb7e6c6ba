"""Loop rate of the HardwareBackend against both emulators over pty at the real baud rates.

Katana at 57600 baud; Pioneer at 9600 (power-on) and after a HOSTBAUD switch to 38400.
The emulators run in a child process (their own interpreter) and move like the
simulated robot. Prints the achieved rate, the busy time per period and overruns.

    .venv/bin/python bench/hardware_loop.py [--seconds 5] [--rate 25]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from robot.hardware.backend import HardwareBackend, LoopConfig, hardware_controller, open_drivers
from robot.hardware.motion_sim import EmulatorProcess
from sim.scenario import Scenario


def scenario(kind: str, seconds: float) -> Scenario:
    ref = {"kind": "min_jerk", "t0": 0.3, "duration": max(1.0, seconds - 1.5)}
    return Scenario.model_validate({
        "model": "mobile_manipulator", "controller": hardware_controller(kind).model_dump(),
        "reference": {"waist": {**ref, "target": 0.5}, "shoulder": {**ref, "target": 0.6}, "elbow": {**ref, "target": -1.0},
                      "base_linear": {**ref, "target": 0.5}, "base_angular": {**ref, "target": 0.4}},
        "timing": {"duration": seconds, "rate_hz": 25.0}})


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--rate", type=float, default=25.0, help="target loop rate, Hz")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    sys.setswitchinterval(0.001)
    results = []
    with EmulatorProcess(arm=(0.0, 1.0, -1.5)) as emu:
        for baud in (9600, 38400):
            for kind in ("pd", "ctp_decoupled", "ctp_wholebody"):
                emu.place((0.0, 1.0, -1.5))
                time.sleep(0.3)
                arm, base = open_drivers(emu.arm_url, emu.base_url, base_baud=9600, switch_baud=baud)
                backend = HardwareBackend(scenario(kind, args.seconds), arm=arm, base=base,
                                          config=LoopConfig(rate_hz=args.rate))
                backend.connect()
                backend.run()
                stats = backend.loop_stats()
                results.append({"pioneer_baud": baud, "katana_baud": 57600, "controller": kind,
                                "status": backend.status, **stats})
                backend.close()
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"target {args.rate:.0f} Hz, {args.seconds:.0f} s per run, emulators over pty (Katana 57600 baud)")
    print(f"{'Pioneer baud':>12} {'controller':>14} {'rate Hz':>8} {'busy ms':>8} {'max ms':>8} {'overruns':>8}  status")
    for r in results:
        print(f"{r['pioneer_baud']:>12} {r['controller']:>14} {r['rate_hz']:>8.2f} {1e3 * r['busy_mean_s']:>8.1f} "
              f"{1e3 * r['busy_max_s']:>8.1f} {r['overruns']:>8}  {r['status']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

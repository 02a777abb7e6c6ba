"""Loop rate of the RobotLoop against both emulators over pty at the real baud rates.

Katana at 57600 baud; Pioneer at 9600 (power-on) and after a HOSTBAUD switch to 38400.
The emulators run in a child process (their own interpreter) and move like the
simulated robot. Prints the achieved rate, the busy time per period and overruns.

``--simulated-time``: the emulators in this process on ``sim://`` links, everything on one
SimClock. Rate and busy time are then in the clock's time (the busy time is what the serial
wire and the protocol take per period, the same on any machine); ``wall s/s`` is the wall time
the machine spent per second of run (about 1 in real time).

    .venv/bin/python bench/hardware_loop.py [--seconds 5] [--rate 25] [--simulated-time]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from _options import positive

from robot.hardware.connect import open_drivers
from robot.hardware.motion_sim import EmulatorProcess
from sim.plants.robot_gains import hardware_controller
from sim.plants.robot_loop import LoopConfig, RobotLoop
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
    parser.add_argument("--seconds", type=positive(float, 600.0), default=5.0)
    parser.add_argument("--rate", type=positive(float, 1000.0), default=25.0, help="target loop rate, Hz")
    parser.add_argument("--simulated-time", action="store_true", help="emulators in this process on a SimClock")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    sys.setswitchinterval(0.001)
    results = []
    if args.simulated_time:
        from robot.hardware.clock import SimClock
        from robot.hardware.motion_sim import EmulatedRobots

        clock = SimClock()
        emu: Any = EmulatedRobots(arm=(0.0, 1.0, -1.5), transport="sim", clock=clock).start()
        settle = clock.sleep
    else:
        emu = EmulatorProcess(arm=(0.0, 1.0, -1.5))
        settle = time.sleep
    try:
        for baud in (9600, 38400):
            for kind in ("pd", "ctp_decoupled", "ctp_wholebody"):
                emu.place((0.0, 1.0, -1.5))
                settle(0.3)
                arm, base = open_drivers(emu.arm_url, emu.base_url, base_baud=9600, switch_baud=baud)
                backend = RobotLoop(scenario(kind, args.seconds), arm=arm, base=base,
                                          config=LoopConfig(rate_hz=args.rate))
                backend.connect()
                wall = time.perf_counter()
                backend.run()
                wall = time.perf_counter() - wall
                stats = backend.loop_stats()
                status = backend.status + (f" ({backend.fault.kind})" if backend.fault and backend.status == "faulted" else "")
                results.append({"pioneer_baud": baud, "katana_baud": 57600, "controller": kind, "status": status,
                                "wall_s_per_s": wall / backend.t if backend.t > 0 else float("nan"), **stats})
                backend.close()
    finally:
        emu.stop()
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    where = "in this process on a simulated clock" if args.simulated_time else "over pty in a child process"
    print(f"target {args.rate:.0f} Hz, {args.seconds:.0f} s per run, emulators {where} (Katana 57600 baud)")
    print(f"{'Pioneer baud':>12} {'controller':>14} {'rate Hz':>8} {'busy ms':>8} {'max ms':>8} {'overruns':>8} "
          f"{'wall s/s':>8}  status")
    for r in results:
        print(f"{r['pioneer_baud']:>12} {r['controller']:>14} {r['rate_hz']:>8.2f} {1e3 * r['busy_mean_s']:>8.1f} "
              f"{1e3 * r['busy_max_s']:>8.1f} {r['overruns']:>8} {r['wall_s_per_s']:>8.2f}  {r['status']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

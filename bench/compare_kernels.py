"""The simulator's speed at another commit beside this tree's, measured in the same run: whole-body CTP and arm
PD (the scenarios of ``mmlab bench``), real-time factor per CPU second, rounds interleaved so that both see
the same load.

    python bench/compare_kernels.py --before 537979c [--rounds 3] [--repeats 5]
    python bench/compare_kernels.py --before 537979c --compile   # first compile of the discrete loop instead

The other commit is unpacked (``git archive``) into a temporary folder; each measurement runs in a process of
its own on one tree, after a warm-up run (a cold compile cache compiles first, outside the timing). Prints the
load average before and after and the machine baseline (:mod:`experiments.machine_baseline`).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

MEASURE = """
import json, sys
from experiments.benchmark import arm_pd_scenario, realtime_factors, wholebody_ctp_scenario
repeats = int(sys.argv[1])
out = {}
for name, scenario in (("wholebody_ctp", wholebody_ctp_scenario()), ("arm_pd", arm_pd_scenario())):
    _, cpu, trace = realtime_factors(scenario, repeats)
    out[name] = cpu
    out[name + "_final"] = [float(x) for x in trace.position[-1]]
print(json.dumps(out))
"""


COMPILE = """
import json, time
start = time.perf_counter()
from sim.scenario import Scenario
from sim.simulation import run_scenario
imported = time.perf_counter()
run_scenario(Scenario.model_validate({"name": "c", "model": "arm", "timing": {"duration": 0.01}}))
print(json.dumps({"compile_s": time.perf_counter() - imported}))
"""


def _compile_seconds(tree: Path) -> float:
    """Seconds of the first 10 ms arm run (default timing: the discrete loop) with an empty compile cache."""
    with tempfile.TemporaryDirectory(prefix="mmlab-compile-") as cache:
        env = {**os.environ, "PYTHONPATH": str(tree), "MMLAB_CACHE_DIR": cache}
        env.pop("NUMBA_CACHE_DIR", None)
        done = subprocess.run([sys.executable, "-c", COMPILE], cwd=tree, env=env, capture_output=True, text=True,
                              timeout=1800, check=True)
    return float(json.loads(done.stdout.strip().splitlines()[-1])["compile_s"])


def _measure(tree: Path, repeats: int) -> dict[str, object]:
    env = {**os.environ, "PYTHONPATH": str(tree), "MMLAB_SKIP_WARMUP": "1"}
    done = subprocess.run([sys.executable, "-c", MEASURE, str(repeats)], cwd=tree, env=env, capture_output=True,
                          text=True, timeout=1800, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", required=True, help="commit to compare against (e.g. main)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=5, help="runs per figure, best kept (default 5)")
    parser.add_argument("--compile", action="store_true", help="time the discrete loop's first compile instead")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from experiments.machine_baseline import machine_baseline

    load = os.getloadavg()
    print(f"load average before: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} ({os.cpu_count()} cores)", flush=True)
    baseline = machine_baseline(1)
    with tempfile.TemporaryDirectory(prefix="mmlab-before-") as folder:
        before = Path(folder)
        archive = subprocess.run(["git", "archive", args.before], cwd=ROOT, capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(before)], input=archive.stdout, check=True)
        trees = {f"before ({args.before})": before, "this tree": ROOT}
        if args.compile:
            seconds: dict[str, list[float]] = {name: [] for name in trees}
            for r in range(args.rounds):
                for name, tree in trees.items():
                    seconds[name].append(_compile_seconds(tree))
                    print(f"round {r + 1} {name:22s} first compile of the discrete loop {seconds[name][-1]:6.1f} s", flush=True)
            load = os.getloadavg()
            a, b = (min(v) for v in seconds.values())
            print(f"\ndiscrete loop's first compile (empty cache), best of {args.rounds}: {a:.1f} s before, {b:.1f} s now "
                  f"({b / a:.2f}); load average after {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
            return 0
        for tree in trees.values():  # warm-up: compile or load, outside the timing
            _measure(tree, 1)
        best: dict[str, dict[str, float]] = {name: {} for name in trees}
        finals: dict[str, dict[str, list[float]]] = {name: {} for name in trees}
        for r in range(args.rounds):
            for name, tree in trees.items():
                got = _measure(tree, args.repeats)
                for key in ("wholebody_ctp", "arm_pd"):
                    best[name][key] = max(best[name].get(key, 0.0), float(got[key]))
                    finals[name][key] = got[key + "_final"]
                print(f"round {r + 1} {name:22s} whole-body CTP {got['wholebody_ctp']:7.0f} x, arm PD {got['arm_pd']:7.0f} x "
                      "(real time per CPU second)", flush=True)
    baseline = min(baseline, machine_baseline(1))
    load = os.getloadavg()
    names = list(trees)
    print()
    for key, label in (("wholebody_ctp", "whole-body CTP"), ("arm_pd", "arm PD")):
        a, b = best[names[0]][key], best[names[1]][key]
        same = max(abs(x - y) for x, y in zip(finals[names[0]][key], finals[names[1]][key], strict=True))
        print(f"{label:15s} best per CPU second: {names[0]} {a:7.0f} x, {names[1]} {b:7.0f} x, ratio {b / a:.2f}; "
              f"final positions differ by {same:.1e} rad")
    print(f"machine baseline (fixed compiled workload, same run): {1e3 * baseline:.1f} ms; load average after "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

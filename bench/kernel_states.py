"""Final states of a fixed set of runs through every kernel entry point, to show that a change to the kernel
left its results unchanged (to 1e-12).

``--record FILE`` writes them (run it on the commit before the change); ``--check FILE`` runs them again and
prints the largest difference per run (exit 1 above the tolerance). The runs: the bench's whole-body CTP and arm
PD, decoupled CTP, saturation-aware CTP, a custom law, both continuous integrators, the shipped validation
scenarios (disturbances, slip), 2 s each.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

TOLERANCE = 1e-12
"""Largest allowed difference, relative to max(1, |value|)."""


def cases() -> dict[str, object]:
    """Name -> Scenario, each short (2 s or less)."""
    from pydantic import ValidationError

    from experiments.benchmark import arm_pd_scenario, custom_ctp_scenario, wholebody_ctp_scenario
    from experiments.shipped_scenarios import load_named, scenario_names
    from sim.scenario import Scenario

    def shorten(sc: Scenario, seconds: float = 2.0, **timing: object) -> Scenario:
        data = sc.model_dump()
        data["timing"] = {**data["timing"], "duration": min(seconds, sc.timing.duration), **timing}
        return Scenario.model_validate(data)

    out: dict[str, object] = {
        "wholebody_ctp": shorten(wholebody_ctp_scenario(2.0)),
        "arm_pd": shorten(arm_pd_scenario(2.0)),
        "custom_ctp": shorten(custom_ctp_scenario(2.0)),
    }
    wb = wholebody_ctp_scenario(2.0)
    for kind in ("ctp_decoupled", "ctp_wholebody_saturation", "pd"):
        out[f"mm_{kind}"] = wb.model_copy(update={"controller": wb.controller.model_copy(update={"kind": kind})})
    arm = arm_pd_scenario(1.0)
    ctp_arm = arm.model_copy(update={"controller": arm.controller.model_copy(update={"kind": "ctp_decoupled"})})
    out["arm_ctp_radau"] = shorten(ctp_arm, 1.0, control="continuous", integrator="radau")
    out["arm_ctp_ros2"] = shorten(ctp_arm, 1.0, control="continuous", integrator="ros2")
    for name in scenario_names():
        sc = load_named(name)
        try:
            out[f"shipped_{name}"] = shorten(sc, 2.0)
        except ValidationError:  # a disturbance after 2 s: the whole scenario
            out[f"shipped_{name}"] = sc
    return out


def final_states() -> dict[str, list[float]]:
    """Name -> the run's final state, then its final applied and commanded torques and its last sample time."""
    from sim.simulation import run_scenario

    states: dict[str, list[float]] = {}
    for name, sc in cases().items():
        trace = run_scenario(sc)
        last = [*trace.position[-1], *trace.velocity[-1], *trace.base_xy[-1], *trace.generalized_force[-1],
                *trace.actuator[-1], float(trace.t[-1]), float(len(trace.t))]
        states[name] = [float(x) for x in last]
    return states


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--record", type=Path)
    group.add_argument("--check", type=Path)
    args = parser.parse_args(argv)
    states = final_states()
    if args.record:
        args.record.write_text(json.dumps(states, indent=1) + "\n")
        print(f"recorded {len(states)} runs in {args.record}")
        return 0
    saved = json.loads(args.check.read_text())
    worst = 0.0
    for name, values in saved.items():
        now = np.asarray(states[name])
        was = np.asarray(values)
        if now.shape != was.shape:
            print(f"{name}: {now.shape} values, saved {was.shape}")
            worst = np.inf
            continue
        diff = float(np.max(np.abs(now - was) / np.maximum(1.0, np.abs(was))))
        worst = max(worst, diff)
        print(f"{name:40s} largest relative difference {diff:.1e}")
    print(f"worst {worst:.1e} (tolerance {TOLERANCE:.0e}) over {len(saved)} runs")
    return 0 if worst <= TOLERANCE else 1


if __name__ == "__main__":
    sys.exit(main())

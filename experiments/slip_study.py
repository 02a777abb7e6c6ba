"""What wheel slip costs each controller (thesis future work 2).

The manoeuvre of the coupling study (:func:`experiments.reproduce.coupled_scenario`:
the base drives 1 m and turns 1.2 rad while the arm moves) run by PD,
decoupled CTP and whole-body CTP, each on the no-side-slip plant, on the
slipping skid-steer plant (``base_model: slip``, rolling wheels) and on the
same with spinning wheels (``slip_wheels``: ``base.slip_longitudinal``, whose
contacts carry the physical traction, twice the thesis's B straight ahead). The controllers are the
same in both runs: the CTPs keep the no-slip model as their internal model,
as a real controller would; only the plant changes. Two timings:

* ``continuous``: controller inside the ODE with the thesis's gains (PD:
  tuned in simulation, CTP: hardware gains), as the thesis simulated;
* ``discrete``: 1 kHz with zero-order hold (the console and hardware), with
  gains that loop holds (CTP e'' + 40 e' + 400 e = 0; PD as below).

ITAE per axis (rad*s, m*s for base_linear) and the slip/no-slip ratios;
the largest lateral sliding speed of the base and the largest longitudinal
slip of a side's wheels (``R w - (v -+ omega L/2)``) show how much it slid.

Run: ``python -m experiments.slip_study --out report/slip`` (about 10 s).
"""

from __future__ import annotations

import argparse
import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments.reproduce import coupled_scenario
from experiments.thesis_values import GAINS
from robot.model.axes import AXES
from robot.params import load_params
from sim.scenario import Scenario
from sim.simulation import Simulation, trace_from_samples

MM_AXES = AXES["mobile_manipulator"]
CONTROLLERS = ("pd", "ctp_decoupled", "ctp_wholebody")
PLANTS = ("no_slip", "slip", "slip_wheels")
SLIPPING = ("slip", "slip_wheels")
TIMINGS = ("continuous", "discrete")
DISCRETE_GAINS = {
    "pd": {"base_linear": (1000.0, 300.0), "base_angular": (300.0, 30.0), "waist": (200.0, 3.0),
           "shoulder": (200.0, 3.0), "elbow": (200.0, 3.0)},
    "ctp": {a: (400.0, 40.0) for a in MM_AXES},
}
"""(Kp, Kd) for the 1 kHz loop: CTP critically damped at 20 rad/s; PD at the arm benchmark's gains, the base's
scaled to its mass and yaw inertia."""


@dataclass(frozen=True)
class Cell:
    """One run: ITAE per axis, status, the base's largest lateral sliding speed and wheel slip (m/s)."""

    itae: dict[str, float]
    status: str
    max_lateral_speed: float
    max_wheel_slip: float = 0.0


def study_scenario(controller: str, plant: str, timing: str) -> Scenario:
    """The coupled manoeuvre for one controller, plant and timing."""
    base = coupled_scenario("ctp_wholebody", base_model="slip" if plant in SLIPPING else plant)
    family = "pd" if controller == "pd" else "ctp"
    table = GAINS[family] if timing == "continuous" else DISCRETE_GAINS[family]
    gains = {a: {"kp": kp, "kd": kd} for a, (kp, kd) in table.items()}
    spec = base.controller.model_copy(update={"kind": controller, "gains": {}})
    data = base.model_dump(mode="json")
    if plant == "slip_wheels":
        data["params"] = {**data.get("params", {}), "base.slip_longitudinal": True}
    data.update({"name": f"slip_study_{controller}_{plant}_{timing}",
                 "controller": {**spec.model_dump(mode="json"), "gains": gains},
                 "timing": {**data["timing"], "control": timing}})
    return Scenario.model_validate(data)


def run_cell(scenario: Scenario) -> Cell:
    """Run one scenario; the lateral velocity is the slip plant's extra state (0 on the no-slip plant)."""
    sim = Simulation(scenario)
    out = sim.advance(scenario.timing.n_steps)
    status = sim.status if sim.status != "running" else "finished"
    trace = trace_from_samples(scenario, out, status, sim.t_fail, 0.0)
    n = len(trace.axes)
    lateral = out["y"][:, 2 * n + 2] if out["y"].shape[1] > 2 * n + 2 else np.zeros(1)
    itae = {a: float(v["itae"]) for a, v in trace.metrics()["axes"].items()}
    wheel = 0.0
    if out["y"].shape[1] > 2 * n + 3:  # spinning wheels: [w_r, w_l] after v_lat
        b = load_params(scenario.params).base
        v, w = out["y"][:, n], out["y"][:, n + 1]
        along = np.column_stack((b.wheel_radius_right * out["y"][:, 2 * n + 3] - (v + 0.5 * b.track * w),
                                 b.wheel_radius_left * out["y"][:, 2 * n + 4] - (v - 0.5 * b.track * w)))
        wheel = float(np.max(np.abs(along)))
    return Cell(itae, status, float(np.max(np.abs(lateral))), wheel)


def run_study() -> dict[str, dict[str, dict[str, Cell]]]:
    """cells[timing][controller][plant]."""
    return {t: {c: {p: run_cell(study_scenario(c, p, t)) for p in PLANTS} for c in CONTROLLERS} for t in TIMINGS}


def _fmt(x: float) -> str:
    return f"{x:.3e}" if np.isfinite(x) else "-"


def write_report(cells: dict[str, dict[str, dict[str, Cell]]], out: Path) -> Path:
    """report.md, slip_cost.csv and slip_cost.json in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for timing, by_ctrl in cells.items():
        for ctrl, by_plant in by_ctrl.items():
            for axis in MM_AXES:
                rigid, slip = by_plant["no_slip"].itae[axis], by_plant["slip"].itae[axis]
                wheels = by_plant["slip_wheels"].itae[axis]
                rows.append({"timing": timing, "controller": ctrl, "axis": axis, "itae_no_slip": rigid,
                             "itae_slip": slip, "ratio": slip / rigid if rigid > 0 else float("nan"),
                             "itae_slip_wheels": wheels,
                             "ratio_wheels": wheels / rigid if rigid > 0 else float("nan")})
    with (out / "slip_cost.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    summary = {t: {c: {p: {"itae": cell.itae, "status": cell.status, "max_lateral_speed_mps": cell.max_lateral_speed,
                           "max_wheel_slip_mps": cell.max_wheel_slip}
                       for p, cell in bp.items()} for c, bp in bc.items()} for t, bc in cells.items()}
    (out / "slip_cost.json").write_text(json.dumps(summary, indent=2))
    lines = ["# What wheel slip costs each controller", "",
             "Coupled manoeuvre (base drives 1 m and turns 1.2 rad while the arm moves, min-jerk references, "
             "10 s). Same controller on every plant; the CTPs keep the no-slip model. ITAE in rad*s "
             "(m*s for base_linear); ratio = slip / no-slip; wheels: the slip plant with spinning wheels "
             "(base.slip_longitudinal; physical traction, twice the thesis's B straight ahead).", ""]
    for timing, by_ctrl in cells.items():
        lines += [f"## {timing} control", "",
                  "| axis | " + " | ".join(f"{c} no-slip | {c} slip | ratio | {c} wheels | ratio" for c in CONTROLLERS)
                  + " |", "|---|" + "---|---|---|---|---|" * len(CONTROLLERS)]
        for axis in MM_AXES:
            parts = []
            for ctrl in CONTROLLERS:
                rigid = by_ctrl[ctrl]["no_slip"].itae[axis]
                cells_here = [_fmt(rigid)]
                for plant in SLIPPING:
                    value = by_ctrl[ctrl][plant].itae[axis]
                    cells_here += [_fmt(value), f"{value / rigid:.3g}" if rigid > 0 else "-"]
                parts.append(" | ".join(cells_here))
            lines.append(f"| {axis} | " + " | ".join(parts) + " |")
        lines += ["", "| controller | status no-slip | status slip | status wheels | largest lateral sliding speed "
                  "slip / wheels (m/s) | largest wheel slip (m/s) |", "|---|---|---|---|---|---|"]
        for ctrl in CONTROLLERS:
            bp = by_ctrl[ctrl]
            lines.append(f"| {ctrl} | {bp['no_slip'].status} | {bp['slip'].status} | {bp['slip_wheels'].status} | "
                         f"{bp['slip'].max_lateral_speed:.3g} / {bp['slip_wheels'].max_lateral_speed:.3g} | "
                         f"{bp['slip_wheels'].max_wheel_slip:.3g} |")
        lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m experiments.slip_study --out DIR``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("report/slip"))
    args = parser.parse_args(argv)
    path = write_report(run_study(), args.out)
    print(path.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Reproduce tables 3.5 and 3.6 of the thesis, plus two studies it could not run.

* Tables 3.5/3.6: every axis alone (the others held still, as the thesis
  tuned them), continuous control as the thesis simulated, 20 s; PD with the
  thesis's gains and the step 0 -> 1 at t = 1 s, CTP with its hardware gains
  and the steep exponential (tau = 0.1 s); without and with encoder noise
  (3 counts; PD then uses the gains the thesis tuned with noise). The claim
  checked: CTP's ITAE is lower than PD's in every cell.
* Robustness: CTP whose model's masses, inertias and friction are off by
  -20 % and +20 % (the plant stays nominal).
* Coupling: decoupled CTP (arm model + base model, as on the thesis's
  hardware) against whole-body CTP (the full coupled model) on a manoeuvre
  where the base turns and drives while the arm moves.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiments.thesis_values import GAINS, RESULTS
from sim.axes import ARM_AXES
from sim.axes import BASE_AXES as _BASE
from sim.metrics import format_settling
from sim.scenario import Scenario
from sim.simulation import run_scenario
from sim.trace import Trace

BASE_AXES = _BASE[::-1]
"""base_angular first: the order of the thesis's base tables"""
DURATION = 20.0


def axis_scenario(axis: str, controller: str, noise: bool, model_scale: float = 1.0, duration: float = DURATION) -> Scenario:
    """One axis alone, continuous control, thesis gains; controller 'pd' or 'ctp'."""
    model = "arm" if axis in ARM_AXES else "base"
    axes = ARM_AXES if model == "arm" else ("base_linear", "base_angular")
    table = "pd_noise" if (controller == "pd" and noise) else controller
    kp, kd = GAINS[table][axis]
    reference = {"kind": "step", "target": 1.0, "t0": 1.0} if controller == "pd" else \
        {"kind": "exponential", "target": 1.0, "t0": 1.0, "tau": 0.1}
    return Scenario.model_validate({
        "name": f"{axis}_{controller}{'_noise' if noise else ''}", "model": model,
        "controller": {"kind": "pd" if controller == "pd" else "ctp_decoupled", "gains": {axis: {"kp": kp, "kd": kd}},
                       "model_scale": model_scale},
        "reference": {axis: reference}, "locked": [a for a in axes if a != axis],
        "sensor": {"kind": "encoder" if noise else "ideal", "noise_counts": 3, "seed": 7},
        "timing": {"duration": duration, "control": "continuous", "rate_hz": 1000.0},
    })


@dataclass
class Cell:
    """One axis x controller x noise result."""

    axis: str
    controller: str
    noise: bool
    itae: float
    settling: float | None
    status: str


@dataclass
class Report:
    cells: list[Cell] = field(default_factory=list)
    robustness: list[dict[str, Any]] = field(default_factory=list)
    coupling: dict[str, Any] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)

    def cell(self, axis: str, controller: str, noise: bool) -> Cell:
        return next(c for c in self.cells if c.axis == axis and c.controller == controller and c.noise == noise)


def _run_cell(axis: str, controller: str, noise: bool, duration: float) -> Cell:
    tr = run_scenario(axis_scenario(axis, controller, noise, duration=duration))
    m = tr.metrics()["axes"][axis]
    return Cell(axis, controller, noise, m["itae"] if tr.status == "finished" else float("inf"), m["settling_time"], tr.status)


def coupled_scenario(kind: str, duration: float = 10.0) -> Scenario:
    """Base turns and drives while the arm moves: the thesis's CTP hardware gains."""
    gains = {a: {"kp": kp, "kd": kd} for a, (kp, kd) in GAINS["ctp"].items()}
    ref = {
        "base_linear": {"kind": "min_jerk", "target": 1.0, "t0": 0.5, "duration": 3.0},
        "base_angular": {"kind": "min_jerk", "target": 1.2, "t0": 0.5, "duration": 2.0},
        "waist": {"kind": "min_jerk", "target": 1.0, "t0": 1.0, "duration": 1.5},
        "shoulder": {"kind": "min_jerk", "target": 0.8, "t0": 1.0, "duration": 1.5},
        "elbow": {"kind": "min_jerk", "target": -0.9, "t0": 1.0, "duration": 1.5},
    }
    return Scenario.model_validate({
        "name": f"coupled_{kind}", "model": "mobile_manipulator",
        "controller": {"kind": kind, "gains": gains}, "reference": ref,
        "timing": {"duration": duration, "control": "continuous", "rate_hz": 1000.0},
    })


def run_reproduction(duration: float = DURATION, progress: Any = None) -> tuple[Report, dict[str, Trace]]:
    """All runs; ``progress`` (optional) is called with a label per run."""
    report = Report()
    traces: dict[str, Trace] = {}
    for axis in (*ARM_AXES, *BASE_AXES):
        for noise in (False, True):
            for controller in ("pd", "ctp"):
                if progress:
                    progress(f"{axis} {controller}{' noise' if noise else ''}")
                report.cells.append(_run_cell(axis, controller, noise, duration))
            pd, ctp = report.cell(axis, "pd", noise), report.cell(axis, "ctp", noise)
            if not ctp.itae < pd.itae:
                report.failures.append(f"{axis}{' with noise' if noise else ''}: CTP ITAE {ctp.itae:.4g} "
                                       f"is not below PD's {pd.itae:.4g}, though the thesis claims it is")
    for axis in (*ARM_AXES, *BASE_AXES):
        row: dict[str, Any] = {"axis": axis, "nominal": report.cell(axis, "ctp", False).itae, "pd": report.cell(axis, "pd", False).itae}
        for scale in (0.8, 1.2):
            if progress:
                progress(f"{axis} ctp model x{scale}")
            tr = run_scenario(axis_scenario(axis, "ctp", False, model_scale=scale, duration=duration))
            row[f"x{scale}"] = tr.metrics()["axes"][axis]["itae"] if tr.status == "finished" else float("inf")
        report.robustness.append(row)
    for kind in ("ctp_decoupled", "ctp_wholebody"):
        if progress:
            progress(f"coupled manoeuvre {kind}")
        tr = run_scenario(coupled_scenario(kind))
        traces[kind] = tr
        report.coupling[kind] = {a: v["itae"] for a, v in tr.metrics()["axes"].items()} | {"status": tr.status}
    return report, traces


def _fmt(x: float | None) -> str:
    if x is None:
        return "N.E."
    if not np.isfinite(x):
        return "diverged"
    return f"{x:.3e}"


def write_report(report: Report, traces: dict[str, Trace], out: Path) -> Path:
    """Markdown report, CSVs and PNG figures into ``out``."""
    from experiments.figures import trace_figure
    from experiments.reproduce_figures import itae_bars

    out.mkdir(parents=True, exist_ok=True)
    with (out / "tables_3_5_3_6.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["axis", "controller", "noise", "itae", "settling_time", "status", "thesis_itae", "thesis_settling"])
        for c in report.cells:
            idx = (0 if c.controller == "pd" else 1) + (4 if c.noise else 0)
            w.writerow([c.axis, c.controller, c.noise, c.itae, c.settling, c.status, RESULTS[c.axis][idx], RESULTS[c.axis][idx + 2]])
    with (out / "robustness.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["axis", "pd", "ctp_nominal", "ctp_model_x0.8", "ctp_model_x1.2"])
        for r in report.robustness:
            w.writerow([r["axis"], r["pd"], r["nominal"], r["x0.8"], r["x1.2"]])
    (out / "coupling.json").write_text(json.dumps(report.coupling, indent=2))
    itae_bars(report, out / "itae_pd_vs_ctp.png")
    for kind, tr in traces.items():
        trace_figure(tr, out / f"coupled_{kind}.png", title=f"coupled manoeuvre, {kind}")

    lines = ["# Reproduction of tables 3.5 and 3.6", "",
             "Each axis alone (the others held still), continuous control (fixed-step Radau IIA at 1 kHz), "
             f"{DURATION:.0f} s runs; PD: step 0 -> 1 rad (m) at t = 1 s with the thesis's gains; CTP: exponential "
             "(tau 0.1 s) with its hardware gains; noise: 3 encoder counts (PD with the noise-tuned gains). "
             "Settling: 2 % band, N.E. = never. Thesis values beside ours.", ""]
    for title, axes in (("Table 3.5 (arm, rad·s)", ARM_AXES), ("Table 3.6 (base; angular rad·s, linear m·s)", BASE_AXES)):
        lines += [f"## {title}", "",
                  "| axis | noise | ITAE PD | ITAE CTP | thesis PD | thesis CTP | t PD | t CTP | thesis t PD | thesis t CTP | CTP better |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for axis in axes:
            for noise in (False, True):
                pd, ctp = report.cell(axis, "pd", noise), report.cell(axis, "ctp", noise)
                o = 4 if noise else 0
                th = RESULTS[axis]
                lines.append(f"| {axis} | {'yes' if noise else 'no'} | {_fmt(pd.itae)} | {_fmt(ctp.itae)} | {_fmt(th[o])} | "
                             f"{_fmt(th[o + 1])} | {format_settling(pd.settling)} | {format_settling(ctp.settling)} | "
                             f"{format_settling(th[o + 2])} | {format_settling(th[o + 3])} | {'yes' if ctp.itae < pd.itae else 'NO'} |")
        lines.append("")
    lines += ["## CTP with a wrong model (plant nominal)", "", "| axis | PD | CTP nominal | CTP model -20 % | CTP model +20 % |",
              "|---|---|---|---|---|"]
    for r in report.robustness:
        lines.append(f"| {r['axis']} | {_fmt(r['pd'])} | {_fmt(r['nominal'])} | {_fmt(r['x0.8'])} | {_fmt(r['x1.2'])} |")
    lines += ["", "## Decoupled vs whole-body CTP on a coupled manoeuvre", "",
              "Base drives 1 m and turns 1.2 rad while the arm moves (min-jerk references), thesis CTP gains, "
              "continuous control, 10 s.", "",
              "| axis | ITAE decoupled | ITAE whole-body |", "|---|---|---|"]
    for a in ("base_linear", "base_angular", *ARM_AXES):
        lines.append(f"| {a} | {_fmt(report.coupling['ctp_decoupled'][a])} | {_fmt(report.coupling['ctp_wholebody'][a])} |")
    lines += ["", "## Checks", ""]
    lines += [f"- FAILED: {f}" for f in report.failures] or ["- CTP's ITAE is below PD's in every cell, as the thesis claims."]
    lines += ["", "Figures: itae_pd_vs_ctp.png, coupled_ctp_decoupled.png, coupled_ctp_wholebody.png; data: *.csv, coupling.json."]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path

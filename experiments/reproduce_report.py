"""Write the reproduction: report.md, report.json (both protocols), CSVs and figures."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from experiments.fair_protocol import COMMAND_BOUND, FAIR_RATE_HZ, FAIR_READING, REFERENCES, SETTLED_AFTER
from experiments.gap_hypotheses import CRITERION, readings_table
from experiments.reproduce import ANALYTIC_READINGS, DURATION, Cell, Report
from sim.metrics import format_settling
from sim.trace import Trace


def _fmt(x: float | None) -> str:
    if x is None:
        return "N.E."
    if not math.isfinite(x):
        return "diverged"
    return f"{x:.3e}"


def _ratio(x: float | None) -> str:
    return "—" if x is None else f"x{x:.3g}"


def _settling(c: Cell) -> str:
    s = format_settling(c.settling)
    return f"{s} (= ref)" if c.settling_is_reference else s


def report_json(report: Report) -> dict[str, Any]:
    """The report.json document."""
    return {
        "protocols": {
            "thesis": {"description": "continuous control, no actuator limits, the thesis's gains; PD on the step, "
                                      "CTP on the exponential (tau 0.1 s); noise read as a difference quotient",
                       "cells": [c.as_json() for c in report.thesis]},
            "fair": {"description": f"both controllers on the same reference, actuators saturating at the robot's "
                                    f"limits, discrete control at {FAIR_RATE_HZ:g} Hz, sensors read '{FAIR_READING}', "
                                    "gains tuned under these conditions",
                     "quick": report.quick,
                     "gains": {k: {kk: v[kk] for kk in ("kp", "kd", "itae", "interior")} for k, v in report.fair_gains.items()},
                     "cells": [c.as_json() for c in report.fair]},
        },
        "criterion": CRITERION,
        "hypotheses": report.all_hypotheses(),
        "status_counts": report.status_counts(),
        "readings": report.readings,
        "lab_protocol": report.lab_protocol,
        "lab_protocol_reason": report.lab_protocol_reason or None,
        "verdicts": report.verdicts(),
        "physics_failures": report.physics_failures,
        "robustness": report.robustness,
        "coupling": report.coupling,
        "monte_carlo": report.monte_carlo,
    }


def _cell_table(cells: list[Cell], with_reference: bool) -> list[str]:
    head = ("| axis | noise | ctrl | " + ("reference | " if with_reference else "")
            + "Kp | Kd | ITAE | thesis ITAE | ratio | t_s final-value | t_s tracking | thesis t_s | "
              "peak torque / limit (N·m) | " + ("peak commanded (N·m) | saturated | chatter (1/s) | " if with_reference else "")
            + "status |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for c in cells:
        expl = c.status + (f": {c.hypothesis} (x{c.explained_ratio:.3g})" if c.status == "explained" else "")
        lines.append(
            f"| {c.axis} | {'yes' if c.noise else 'no'} | {c.controller.upper()} | "
            + (f"{c.reference} | " if with_reference else "")
            + f"{c.kp:.4g} | {c.kd:.4g} | {_fmt(c.itae)} | {_fmt(c.thesis_itae)} | {_ratio(c.ratio)} | {_settling(c)} | "
              f"{format_settling(c.tracking_settling)} | {format_settling(c.thesis_settling)} | "
              f"{c.peak_torque:.3g} / {c.torque_limit:.3g} | "
            + (f"{c.peak_commanded:.3g} | {100 * c.saturated_fraction:.1f} % | {c.chatter_hz:.3g} | " if with_reference else "")
            + f"{expl} |")
    return lines


def _hypothesis_section(report: Report) -> list[str]:
    """The readings judged on their classes, then the proofs and the per-cell ratios of each reading."""
    counts = report.status_counts()
    lines = [*readings_table(report.hypotheses), "",
             "Statuses: " + "; ".join(f"{p}: " + ", ".join(f"{n} {s}" for s, n in c.items()) for p, c in counts.items()), ""]
    proofs = [c for c in (*report.thesis, *report.fair) if c.status == "thesis_inconsistent"]
    if proofs:
        lines += ["### Thesis inconsistent: the proofs", ""]
        lines += [f"- **{c.id}** (ratio {_ratio(c.ratio)}): {c.inconsistency}" for c in proofs] + [""]
    anchors = [c for c in report.thesis if c.analytic_itae is not None]
    if anchors:
        names = list(ANALYTIC_READINGS)
        lines += ["### Noise-free CTP: closed-form ITAE of e'' + Kd e' + Kp e = 0 (thesis's gains)", "",
                  "Closed form of :mod:`sim.analytic_itae` (continuous, no limits), per declared reading that changes "
                  "the error equation or its units (— : not a reading of that cell's class); ratio = value / thesis.", "",
                  "| cell | Kp | Kd | simulated ITAE | " + " | ".join(names) + " | thesis |",
                  "|" + "---|" * (5 + len(names))]
        for c in anchors:
            got = c.analytic_itae["readings"]
            vals = " | ".join(f"{got[n]['itae']:.4g} (x{got[n]['ratio']:.3g})" if n in got else "—" for n in names)
            lines.append(f"| {c.id} | {c.kp:g} | {c.kd:g} | {_fmt(c.itae)} | {vals} | {c.thesis_itae:.4g} |")
        lines.append("")
    lines += ["### Every cell under every reading of its class (ratio ours / thesis)", ""]
    for c in (*report.thesis, *report.fair):
        if c.hypotheses:
            tried = "; ".join(f"{h['name']} {_ratio(h['ratio'])}{'' if h['class_passed'] else ' (class failed)'}"
                              for h in c.hypotheses)
            lines.append(f"- {c.id} ({_ratio(c.ratio)}, **{c.status}**): {tried}")
    return [*lines, ""]


def report_markdown(report: Report) -> str:
    """report.md text."""
    lines = ["# Reproduction of tables 3.5 and 3.6, two protocols", ""]
    lines += ["## Verdicts", ""] + [f"- {v}" for v in report.verdicts()]
    lines += [f"- FAILED physics check: {f}" for f in report.physics_failures] or ["- every check of the simulator's "
              "own physics passed (runs finished, applied torque within the limits, the tuner's ITAE = the full "
              "simulator's for every fair cell's gains and limits with an exact sensor)"]
    lines += ["", "Settling times: *final-value* = after which |q - r_final| stays within 2 % of the change "
              "(the thesis's); *tracking* = after which |r(t) - q(t)| stays within 2 % of the change. "
              "'(= ref)' marks a final-value settling time equal to the reference's own time to enter the band "
              "(1.391 s for the exponential, 1 + 0.1 ln 50): there it measures the reference, not the controller. "
              "N.E. = never within the run. Ratio = ours / thesis's ITAE; a gap is a ratio outside [1/3, 3].", ""]
    lines += ["## Protocol `thesis`: as the thesis wrote it", "",
              f"Each axis alone (the others held still), continuous control (Radau IIA at 1 kHz), {DURATION:.0f} s, "
              "no actuator limits (the limit column shows what the robot could give); PD on the step 0 -> 1 at 1 s "
              "with the thesis's gains (the noise-tuned ones with noise), CTP on the exponential (tau 0.1 s) with "
              "its hardware gains; noise: 3 counts, read as a difference quotient.", ""]
    lines += [*_cell_table(report.thesis, with_reference=False), ""]
    lines += ["## Protocol `fair`: same reference, real actuators, discrete control, robot sensors", "",
              f"Both controllers on the same reference ({', '.join(REFERENCES)}, 0 -> 1 from 1 s), actuators "
              f"saturating at the params file's limits, discrete control at {FAIR_RATE_HZ:g} Hz with zero-order "
              f"hold, sensors read '{FAIR_READING}' (encoders quantise; with noise +-3 counts), gains tuned under "
              "exactly these conditions by the project's grid tuner: least ITAE among the gains whose commanded "
              f"torque stays within {COMMAND_BOUND:g}x the limit from {SETTLED_AFTER:g} s after the reference starts "
              "(docs/science.md)"
              + (" (QUICK: coarse grid, 6 s runs)" if report.quick else "") + ". Thesis values are those of the "
              "same axis, controller and noise (the thesis ran no such protocol).", ""]
    lines += [*_cell_table(report.fair, with_reference=True), ""]
    spread = [c.sensitivity for c in report.fair]
    if spread:
        lines += [f"Spread: quantised, sampled feedback is chaotic (one count rounded the other way parts two runs). "
                  f"Another noise seed (noisy cells) or an initial position {0.37:g} of a count off (clean cells) "
                  f"changes a fair cell's ITAE by up to {max(spread):.0%} (median {sorted(spread)[len(spread) // 2]:.1%}). "
                  "Differences between PD and CTP within twice their spread (or 0.5 %) are ties in the verdicts.", ""]
    edge = [f"{k}: {v['interior']}" for k, v in report.fair_gains.items() if v.get("interior") != "interior"]
    lines += ["Tuned optima: " + ("all interior to their boxes." if not edge else "; ".join(edge)), ""]
    lines += ["## Readings of the protocol, declared before running, judged on their whole class", ""]
    lines += _hypothesis_section(report)
    lines += ["## Appendix: the sensor readings of 3.4", "",
              "The thesis says only 'an error equivalent to 3 encoder counts per revolution on the sensor' (3.4). "
              "Readings: difference_quotient (the error's difference quotient enters the velocity), position_only "
              "(the velocity is exact), sampled (the encoder read at its own rate, derivative over that period), "
              "robot (arm sampled at its sensor rate, base velocity as the Pioneer reports it). Fair rows use the "
              "gains tuned for the fair protocol's reading; thesis rows the thesis's gains (continuous control "
              "admits only the first two).", "",
              "| protocol | reading | axis | ITAE PD | ITAE CTP | CTP better |", "|---|---|---|---|---|---|"]
    for r in report.readings:
        lines.append(f"| {r['protocol']} | {r['reading']} | {r['axis']} | {_fmt(r['pd_itae'])} | {_fmt(r['ctp_itae'])} | "
                     f"{'yes' if r['ctp_better'] else 'NO'} |")
    lines.append("")
    if report.robustness:
        lines += ["## CTP with a wrong model (plant nominal, thesis protocol)", "",
                  "| axis | PD | CTP nominal | CTP model -20 % | CTP model +20 % |", "|---|---|---|---|---|"]
        for r in report.robustness:
            lines.append(f"| {r['axis']} | {_fmt(r['pd'])} | {_fmt(r['nominal'])} | {_fmt(r['x0.8'])} | {_fmt(r['x1.2'])} |")
        lines.append("")
    if report.coupling:
        from experiments.coupling_report import coupling_markdown

        lines += [coupling_markdown(report.coupling)]
    lines += _monte_carlo_section(report.monte_carlo)
    lines += ["## Chapter 4 on the emulators", ""]
    if report.lab_protocol is None:
        lines += [f"Not in this report: {report.lab_protocol_reason}.", ""]
    else:
        from experiments.lab_protocol_gaps import summary_markdown

        lp = report.lab_protocol
        lines += [f"{lp['repeats']} repeat(s) (the thesis ran 7: `mmlab lab-protocol --repeats 7`), {lp['hardware']}.", "",
                  summary_markdown(lp).replace("## ", "### "), ""]
    lines += ["Data: report.json, tables_3_5_3_6.csv; figures: itae_pd_vs_ctp.png."]
    return "\n".join(lines) + "\n"


def _monte_carlo_section(mc: dict[str, Any] | None) -> list[str]:
    """The reduced Monte-Carlo: median (5-95 %) total ITAE and fraction diverged per manoeuvre and controller."""
    lines = ["## Monte-Carlo over model errors (reduced)", ""]
    if mc is None:
        return [*lines, "Not in a quick run (`mmlab robustness` runs the full study).", ""]
    lines += [f"{mc['samples']} random priors at +-{mc['level_percent']:g} % error on {', '.join(mc['perturbed'])} "
              f"({mc['runs']} runs, {mc['wall_s']:.0f} s); discrete 1 kHz, 3-count encoders, saturation at "
              + ", ".join(f"{k} {v:g}" for k, v in mc["torque_limits"].items()) + " N*m; CTP gains Kp 400, Kd 40. "
              "\"identified\": the prior refined by identification from simulated logs of the robot (what it cannot "
              "tell keeps the prior's error). Total ITAE of the axes (rad*s and m*s): median (5-95 %); "
              "`mmlab robustness` runs 500 samples at 5, 10, 20 and 30 %.", "",
              "| manoeuvre | controller | model | median | 5-95 % | diverged |", "|---|---|---|---|---|---|"]
    for s in mc["summary"]:
        lines.append(f"| {s['manoeuvre']} | {s['controller']} | {s['model']} | {_fmt(s['itae_median'])} | "
                     f"{_fmt(s['itae_p05'])}-{_fmt(s['itae_p95'])} | {100 * s['diverged_fraction']:.0f} % |")
    lines.append("")
    for man, row in mc["conclusions"].items():
        if not isinstance(row, dict):
            continue
        parts = [f"{model}: whole-body {row[model]['wholebody_gain_percent']:+.0f} % vs decoupled"
                 for model in ("perfect", "prior", "identified") if model in row]
        if "wholebody_identified_vs_perfect_percent" in row:
            parts.append(f"whole-body identified vs perfect {row['wholebody_identified_vs_perfect_percent']:+.1f} %")
        lines.append(f"* {man}: " + "; ".join(parts))
    return [*lines, ""]


def write_report(report: Report, traces: dict[str, Trace], out: Path) -> Path:
    """report.md, report.json, the cells as CSV and the figures into ``out``; returns report.md's path."""
    from experiments.figures import trace_figure
    from experiments.reproduce_figures import itae_bars

    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report_json(report), indent=1))
    with (out / "tables_3_5_3_6.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["protocol", "axis", "controller", "noise", "reference", "kp", "kd", "itae", "thesis_itae", "ratio",
                    "settling_time", "tracking_settling_time", "thesis_settling", "peak_applied_torque",
                    "peak_commanded_torque", "torque_limit", "run_status", "status", "hypothesis", "explained_ratio"])
        for c in (*report.thesis, *report.fair):
            w.writerow([c.protocol, c.axis, c.controller, c.noise, c.reference, c.kp, c.kd, c.itae, c.thesis_itae,
                        c.ratio, c.settling, c.tracking_settling, c.thesis_settling, c.peak_torque, c.peak_commanded,
                        c.torque_limit, c.run_status, c.status, c.hypothesis, c.explained_ratio])
    itae_bars(report, out / "itae_pd_vs_ctp.png")
    for kind, tr in traces.items():
        trace_figure(tr, out / f"coupled_{kind}.png", title=f"coupled manoeuvre, {kind}")
    path = out / "report.md"
    path.write_text(report_markdown(report))
    return path


__all__ = ["report_json", "report_markdown", "write_report"]

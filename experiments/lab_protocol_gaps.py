"""The tested cause of every gap to the thesis's chapter-4 tables: each cell's ratio (ours / thesis), the
declared readings (:data:`HYPOTHESES`) applied to their whole class, and the summary (chapter4.md/.json).
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from experiments import thesis_values
from experiments.lab_protocol import CONTROLLER_LABELS, THESIS_TABLE_4_1, THESIS_TABLE_4_2, LabReport, measured_rates, run_emulated
from experiments.lab_protocol_report import rates_text
from robot.model.axes import ARM_AXES, BASE_AXES
from sim.plants.robot_loop import LoopConfig

GAP = 3.0
"""a cell whose ITAE ratio (ours / thesis) lies outside [1/GAP, GAP] needs a tested cause"""

THESIS_RUN_LENGTH = 20.6
"""s: the thesis's longest mean settling time (17.6 s, waist CTP) plus 3 s, for the run-length hypothesis"""


@dataclass(frozen=True)
class Hypothesis:
    """A candidate cause of a gap to the thesis, tested by running the protocol with it applied.

    ``run``: :func:`run_emulated` overrides (a new set of runs); None: recomputed from the default
    runs' traces (``time_origin`` s: ITAE with t counted from there; NaN: from each cell's settling
    time minus the thesis's)."""

    name: str
    description: str
    run: dict[str, Any] | None = None
    time_origin: float | None = None
    cells: str = "all"
    """The class of cells where the reading is meaningful: ``all``, ``arm`` or ``base`` (every cell of it,
    both controllers); the reading is judged on that whole class (:mod:`experiments.gap_hypotheses`)."""

    def applies(self, axis: str) -> bool:
        """True when ``axis``'s cells belong to this reading's class."""
        return self.cells == "all" or (axis in ARM_AXES) == (self.cells == "arm")


HYPOTHESES: tuple[Hypothesis, ...] = (
    Hypothesis("servo profile off", "the robots' own profiles raised to the ROS driver's limits (Katana 180 counts/10 ms, "
               "2 counts/(10 ms)^2; Pioneer 1 m/s^2, 300 deg/s^2), so the controllers, not the servos, shape the motion",
               run={"config": LoopConfig()}),
    Hypothesis("arm reference min-jerk", "the arm on a planned min-jerk move over the base's turn and drive instead of "
               "the set-point (step for PD, exponential for CTP)", run={"arm_reference": "min_jerk"}, cells="arm"),
    Hypothesis("base reference set-point", "the base on the camera's goal at once (step for PD, exponential for CTP) "
               "instead of the turn-drive-turn waypoints", run={"base_reference": "step"}, cells="base"),
    Hypothesis("run length", f"each run {THESIS_RUN_LENGTH} s long (the thesis's longest settling time + 3 s)",
               run={"duration": THESIS_RUN_LENGTH}),
    Hypothesis("gains units", "the thesis's gains as printed (PD tuned in simulation, N*m/rad and N*m*s/rad; CTP "
               "tables 3.1/3.2) taken as the loop's gains (PD: 1/s and -; CTP: 1/s^2 and 1/s)",
               run={"gains": {"pd": thesis_values.GAINS["pd"], "ctp": thesis_values.GAINS["ctp"]}}),
    Hypothesis("wheel slip", "the base as the skid-steer it is (base_model slip: the wheels slide sideways under "
               "Coulomb friction, mu and slip speed from the parameter file), its servo turning against the four "
               "wheels' friction moment; the odometry the controllers read still integrates the wheel speeds, so "
               "the sliding shows in the lag of the turn, not in a heading the odometry misses",
               run={"base_model": "slip"}, cells="base"),
    Hypothesis("time origin at the motion start", "ITAE with t counted from the references' start (0.5 s), "
               "not from the run's start", time_origin=0.5),
    Hypothesis("time origin from the thesis's settling time", "t counted from (thesis's settling time - ours) before "
               "the run's start, the offset that makes the settling times agree: does the same offset close the ITAE?",
               time_origin=math.nan),
)


def _thesis(axis: str, controller: str) -> tuple[float, float]:
    """(ITAE, settling s) of one cell of tables 4.1/4.2."""
    row = {**THESIS_TABLE_4_1, **THESIS_TABLE_4_2}[axis]
    return (row[0], row[2]) if controller != "pd" else (row[1], row[3])


def _ratio(ours: float | None, thesis: float) -> float | None:
    return None if ours is None or thesis == 0.0 else ours / thesis


def itae_from(t: np.ndarray, error: np.ndarray, origin: float) -> float:
    """ITAE of one axis (``error`` (N,) over run times ``t`` (N,), s) with t counted from ``origin``
    (s; negative: before the run's start); samples before the origin dropped."""
    from sim.metrics import itae_increment

    keep = t >= max(origin, 0.0)
    return float(itae_increment(t[keep] - origin, error[keep][:, None])[0])


def _shifted_itae(report: LabReport, controller: str, axis: str, origin: float) -> float | None:
    """Mean :func:`itae_from` over the finished runs that kept their trace (None if none did)."""
    values = [itae_from(r.trace.t, r.trace.error[:, r.trace.axis(axis)], origin) for r in report.runs
              if r.controller == controller and r.status == "finished" and r.trace is not None]
    return statistics.fmean(values) if values else None


def run_hypotheses(*, repeats: int = 1, controllers: Sequence[str] = ("ctp_decoupled", "pd"),
                   hypotheses: Sequence[Hypothesis] = HYPOTHESES, log: Callable[[str], None] = print,
                   **emulated: Any) -> dict[str, LabReport]:
    """The protocol on the emulators once per hypothesis that needs runs (``emulated``: :func:`run_emulated` options)."""
    out: dict[str, LabReport] = {}
    for h in hypotheses:
        if h.run is None:
            continue
        log(f"hypothesis {h.name!r}: {h.description}")
        out[h.name] = run_emulated(**{"repeats": repeats, "controllers": controllers, "log": log, **emulated, **h.run})
    return out


def _reading_value(report: LabReport, variants: dict[str, LabReport], h: Hypothesis, ctrl: str, axis: str,
                   settling: float | None, thesis_settling: float) -> tuple[bool, float | None]:
    """(tested, mean ITAE) of one cell with reading ``h`` applied; not tested when its runs are missing."""
    if h.time_origin is not None:
        origin = h.time_origin
        if math.isnan(origin):  # from the settling times: ours + offset = the thesis's
            if settling is None:  # no settling time of ours: the reading does not apply to the cell
                return False, None
            origin = settling - thesis_settling
        value = _shifted_itae(report, ctrl, axis, origin)
        return value is not None, value
    if h.name in variants:
        return True, variants[h.name].average(ctrl, axis)["itae"]
    return False, None


def chapter4_summary(report: LabReport, variants: dict[str, LabReport] | None = None,
                     hypotheses: Sequence[Hypothesis] = HYPOTHESES) -> dict[str, Any]:
    """Tables 4.1/4.2 beside the thesis's, a ratio in every cell, every reading applied to every cell of its
    class and judged on that class (:func:`experiments.gap_hypotheses.judge`), and each cell's status.

    ``variants``: the reports of :func:`run_hypotheses` by hypothesis name (missing: not run, not judged)."""
    from experiments import gap_hypotheses as gh

    variants = variants or {}
    cells: list[dict[str, Any]] = []
    tables: dict[str, dict[str, Any]] = {"4.1": {}, "4.2": {}}
    for axis in (*ARM_AXES, *BASE_AXES):
        table = "4.1" if axis in ARM_AXES else "4.2"
        row: dict[str, Any] = {}
        for ctrl in ("ctp_decoupled", "pd"):
            if ctrl not in report.controllers:
                continue
            avg = report.average(ctrl, axis)
            thesis_itae, thesis_settling = _thesis(axis, ctrl)
            ratio = _ratio(avg["itae"], thesis_itae)
            cell: dict[str, Any] = {
                "id": f"chapter4/{axis}/{ctrl}", "axis": axis, "controller": ctrl, "itae": avg["itae"],
                "thesis_itae": thesis_itae, "ratio": ratio,
                "settling_s": avg["settling_time"], "thesis_settling_s": thesis_settling,
                "settling_ratio": _ratio(avg["settling_time"], thesis_settling),
                "runs": avg["runs"], "settled": avg["settled"], "hypotheses": [], "explained_ratio": None}
            row[ctrl] = cell
            cells.append(cell)
        if "ctp_decoupled" in row and "pd" in row:
            a, b = row["pd"]["itae"], row["ctp_decoupled"]["itae"]
            row["pd_over_ctp"] = None if a is None or not b else a / b
            row["thesis_pd_over_ctp"] = row["pd"]["thesis_itae"] / row["ctp_decoupled"]["thesis_itae"]
        tables[table][axis] = row
    judged = []
    for h in hypotheses:
        members = [c for c in cells if h.applies(c["axis"])]
        after: dict[str, float | None] = {}
        for c in members:
            tested, value = _reading_value(report, variants, h, c["controller"], c["axis"], c["settling_s"],
                                           c["thesis_settling_s"])
            if tested:
                after[c["id"]] = _ratio(value, c["thesis_itae"])
        if not after:
            continue  # not run: not judged
        reading = gh.Reading(h.name, h.description, f"chapter 4, {h.cells} cells", lambda _k: True,
                             "trace" if h.time_origin is not None else "run")
        judged.append(gh.judge(reading, {c["id"]: c["ratio"] for c in members}, after))
    for c in cells:
        c["hypotheses"] = [{"name": j["name"], "ratio": j["ratios"][c["id"]], "class_passed": j["passed"]}
                           for j in judged if c["id"] in j["ratios"]]
        c["status"], name, c["explained_ratio"] = gh.cell_status(c["id"], c["ratio"], judged)
        if name is not None:
            c["hypothesis"] = name
        c["explanation"] = _status_words(c)
    return {"tables": tables, "cells": cells, "gap_factor": GAP, "criterion": gh.CRITERION,
            "hypotheses": [{k: v for k, v in j.items() if k != "ratios"} for j in judged],
            "status_counts": gh.status_counts([c["status"] for c in cells]),
            "loop": {"arm_servo": report.loop.get("arm_servo"), "measured_rates": measured_rates(report)}}


def _status_words(cell: dict[str, Any]) -> str:
    r = cell["ratio"]
    shown = "no finished run" if r is None else f"ratio {r:.3g}"
    if cell["status"] == "reproduced":
        return f"within {GAP:g}x of the thesis ({shown})"
    if cell["status"] == "explained":
        return f"explained by '{cell['hypothesis']}' (passed its class): {shown} -> {cell['explained_ratio']:.3g}"
    return f"not reproduced ({shown}): no reading that passed its class brings it within {GAP:g}x"


def lab_protocol_results(*, repeats: int = 7, hypothesis_repeats: int = 1, log: Callable[[str], None] = print,
                         hypotheses: Sequence[Hypothesis] = HYPOTHESES, **emulated: Any) -> dict[str, Any]:
    """The protocol on the emulators (simulated clock), the readings (``hypotheses``), and
    :func:`chapter4_summary` (JSON-able; ``report`` holds the default runs' :meth:`LabReport.as_dict`)."""
    report = run_emulated(repeats=repeats, log=log, **emulated)
    variants = run_hypotheses(repeats=hypothesis_repeats, log=log, hypotheses=hypotheses, **emulated)
    return {**chapter4_summary(report, variants, hypotheses), "report": report.as_dict()}


def _g(x: float | None, digits: int = 3) -> str:
    return "N.E." if x is None else f"{x:.{digits}g}"


def summary_markdown(summary: dict[str, Any]) -> str:
    """Tables 4.1/4.2 (ours, thesis, ratio per cell; PD/CTP per axis) and the causes of the gaps."""
    lines: list[str] = []
    heads = {"4.1": "Table 4.1: arm (ITAE rad·s, settling time s)", "4.2": "Table 4.2: base (ITAE m·s / rad·s, settling time s)"}
    for table, rows in summary["tables"].items():
        lines += [f"## {heads[table]}, ours / thesis = ratio", "",
                  "| axis | ITAE CTP | ITAE PD | PD/CTP | t CTP | t PD |", "|---|---|---|---|---|---|"]
        for axis, row in rows.items():
            c, p = row.get("ctp_decoupled"), row.get("pd")

            def itae(x: dict[str, Any] | None) -> str:
                return "-" if x is None else f"{_g(x['itae'])} / {x['thesis_itae']:.3g} = {_g(x['ratio'], 2)}"

            def settle(x: dict[str, Any] | None) -> str:
                return "-" if x is None else f"{_g(x['settling_s'])} / {x['thesis_settling_s']:.3g} = {_g(x['settling_ratio'], 2)}"

            ratio = f"{_g(row.get('pd_over_ctp'))} / {_g(row.get('thesis_pd_over_ctp'))}"
            lines.append(f"| {axis} | {itae(c)} | {itae(p)} | {ratio} | {settle(c)} | {settle(p)} |")
        lines.append("")
    from experiments.gap_hypotheses import readings_table

    lines += ["## Readings, each judged on its whole class", "", *readings_table(summary["hypotheses"]), ""]
    lines += ["## Status of every cell", ""]
    for cell in summary["cells"]:
        tried = ", ".join(f"{h['name']} {_g(h['ratio'], 2)}" for h in cell["hypotheses"])
        lines.append(f"- {cell['axis']} {CONTROLLER_LABELS.get(cell['controller'], cell['controller'])}: "
                     f"**{cell['status']}**, {cell['explanation']}" + (f" (readings: {tried})" if tried else ""))
    lines += ["", "Readings: " + "; ".join(f"**{h['name']}** ({h['class']}): {h['description']}"
                                          for h in summary["hypotheses"]), ""]
    loop = summary.get("loop") or {}
    if loop.get("measured_rates"):
        lines += [f"Rates measured on the run's clock: {rates_text(loop['measured_rates'])}"
                  + (f"; emulated Katana servo: {loop['arm_servo']}" if loop.get("arm_servo") else "") + ".", ""]
    return "\n".join(lines)


def write_summary(summary: dict[str, Any], out: str | Path) -> Path:
    """chapter4.json (the summary) and chapter4.md (:func:`summary_markdown`) in ``out``; returns the .md path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "chapter4.json").write_text(json.dumps(summary, indent=2))
    md = out / "chapter4.md"
    md.write_text(summary_markdown(summary))
    return md

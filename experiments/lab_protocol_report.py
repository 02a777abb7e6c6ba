"""The chapter-4 protocol's report: tables 4.1 and 4.2 beside the thesis's, the loop rates the runs achieved
(measured on their clock) and the figures of the averaged running ITAE; :func:`write_report` writes them.
"""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path
from typing import Any

import numpy as np

from experiments.lab_protocol import CONTROLLER_LABELS, THESIS_TABLE_4_1, THESIS_TABLE_4_2, LabReport, measured_rates
from robot.model.axes import ARM_AXES, BASE_AXES


def rates_text(rates: dict[str, Any]) -> str:
    parts = []
    names = {"host_loop": "control loop (sample timestamps)", "katana_targets": "Katana targets received (motor 1's C)",
             "katana_firmware": "Katana firmware ticks"}
    for key, name in names.items():
        x = rates.get(key)
        if x:
            parts.append(f"{name} {x['rate_hz']:.2f} Hz (periods {1e3 * x['period_min_s']:.1f}-"
                         f"{1e3 * x['period_max_s']:.1f} ms)")
    return "; ".join(parts)


def _fmt(x: float | None, digits: int = 3) -> str:
    return "N.E." if x is None else f"{x:.{digits}f}"


def tables_markdown(report: LabReport) -> str:
    """Tables 4.1 and 4.2, ours beside the thesis's."""
    ctp, pd = "ctp_decoupled", "pd"
    n = max((report.average(c, "waist")["runs"] for c in report.controllers), default=0)
    lines = [f"# Chapter-4 protocol: {n} run(s) per controller", ""]
    lines += ["## Table 4.1: arm (ITAE rad·s, settling time s)", "",
              "| joint | ITAE CTP | ITAE PD | thesis ITAE CTP | thesis ITAE PD | t CTP | t PD | thesis t CTP | thesis t PD |",
              "|---|---|---|---|---|---|---|---|---|"]
    for axis, name in zip(ARM_AXES, ("waist", "shoulder", "elbow"), strict=True):
        a, b, th = report.average(ctp, axis), report.average(pd, axis), THESIS_TABLE_4_1[axis]
        lines.append(f"| {name} | {_fmt(a['itae'])} | {_fmt(b['itae'])} | {th[0]:.2f} | {th[1]:.2f} | "
                     f"{_fmt(a['settling_time'], 2)} | {_fmt(b['settling_time'], 2)} | {th[2]:.2f} | {th[3]:.2f} |")
    lines += ["", "## Table 4.2: base (ITAE m·s / rad·s, settling time s)", "",
              "| axis | ITAE CTP | ITAE PD | thesis ITAE CTP | thesis ITAE PD | t CTP | t PD | thesis t CTP | thesis t PD |",
              "|---|---|---|---|---|---|---|---|---|"]
    for axis, name in zip(BASE_AXES, ("linear", "angular"), strict=True):
        a, b, th = report.average(ctp, axis), report.average(pd, axis), THESIS_TABLE_4_2[axis]
        lines.append(f"| {name} | {_fmt(a['itae'])} | {_fmt(b['itae'])} | {th[0]:.2f} | {th[1]:.2f} | "
                     f"{_fmt(a['settling_time'], 2)} | {_fmt(b['settling_time'], 2)} | {th[2]:.2f} | {th[3]:.2f} |")
    extra = [c for c in report.controllers if c not in (ctp, pd)]
    for c in extra:
        lines += ["", f"## {CONTROLLER_LABELS.get(c, c)} (no thesis value: future work 5.1)", "",
                  "| axis | ITAE | settling time |", "|---|---|---|"]
        for axis in (*ARM_AXES, *BASE_AXES):
            a = report.average(c, axis)
            lines.append(f"| {axis} | {_fmt(a['itae'])} | {_fmt(a['settling_time'], 2)} |")
    lost = [r for r in report.runs if r.status != "finished"]
    rate_text = rates_text(measured_rates(report)) or "n/a (no run produced samples)"
    servo = report.loop.get("arm_servo")
    lines += ["", f"Settling: 2 % band of each axis's reference change (final-value settling), averaged over the runs "
              f"that settled. Rates measured on the run's clock (configured {report.loop.get('target_rate_hz', 25.0):g} Hz): "
              f"{rate_text}." + (f" Emulated Katana servo: {servo}." if servo else "")]
    seen = [r for r in report.runs if r.goal and r.goal.get("camera_final_xy") and r.goal.get("final_xy")]
    if seen:
        gap = statistics.fmean(math.dist(r.goal["camera_final_xy"], r.goal["final_xy"]) for r in seen if r.goal)
        turn = statistics.fmean(abs(r.goal["camera_final_heading_deg"] - r.goal["final_heading_deg"])
                                for r in seen if r.goal)
        lines.append(f"Odometry against the camera's true pose at the end of a run: {gap:.3f} m and {turn:.2f} deg apart "
                     f"(mean of {len(seen)} runs).")
    if lost:
        lines.append(f"Runs not finished: {', '.join(f'{r.controller} #{r.repeat + 1} ({r.status})' for r in lost)}.")
    return "\n".join(lines) + "\n"


def write_report(report: LabReport, out: str | Path) -> Path:
    """lab_protocol.md, lab_protocol.json, itae_<axis>.png, run1_<controller>.png; returns the .md path."""
    from experiments.figures import trace_figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "lab_protocol.json").write_text(json.dumps(report.as_dict(), indent=2))
    md = out / "lab_protocol.md"
    md.write_text(tables_markdown(report))
    _itae_figure(report, out / "itae_average.png")
    for c in report.controllers:
        first = next((r for r in report.runs if r.controller == c and r.trace is not None), None)
        if first is not None and first.trace is not None:
            trace_figure(first.trace, out / f"run1_{c}.png", title=f"first run, {CONTROLLER_LABELS.get(c, c)}")
    return md


def _itae_figure(report: LabReport, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = (*ARM_AXES, *BASE_AXES)
    fig, axs = plt.subplots(1, len(axes), figsize=(3.2 * len(axes), 3.2))
    for k, axis in enumerate(axes):
        for c in report.controllers:
            traces = [r.trace for r in report.runs if r.controller == c and r.trace is not None and r.status == "finished"]
            if not traces:
                continue
            t = traces[0].t
            curves = [np.interp(t, tr.t, tr.running_itae()[:, tr.axis(axis)]) for tr in traces]
            axs[k].plot(t, np.mean(curves, axis=0), label=CONTROLLER_LABELS.get(c, c))
        axs[k].set_title(axis)
        axs[k].set_xlabel("t [s]")
        axs[k].grid(alpha=0.3)
    axs[0].set_ylabel("mean running ITAE")
    if axs[0].get_lines():
        axs[0].legend(fontsize=8)
    else:  # no run finished: say so on the figure instead of an empty legend
        axs[0].text(0.5, 0.5, "no finished run", transform=axs[0].transAxes, ha="center", va="center")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

"""Chapter 4's arm cells with the Katana's own controller emulated, and their sensitivity to its estimates.

The thesis's robots gave PD and CTP nearly the same arm ITAE (table 4.1: CTP 0.6-1.8 % better on every
joint). The emulated protocol (:func:`experiments.lab_protocol.run_emulated`) is run with the Katana's servo
as a stiff PD on its move profile (``profile``) and as its own position controller (``firmware``,
:mod:`robot.hardware.firmware`), then with each estimated firmware constant at 0.5x and 2x.

Declared before the runs (:data:`PD_MATCH`, :data:`GAP`): the robots' PD ~ CTP is reproduced by a
variant when every arm joint's PD/CTP ITAE ratio lies in [1.00, 1.05] (CTP better by at most 5 %); a cell
(one joint, one controller) is ``reproduced`` when its ITAE is within 3x of the thesis's, else
``not_reproduced``.

Run: ``python -m experiments.firmware_study --out out/firmware`` (about 90 s of CPU).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from experiments.lab_protocol import THESIS_TABLE_4_1, LabReport, measured_rates, run_emulated
from robot.model.axes import ARM_AXES

PD_MATCH = (1.0, 1.05)
"""PD/CTP ITAE on every arm joint within this range: the robots' 'CTP 1-2 % better' reproduced"""
GAP = 3.0
"""a cell within this factor of the thesis's ITAE is reproduced"""
SENSITIVITY = ("tick", "position_scale", "speed_scale", "supply_voltage", "terminal_resistance")
"""the firmware's estimated constants (robot/params/katana_firmware.yaml), each run at 0.5x and 2x"""
FACTORS = (0.5, 2.0)


def arm_cells(report: LabReport) -> dict[str, Any]:
    """Per arm joint: CTP's and PD's mean ITAE (rad s), PD/CTP, the thesis's, each cell's ratio to the
    thesis and status; and whether PD ~ CTP holds on every joint (:data:`PD_MATCH`)."""
    rows: dict[str, Any] = {}
    for axis in ARM_AXES:
        ctp, pd = report.average("ctp_decoupled", axis)["itae"], report.average("pd", axis)["itae"]
        th_ctp, th_pd = THESIS_TABLE_4_1[axis][0], THESIS_TABLE_4_1[axis][1]
        row: dict[str, Any] = {"ctp": ctp, "pd": pd, "pd_over_ctp": None if not ctp or pd is None else pd / ctp,
                               "thesis_ctp": th_ctp, "thesis_pd": th_pd, "thesis_pd_over_ctp": th_pd / th_ctp}
        for name, ours, thesis in (("ctp", ctp, th_ctp), ("pd", pd, th_pd)):
            ratio = None if ours is None else ours / thesis
            row[f"{name}_ratio"] = ratio
            row[f"{name}_status"] = ("reproduced" if ratio is not None and 1.0 / GAP <= ratio <= GAP
                                     else "not_reproduced")
        rows[axis] = row
    ratios = [r["pd_over_ctp"] for r in rows.values()]
    match = all(x is not None and PD_MATCH[0] <= x <= PD_MATCH[1] for x in ratios)
    return {"joints": rows, "pd_matches_ctp": match}


def firmware_study(repeats: int = 7, sensitivity_repeats: int = 1, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Both servos over ``repeats`` runs per controller, the sensitivity runs, the verdict (JSON-able)."""
    quiet: Callable[[str], None] = lambda _m: None  # noqa: E731
    out: dict[str, Any] = {"criterion": {"pd_match": list(PD_MATCH), "gap": GAP}, "servos": {}, "sensitivity": []}
    for servo in ("profile", "firmware"):
        log(f"servo {servo}: {repeats} run(s) per controller")
        report = run_emulated(repeats=repeats, arm_servo=servo, log=quiet)
        out["servos"][servo] = {**arm_cells(report), "measured_rates": measured_rates(report)}
    for name in SENSITIVITY:
        for factor in FACTORS:
            log(f"firmware with {name} x {factor:g}")
            report = run_emulated(repeats=sensitivity_repeats, arm_servo="firmware", firmware={name: factor}, log=quiet)
            out["sensitivity"].append({"parameter": name, "factor": factor, **arm_cells(report)})
    any_match = [s for s in out["sensitivity"] if s["pd_matches_ctp"]]
    fw = out["servos"]["firmware"]
    out["verdict"] = ("reproduced" if fw["pd_matches_ctp"] else "not_reproduced")
    out["variants_matching"] = [f"{s['parameter']} x {s['factor']:g}" for s in any_match]
    return out


def _g(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}g}"


def study_markdown(study: dict[str, Any]) -> str:
    """The cells of each servo and of each sensitivity run, PD/CTP beside the thesis's."""
    lo, hi = study["criterion"]["pd_match"]
    lines = ["# Chapter 4's arm cells under the Katana's own controller", "",
             f"Declared before the runs: PD ~ CTP (as on the robots) when PD/CTP lies in [{lo:g}, {hi:g}] on every "
             f"arm joint; a cell is reproduced within {study['criterion']['gap']:g}x of the thesis's ITAE.", ""]
    for servo, res in study["servos"].items():
        lines += [f"## Servo: {servo} (PD ~ CTP: {'yes' if res['pd_matches_ctp'] else 'no'})", "",
                  "| joint | ITAE CTP / thesis = ratio (status) | ITAE PD / thesis = ratio (status) | PD/CTP | thesis PD/CTP |",
                  "|---|---|---|---|---|"]
        for axis, r in res["joints"].items():
            lines.append(f"| {axis} | {_g(r['ctp'])} / {r['thesis_ctp']:.3g} = {_g(r['ctp_ratio'], 2)} ({r['ctp_status']}) | "
                         f"{_g(r['pd'])} / {r['thesis_pd']:.3g} = {_g(r['pd_ratio'], 2)} ({r['pd_status']}) | "
                         f"{_g(r['pd_over_ctp'])} | {r['thesis_pd_over_ctp']:.3f} |")
        rates = res.get("measured_rates", {})
        if rates.get("host_loop"):
            x = rates["host_loop"]
            lines.append(f"\nControl loop measured from the samples' timestamps: {x['rate_hz']:.2f} Hz "
                         f"(periods {1e3 * x['period_min_s']:.1f}-{1e3 * x['period_max_s']:.1f} ms).")
        for key, name in (("katana_targets", "Katana targets received"), ("katana_firmware", "firmware ticks")):
            if rates.get(key):
                x = rates[key]
                lines.append(f"{name}: {x['rate_hz']:.2f} Hz (periods {1e3 * x['period_min_s']:.1f}-"
                             f"{1e3 * x['period_max_s']:.1f} ms).")
        lines.append("")
    lines += ["## Sensitivity of the firmware cells to its estimated constants (PD/CTP per joint; ITAE CTP, PD)", "",
              "| constant | factor | waist | shoulder | elbow | PD ~ CTP |", "|---|---|---|---|---|---|"]
    for s in study["sensitivity"]:
        cells = " | ".join(f"{_g(r['pd_over_ctp'])} ({_g(r['ctp'])}, {_g(r['pd'])})" for r in s["joints"].values())
        lines.append(f"| {s['parameter']} | {s['factor']:g} | {cells} | {'yes' if s['pd_matches_ctp'] else 'no'} |")
    lines += ["", f"Verdict: PD ~ CTP under the firmware servo: **{study['verdict']}**"
              + (f"; variants where it holds: {', '.join(study['variants_matching'])}" if study["variants_matching"]
                 else "; no sensitivity variant reproduces it either") + ".", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/firmware", help="output folder (default: out/firmware)")
    parser.add_argument("--repeats", type=int, default=7, help="runs per controller for each servo (default 7)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    study = firmware_study(repeats=args.repeats)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "firmware_study.json").write_text(json.dumps(study, indent=2))
    md = study_markdown(study)
    (out / "firmware_study.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

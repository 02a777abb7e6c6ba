"""Outputs of an identification: params overlay YAML, JSON, a markdown report and residual plots."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import yaml

from experiments.identification.identify import IdentificationResult
from experiments.identification.logs import ARM_AXES


def _fmt(x: float | None, spec: str = ".5g") -> str:
    return "not identifiable" if x is None else format(x, spec)


def report_markdown(res: IdentificationResult) -> str:
    """Table of every parameter: identified value, standard error, truth and error where known."""
    lines = ["# Identification report", "", "Logs: " + ", ".join(f"`{p}`" for p in res.logs), ""]
    lines += ["| parameter | identified | std. error | truth | error % | note |", "|---|---|---|---|---|---|"]
    for e in res.estimates():
        d = e.as_dict()
        rel = "" if d["relative_error"] is None else f"{100 * d['relative_error']:+.3f}"
        truth = "" if e.truth is None else f"{e.truth:.5g}"
        se = "" if e.std_error is None else f"{e.std_error:.2g}"
        lines.append(f"| {e.name} | {_fmt(e.value)} | {se} | {truth} | {rel} | {e.note} |")
    if res.arm is not None:
        a = res.arm
        lines += ["", f"Arm: {a.rows} regressor rows, cut-off {a.cutoff_hz:g} Hz (zero-phase Butterworth), "
                      f"condition number (weighted, normalised columns) {a.condition_physical:.4g}; "
                      "residual RMS " + ", ".join(f"{j} {r:.3g} N*m" for j, r in zip(ARM_AXES, a.residual_rms, strict=True)),
                  "", "Base parameters of the standard set (no geometric prior), condition number "
                      f"{a.condition_base:.4g}:", "", "| combination | identified | std. error | truth |", "|---|---|---|---|"]
        for e in a.base:
            truth = "" if e.truth is None else f"{e.truth:.5g}"
            se = "" if e.std_error is None else f"{e.std_error:.2g}"
            lines.append(f"| {e.name} | {_fmt(e.value)} | {se} | {truth} |")
        lines += [f"* {n}" for n in a.notes]
    if res.base is not None:
        lines += ["", "Base: condition numbers " + ", ".join(
            f"{d} {_fmt(c, '.4g')}" for d, c in res.base.condition.items())]
        lines += [f"* {n}" for n in res.base.notes]
    lines += [f"* {n}" for n in res.notes]
    checks = res.diagnostics()
    if checks:
        verdict = "all passed" if res.diagnostics_passed else "SOME FAILED: do not use the overlay as a model"
        lines += ["", f"Diagnostics ({verdict}):", ""]
        lines += [f"* {'pass' if c.passed else 'FAIL'}: {c.name}: {c.detail}" for c in checks]
    lines += ["", "Overlay (`params.yaml`): use as a scenario's `params` or as `controller.model_params`.", ""]
    return "\n".join(lines)


def residual_figure(res: IdentificationResult, path: Path) -> Path | None:
    """Measured vs predicted torques/forces and residuals (PNG)."""
    panels = []
    if res.arm is not None:
        for j, axis in enumerate(ARM_AXES):
            panels.append((axis, res.arm.samples.tau[:, j], res.arm.predicted[:, j], "N*m"))
    if res.base is not None:
        for d, (y, yhat) in res.base.series.items():
            panels.append((f"base {d}", y, yhat, "N" if d == "linear" else "N*m"))
    if not panels:
        return None
    fig, axs = plt.subplots(len(panels), 2, figsize=(12, 2.2 * len(panels) + 0.6), squeeze=False)
    for i, (name, y, yhat, unit) in enumerate(panels):
        k = np.arange(y.size)
        axs[i, 0].plot(k, y, lw=0.8, label="measured (filtered)")
        axs[i, 0].plot(k, yhat, lw=0.8, ls="--", label="identified model")
        axs[i, 0].set_ylabel(f"{name} [{unit}]")
        axs[i, 1].plot(k, y - yhat, lw=0.6, color="tab:red")
        axs[i, 1].set_ylabel("residual")
        for a in axs[i]:
            a.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=8)
    axs[0, 0].set_title("torque: measured vs identified")
    axs[0, 1].set_title("residual")
    for a in axs[-1]:
        a.set_xlabel("regressor sample")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_outputs(res: IdentificationResult, out: str | Path) -> list[Path]:
    """params.yaml (overlay), identification.json, report.md, residuals.png into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "params.yaml", out / "identification.json", out / "report.md"]
    written[0].write_text("# Identified parameters (dotted keys into robot/params/mobile_manipulator.yaml)\n"
                          + yaml.safe_dump(res.overlay(), sort_keys=True))
    written[1].write_text(json.dumps(res.as_dict(), indent=2))
    written[2].write_text(report_markdown(res))
    fig = residual_figure(res, out / "residuals.png")
    if fig is not None:
        written.append(fig)
    return written

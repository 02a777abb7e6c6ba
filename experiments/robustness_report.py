"""Figures and report of the robustness study (:mod:`experiments.robustness`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

STYLES = {("ctp_decoupled", "prior"): ("tab:blue", "-"), ("ctp_wholebody", "prior"): ("tab:red", "-"),
          ("ctp_decoupled", "identified"): ("tab:blue", "--"), ("ctp_wholebody", "identified"): ("tab:red", "--")}


def _series(summary: list[dict[str, Any]], man: str, ctrl: str, model: str) -> list[dict[str, Any]]:
    return sorted((s for s in summary if (s["manoeuvre"], s["controller"], s["model"]) == (man, ctrl, model)),
                  key=lambda s: s["level"])


def write_figures(summary: list[dict[str, Any]], out: Path) -> list[Path]:
    """itae_distributions.png (median, 5-95 % per level) and diverged.png (fraction diverged per level)."""
    mans = sorted({s["manoeuvre"] for s in summary})
    fig, axs = plt.subplots(1, len(mans), figsize=(5.2 * len(mans), 4.2), squeeze=False)
    fig2, axs2 = plt.subplots(1, len(mans), figsize=(5.2 * len(mans), 3.4), squeeze=False)
    for ax, ax2, man in zip(axs[0], axs2[0], mans, strict=True):
        for (ctrl, model), (color, ls) in STYLES.items():
            ser = _series(summary, man, ctrl, model)
            if not ser:
                continue
            x = [s["level"] for s in ser]
            label = f"{ctrl.removeprefix('ctp_')} CTP, {model} model"
            ax.plot(x, [s["itae_median"] for s in ser], ls=ls, color=color, marker="o", label=label)
            ax.fill_between(x, [s["itae_p05"] for s in ser], [s["itae_p95"] for s in ser], color=color,
                            alpha=0.12 if ls == "-" else 0.06)
            ax2.plot(x, [100 * s["diverged_fraction"] for s in ser], ls=ls, color=color, marker="o", label=label)
        for ctrl, color in (("ctp_decoupled", "tab:blue"), ("ctp_wholebody", "tab:red")):
            perfect = _series(summary, man, ctrl, "perfect")
            if perfect:
                ax.errorbar([0.0], [perfect[0]["itae_median"]], yerr=[[perfect[0]["itae_median"] - perfect[0]["itae_p05"]],
                            [perfect[0]["itae_p95"] - perfect[0]["itae_median"]]], color=color, marker="s", capsize=3)
        pd = _series(summary, man, "pd", "none")
        if pd:
            ax.axhspan(pd[0]["itae_p05"], pd[0]["itae_p95"], color="tab:gray", alpha=0.15)
            ax.axhline(pd[0]["itae_median"], color="tab:gray", label="PD (no model)")
            ax2.axhline(100 * pd[0]["diverged_fraction"], color="tab:gray", label="PD (no model)")
        ax.set_yscale("log")
        ax.set_title(man)
        ax.set_xlabel("prior error, +- %")
        ax.set_ylabel("total ITAE (median, 5-95 %)")
        ax2.set_title(man)
        ax2.set_xlabel("prior error, +- %")
        ax2.set_ylabel("diverged runs, %")
        for a in (ax, ax2):
            a.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=7)
    axs2[0, 0].legend(fontsize=7)
    paths = [out / "itae_distributions.png", out / "diverged.png"]
    for f, p in ((fig, paths[0]), (fig2, paths[1])):
        f.tight_layout()
        f.savefig(p, dpi=90)
        plt.close(f)
    return paths


def write_report(meta: dict[str, Any], summary: list[dict[str, Any]], concl: dict[str, Any], out: Path) -> Path:
    """report.md: the table of medians and the conclusion at the 20 % level."""
    lines = ["# Robustness to model errors", "",
             f"{meta['runs']} runs in {meta['wall_s']:.1f} s; {meta['samples']} samples per level; levels "
             f"{', '.join(f'{x:g}' for x in meta['levels'])} %; perturbed: {', '.join(meta['perturbed'])}; actuator "
             f"limits {meta['torque_limits']} N*m; discrete 1 kHz, 3-count encoders.", "",
             "| manoeuvre | controller | model | prior error % | median ITAE | 5 % | 95 % | diverged |",
             "|---|---|---|---|---|---|---|---|"]
    for s in summary:
        lines.append(f"| {s['manoeuvre']} | {s['controller']} | {s['model']} | {s['level']:g} | {s['itae_median']:.4g} | "
                     f"{s['itae_p05']:.4g} | {s['itae_p95']:.4g} | {100 * s['diverged_fraction']:.1f} % |")
    lines += ["", f"## At {concl['level_percent']:g} % prior error", ""]
    for man, row in concl.items():
        if man == "level_percent":
            continue
        parts = [f"**{man}**:"]
        for model in ("perfect", "prior", "identified"):
            if model in row:
                r = row[model]
                parts.append(f"{model} model: whole-body {r['wholebody']:.4g} vs decoupled {r['decoupled']:.4g} "
                             f"({r['wholebody_gain_percent']:+.1f} % for whole-body);")
        if "wholebody_identified_vs_perfect_percent" in row:
            parts.append(f"whole-body with the identified model is {row['wholebody_identified_vs_perfect_percent']:+.1f} % "
                         "from its perfect-model median;")
        if row.get("pd") is not None:
            parts.append(f"PD {row['pd']:.4g}.")
        lines.append(" ".join(parts))
        lines.append("")
    lines += ["Figures: itae_distributions.png, diverged.png; every run: runs.csv."]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path

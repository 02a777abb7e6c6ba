"""Figures of the reproduction report."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

if TYPE_CHECKING:
    from experiments.reproduce import Report


def itae_bars(report: Report, path: Path) -> Path:
    """ITAE of PD and CTP per axis (log scale), without and with noise, thesis and fair (exponential) protocols."""
    axes = [c.axis for c in report.thesis if c.controller == "pd" and not c.noise]
    protocols = ["thesis"] + (["fair"] if report.fair else [])
    fig, panels = plt.subplots(len(protocols), 2, figsize=(12, 4.2 * len(protocols)), sharey="row", squeeze=False)
    x = np.arange(len(axes))
    for row, protocol in zip(panels, protocols, strict=True):
        for panel, noise in zip(row, (False, True), strict=True):
            pd = [report.cell(a, "pd", noise, protocol).itae for a in axes]
            ctp = [report.cell(a, "ctp", noise, protocol).itae for a in axes]
            panel.bar(x - 0.2, pd, 0.4, label="PD")
            panel.bar(x + 0.2, ctp, 0.4, label="CTP")
            panel.set_xticks(x, axes, rotation=20)
            panel.set_yscale("log")
            kind = "" if protocol == "thesis" else " (exponential)"
            panel.set_title(f"{protocol} protocol{kind}, {'with encoder noise' if noise else 'without noise'}")
            panel.grid(alpha=0.3, axis="y")
        row[0].set_ylabel("ITAE")
        row[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path

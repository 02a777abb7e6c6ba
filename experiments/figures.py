"""Figures of a Trace (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from robot.model.axes import AXIS_UNITS
from sim.trace import Trace


def trace_figure(trace: Trace, path: str | Path, title: str | None = None) -> Path:
    """Per axis: position vs reference, error, running ITAE. Writes a PNG."""
    n = len(trace.axes)
    fig, axs = plt.subplots(n, 3, figsize=(13, 2.3 * n + 0.8), squeeze=False, sharex=True)
    itae = trace.running_itae()
    err = trace.error
    for i, axis in enumerate(trace.axes):
        unit = AXIS_UNITS.get(axis, "")
        a0, a1, a2 = axs[i]
        a0.plot(trace.t, trace.position[:, i], label="position", lw=1.4)
        a0.plot(trace.t, trace.reference[:, i], "--", label="reference", lw=1.0)
        a0.set_ylabel(f"{axis} [{unit}]")
        a1.plot(trace.t, err[:, i], color="tab:red", lw=1.0)
        a1.set_ylabel(f"error [{unit}]")
        a2.plot(trace.t, itae[:, i], color="tab:green", lw=1.2)
        a2.set_ylabel(f"ITAE [{unit}·s]")
        for a in (a0, a1, a2):
            a.grid(alpha=0.3)
        if i == 0:
            a0.legend(loc="best", fontsize=8)
            a0.set_title("position vs reference")
            a1.set_title("error")
            a2.set_title("running ITAE")
    for a in axs[-1]:
        a.set_xlabel("t [s]")
    status = "" if trace.status == "finished" else f"  [{trace.status} at t = {trace.t_fail:.4g} s]"
    fig.suptitle((title or trace.scenario.name) + status)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def base_path_figure(trace: Trace, path: str | Path, title: str | None = None) -> Path:
    """Base path in the plane (x, y), when the model has a base."""
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(trace.base_xy[:, 0], trace.base_xy[:, 1], lw=1.4)
    ax.plot(trace.base_xy[0, 0], trace.base_xy[0, 1], "go", label="start")
    ax.plot(trace.base_xy[-1, 0], trace.base_xy[-1, 1], "rs", label="end")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.axis("equal")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title or f"{trace.scenario.name}: base path")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out

"""ITAE surfaces over (Kp, Kd) as heat-maps (log colour scale, best point marked), like thesis figs. 3.1-3.13."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm


def itae_heatmap(kp: np.ndarray, kd: np.ndarray, itae: np.ndarray, path: str | Path,
                 best: tuple[float, float, float] | None = None, title: str = "ITAE", units: str = "rad*s") -> Path:
    """Write a PNG of ``itae`` (shape (len(kd), len(kp)), row = kd) on a log scale.

    Diverged or non-positive cells (inf, NaN, 0) are drawn grey. ``best`` =
    (kp, kd, itae) is marked with a star and written in the legend.
    """
    path = Path(path)
    z = np.asarray(itae, dtype=float)
    valid = np.isfinite(z) & (z > 0.0)
    masked = np.ma.masked_where(~valid, z)
    fig, ax = plt.subplots(figsize=(7.0, 5.4), dpi=110)
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.75")
    if valid.any():
        lo, hi = float(z[valid].min()), float(z[valid].max())
        norm = LogNorm(vmin=lo, vmax=hi if hi > lo else lo * 10.0)
        mesh = ax.pcolormesh(kp, kd, masked, cmap=cmap, norm=norm, shading="nearest")
        fig.colorbar(mesh, ax=ax, label=f"ITAE [{units}] (log scale)")
    else:
        ax.pcolormesh(kp, kd, masked, cmap=cmap, shading="nearest")
    if best is not None:
        bkp, bkd, bitae = best
        ax.plot([bkp], [bkd], marker="*", ms=16, mfc="red", mec="white", ls="none",
                label=f"best: Kp = {bkp:.6g}, Kd = {bkd:.6g}, ITAE = {bitae:.4g}")
        ax.legend(loc="upper right", fontsize=8, framealpha=0.85)
    if (~valid).any():
        ax.text(0.01, 0.01, f"grey: diverged ({int((~valid).sum())} points)", transform=ax.transAxes, fontsize=8)
    ax.set_xlabel("Kp")
    ax.set_ylabel("Kd")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path

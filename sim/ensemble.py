"""Many independent runs at once: threads over scenarios (the discrete kernel releases the GIL).

Each run is built in Python (about a millisecond: models, trees, arrays) and
then simulated by the compiled loop without the interpreter lock, so
``threads`` runs proceed in parallel on as many cores. Only what a
Monte-Carlo study needs comes back: status and per-axis ITAE.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from sim.scenario import Scenario
from sim.simulation import Simulation


@dataclass(frozen=True)
class RunSummary:
    """Outcome of one run: status, ``t_fail`` (s) and per-axis ITAE (nan when diverged)."""

    status: str
    t_fail: float | None
    itae: tuple[float, ...]


def summarise_run(scenario: Scenario) -> RunSummary:
    """Simulate ``scenario`` to its end and return its status and per-axis ITAE (rad*s or m*s)."""
    sim = Simulation(scenario)
    out = sim.advance(scenario.timing.n_steps)
    n = len(sim.axes)
    if sim.status != "running":
        return RunSummary(sim.status, sim.t_fail, (float("nan"),) * n)
    t = out["t"]
    err = np.abs(out["r"] - out["y"][:, :n]) * t[:, None]
    itae = np.sum(0.5 * (err[1:] + err[:-1]) * np.diff(t)[:, None], axis=0)
    return RunSummary("finished", None, tuple(float(x) for x in itae))


def run_ensemble(scenarios: Sequence[Scenario], threads: int | None = None) -> list[RunSummary]:
    """Summaries of every scenario, in order, run on ``threads`` threads (default: one per core)."""
    threads = max(1, threads or os.cpu_count() or 1)
    if threads == 1 or len(scenarios) < 2:
        return [summarise_run(s) for s in scenarios]
    with ThreadPoolExecutor(max_workers=threads) as pool:
        return list(pool.map(summarise_run, scenarios))

"""One CPU budget split between the live sessions: max-min fair shares of the tick thread's time.

Each tick the manager has ``capacity`` seconds of compute to give (``Settings.sessions_cpu`` of the
tick's wall time). A session asks for what its due simulated time costs at its measured cost per
simulated second; :func:`fair_shares` gives every session what it asks if it asks no more than an
equal share, and splits what the light ones leave between the heavy ones (water filling). A session
given less than it asks advances less than real time: its lag grows, its neighbours' does not.
"""

from __future__ import annotations

from collections.abc import Sequence

COST_SMOOTHING = 0.2
"""Weight of the newest tick in a session's running cost per simulated second."""


def fair_shares(demands: Sequence[float], capacity: float) -> list[float]:
    """Max-min fair split of ``capacity`` between ``demands`` (same units, >= 0): nobody gets more than
    they ask, and whoever gets less than they ask gets no less than anyone else."""
    shares = [0.0] * len(demands)
    left = max(0.0, capacity)
    open_ = sorted(range(len(demands)), key=lambda i: demands[i])
    while open_:
        equal = left / len(open_)
        i = open_[0]
        if demands[i] <= equal:
            shares[i] = max(0.0, demands[i])
            left -= shares[i]
            open_.pop(0)
            continue
        for j in open_:
            shares[j] = equal
        break
    return shares


def smoothed(previous: float | None, sample: float) -> float:
    """Running cost: the newest measurement blended into the previous one."""
    return sample if previous is None else (1.0 - COST_SMOOTHING) * previous + COST_SMOOTHING * sample

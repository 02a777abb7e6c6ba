"""A median and its distribution-free 95 % interval (order statistics), for results over seeds."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def median_ci95(values: np.ndarray | list[float]) -> dict[str, Any]:
    """Median of ``values`` and a distribution-free 95 % interval for the population median.

    Order statistics: the interval ``[x_(k), x_(n+1-k)]`` (sorted, 1-based) with the largest k whose
    binomial coverage ``1 - 2 P(Bin(n, 1/2) <= k - 1)`` is at least 0.95 (n = 20: k = 6, 95.9 %). For
    n < 6 no such interval exists: [min, max] and its (lower) coverage are given. A single value (a
    case with no random input) is exact: its interval is the value itself, coverage 1.
    """
    x = np.sort(np.asarray(values, dtype=float))
    n = x.size
    if n == 0:
        raise ValueError("values: need at least one")
    med = float(np.median(x))
    if n == 1:
        return {"median": med, "ci95": [med, med], "coverage": 1.0, "n": 1, "method": "exact (no random input)"}
    cdf = np.cumsum([math.comb(n, i) for i in range(n + 1)]) / 2.0**n
    k = 1
    while k + 1 <= n // 2 and 1.0 - 2.0 * cdf[k] >= 0.95:
        k += 1
    coverage = 1.0 - 2.0 * cdf[k - 1]
    return {"median": med, "ci95": [float(x[k - 1]), float(x[n - k])], "coverage": float(coverage), "n": int(n),
            "method": "order statistics (binomial, distribution-free)"}

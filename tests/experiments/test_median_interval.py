"""The median's distribution-free 95 % interval, on synthetic numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.median_interval import median_ci95


def test_median_interval_on_synthetic_numbers() -> None:
    """n = 20: the distribution-free interval for the median is [x_(6), x_(15)] with coverage
    1 - 2 P(Bin(20, 1/2) <= 5) = 0.9586 (published tables); one more order inward falls below 95 %."""
    values = np.arange(20, 0, -1, dtype=float)  # 20..1, unsorted input
    stat = median_ci95(values)
    assert stat["median"] == 10.5 and stat["ci95"] == [6.0, 15.0]
    assert stat["coverage"] == pytest.approx(1 - 2 * sum(math.comb(20, i) for i in range(6)) / 2**20)
    assert stat["coverage"] == pytest.approx(0.9586, abs=1e-4)
    inward = 1 - 2 * sum(math.comb(20, i) for i in range(7)) / 2**20
    assert inward < 0.95
    one = median_ci95([2.5])
    assert one["ci95"] == [2.5, 2.5] and one["coverage"] == 1.0
    five = median_ci95([5.0, 1.0, 3.0, 2.0, 4.0])
    assert five["ci95"] == [1.0, 5.0] and five["coverage"] == pytest.approx(1 - 2 / 32)


def test_median_interval_covers_the_true_median_as_often_as_it_says() -> None:
    """2000 synthetic studies of 20 exponential draws (median ln 2): the interval holds ln 2 in about 95.9 %."""
    rng = np.random.default_rng(11)
    hits = sum(lo <= math.log(2.0) <= hi for lo, hi in (median_ci95(rng.exponential(1.0, 20))["ci95"]
                                                        for _ in range(2000)))
    assert abs(hits / 2000 - 0.9586) < 0.015

"""The gap hypotheses on signals whose integrals are known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.gap_hypotheses import explain, in_band, itae_from, itae_of_speed, settling_bound


def test_itae_with_the_clock_from_the_switch() -> None:
    t = np.linspace(0.0, 5.0, 50001)
    e = np.where(t >= 1.0, 1.0, 0.0)
    assert itae_from(t, e, 1.0) == pytest.approx(4.0**2 / 2, rel=1e-6)  # int_1^5 (t - 1) dt
    assert itae_from(t, np.ones_like(t), 0.0) == pytest.approx(12.5, rel=1e-6)


def test_printed_formula_integrates_the_speed() -> None:
    t = np.linspace(0.0, 2.0, 20001)
    assert itae_of_speed(t, 2.0 * t) == pytest.approx(2.0 * 2.0**3 / 3.0, rel=1e-6)  # q = t^2


def test_the_thesis_pd_waist_settling_implies_an_itae_of_2_2() -> None:
    assert settling_bound(14.97, 1.0, 1.0) == pytest.approx(0.02 * (14.97**2 - 1.0) / 2.0)
    assert settling_bound(14.97, 1.0, 1.0) == pytest.approx(2.23, abs=0.01)
    assert settling_bound(None, 1.0, 1.0) is None


def test_explain_takes_the_closest_hypothesis_in_the_band() -> None:
    hyps = [{"name": "a", "ratio": 2.5}, {"name": "b", "ratio": 0.9}, {"name": "c", "ratio": 40.0}]
    text, ratio = explain(100.0, hyps)
    assert ratio == 0.9 and text.startswith("b brings the ratio from x100 to x0.9")
    text, ratio = explain(100.0, [{"name": "c", "ratio": 40.0}, {"name": "d", "ratio": None}])
    assert ratio is None and text.startswith("unexplained")
    assert explain(2.0, hyps) == ("", None)
    assert in_band(1 / 3) and in_band(3.0) and not in_band(3.01) and not in_band(None)

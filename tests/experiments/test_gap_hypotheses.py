"""The gap hypotheses on signals whose integrals are known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.gap_hypotheses import (
    Reading,
    cell_status,
    find_readings,
    in_band,
    itae_from,
    itae_of_speed,
    judge,
    passes,
    settling_bound,
    settling_inconsistency,
)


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


def _reading(name: str = "r") -> Reading:
    return Reading(name, "a reading", "test cells", lambda _k: True, "run")


def test_the_criterion_needs_both_more_cells_within_3x_and_a_lower_median() -> None:
    assert passes(2, 3, 1.0, 0.9)
    assert not passes(2, 3, 1.0, 1.0)  # more within 3x, median not lower
    assert not passes(2, 2, 1.0, 0.1)  # median lower, not one more cell within 3x
    assert not passes(3, 1, 1.2, 2.5)


def test_a_reading_is_judged_on_its_whole_class() -> None:
    before = {"a": 100.0, "b": 10.0, "c": 1.0, "d": 0.01}
    # brings a within 3x but throws c and d far off: 1 -> 1 within 3x, median |log10| 1.5 -> 2.5: fails
    j = judge(_reading(), before, {"a": 2.0, "b": 10.0, "c": 1e4, "d": 1e-4})
    assert (j["cells"], j["within_3x_before"], j["within_3x_after"], j["passed"]) == (4, 1, 1, False)
    assert j["median_abs_log10_before"] == pytest.approx(1.5) and j["median_abs_log10_after"] == pytest.approx(2.5)
    assert cell_status("a", 100.0, [j]) == ("not_reproduced", None, None)  # within 3x, but its class failed
    good = judge(_reading("good"), before, {"a": 2.0, "b": 2.5, "c": 1.0, "d": 0.01})
    assert good["passed"] and good["within_3x_after"] == 3
    assert cell_status("a", 100.0, [j, good]) == ("explained", "good", 2.0)
    assert cell_status("d", 0.01, [good], inconsistency="proof") == ("thesis_inconsistent", None, None)
    assert cell_status("c", 1.0, [good])[0] == "reproduced"
    diverged = judge(_reading(), {"a": 100.0}, {"a": None})
    assert diverged["median_abs_log10_after"] is None and diverged["passed"] is False
    assert in_band(1 / 3) and in_band(3.0) and not in_band(3.01) and not in_band(None)


def test_an_unknown_reading_name_is_an_error_naming_the_field() -> None:
    declared = [_reading("one"), _reading("two")]
    assert [r.name for r in find_readings(declared, ["two"])] == ["two"]
    with pytest.raises(ValueError, match=r"^reading: unknown reading 'three'"):
        find_readings(declared, ["three"])


def test_the_waist_pd_proof_uses_the_thesis_numbers() -> None:
    proof = settling_inconsistency(1.400e-4, 14.97, 1.0, 1.0)  # table 3.5, waist PD without noise
    assert proof is not None and "2.23" in proof
    assert settling_inconsistency(0.200, 1.392, 1.0, 1.0) is None  # waist PD with noise: 0.0094 < 0.2, consistent

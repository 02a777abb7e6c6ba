"""A custom law's gains tuned by the project's tuner and in the fair protocol, on the same terms as PD's and CTP's.

The custom candidates run on the whole model with the other axes locked (:mod:`sim.law_tuning`), the built-in
ones on the one-axis batch simulator (:mod:`sim.batch`): a law that is CTP (or PD) written by hand must find
the same optimum with the same ITAE, which checks both simulators against each other."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from experiments import fair_protocol as fair
from experiments.tuning import TuningSpec, tune_axis
from sim.batch import REJECTED, evaluate_gains
from sim.law_tuning import evaluate_law_gains

CTP_BY_HAND = "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + friction*qd"
PD_BY_HAND = "tau = kp*e + kd*de"
GRID = fair.TuningGrid(points=5, rounds=2, duration=4.0)


@pytest.mark.parametrize(("law", "builtin", "axis"), [(CTP_BY_HAND, "ctp", "elbow"), (PD_BY_HAND, "pd", "shoulder"),
                                                      (CTP_BY_HAND, "ctp", "base_angular")])
def test_a_law_equal_to_a_builtin_tunes_to_the_same_gains_in_the_fair_protocol(law: str, builtin: str, axis: str) -> None:
    ours = fair.tune_law_cell(law, axis, "min_jerk", False, GRID)
    spec = fair.tuning_spec(axis, builtin, "min_jerk", False, GRID)
    theirs = tune_axis(spec)
    assert ours["spec"]["kp_max"] == pytest.approx(spec.kp_max) and ours["spec"]["kd_max"] == pytest.approx(spec.kd_max)
    assert (ours["kp"], ours["kd"]) == pytest.approx((theirs.best_kp, theirs.best_kd), rel=1e-12)
    assert ours["itae"] == pytest.approx(theirs.best_itae, rel=1e-6)


def test_the_law_candidates_match_the_batch_row_by_row_with_the_bound() -> None:
    """ITAE, final error, rejection by the torque bound and the late peak of every candidate, noise on."""
    spec = fair.tuning_spec("shoulder", "pd", "exponential", True, GRID)
    law_spec = fair.tuning_spec("shoulder", "custom", "exponential", True, GRID, law=PD_BY_HAND)
    kp = np.array([5.0, 60.0, 400.0, 5000.0])
    kd = np.array([0.5, 3.0, 12.0, 40.0])
    batch = evaluate_gains(spec.problem(), kp, kd)
    ours = evaluate_law_gains(law_spec.problem(), kp, kd)
    assert np.array_equal(ours[:, 4], batch[:, 4])
    assert REJECTED in batch[:, 4] and 0.0 in batch[:, 4]  # both outcomes are checked
    ok = batch[:, 4] == 0.0
    assert np.allclose(ours[ok, 0], batch[ok, 0], rtol=1e-6)
    assert np.allclose(ours[:, 6], batch[:, 6], rtol=1e-6)


def test_a_law_without_gains_or_for_the_continuous_loop_is_refused() -> None:
    base = {"axis": "shoulder", "controller": "custom", "control": "discrete"}
    with pytest.raises(ValidationError, match="neither kp nor kd"):
        TuningSpec(**base, law="tau = G(q)")
    with pytest.raises(ValidationError, match="discrete loop"):
        TuningSpec(**{**base, "control": "continuous"}, law=PD_BY_HAND)
    with pytest.raises(ValidationError, match="exactly when"):
        TuningSpec(**base)
    with pytest.raises(ValidationError, match="line 1"):
        TuningSpec(**base, law="tau = kp*e + __import__('os')")


def test_the_box_of_a_law_follows_what_its_gains_act_on() -> None:
    assert fair.gain_box("shoulder", "custom", law=CTP_BY_HAND) == fair.gain_box("shoulder", "ctp")
    assert fair.gain_box("shoulder", "custom", law=PD_BY_HAND) == fair.gain_box("shoulder", "pd")

"""The reduced Monte-Carlo of `mmlab reproduce` (experiments.robustness at one level), on 2 samples:
every planned run present, PD (no model) the same whatever the prior, and the identified model bringing
whole-body CTP back to its perfect-model ITAE (the issue's target: within 10 % at the 20 % level)."""

from __future__ import annotations

import pytest

from experiments.reproduce import MONTE_CARLO_LEVEL, MONTE_CARLO_SAMPLES, Report, run_monte_carlo
from experiments.reproduce_report import report_json, report_markdown

SAMPLES = 2
MANOEUVRES = 3
RUNS_PER_SAMPLE = 1 + 2 + 2 + 2
"""PD; decoupled and whole-body CTP with the perfect model, the prior and the identified model."""


@pytest.fixture(scope="module")
def report() -> Report:
    r = Report()
    run_monte_carlo(r, None, samples=SAMPLES)
    return r


def test_every_run_is_there_and_finished(report: Report) -> None:
    mc = report.monte_carlo
    assert mc["samples"] == SAMPLES and mc["level_percent"] == MONTE_CARLO_LEVEL == 20.0
    assert mc["runs"] == MANOEUVRES * SAMPLES * RUNS_PER_SAMPLE
    assert report.physics_failures == []
    groups = {(s["manoeuvre"], s["controller"], s["model"]) for s in mc["summary"]}
    assert len(groups) == MANOEUVRES * RUNS_PER_SAMPLE
    assert all(s["runs"] == SAMPLES and s["diverged_fraction"] == 0.0 for s in mc["summary"])
    assert "arm.com_fraction.1" in mc["perturbed"] and "arm.com_fraction" in mc["identified_overlay"]
    assert MONTE_CARLO_SAMPLES >= 20


def test_identified_model_restores_wholebody_ctp(report: Report) -> None:
    row = report.monte_carlo["conclusions"]["coupled"]
    perfect, identified = (row[m]["wholebody"] for m in ("perfect", "identified"))
    assert abs(identified - perfect) / perfect < 0.10
    # At the params file's limits (arm 3.0/5.6/4.8 N*m) the coupled manoeuvre saturates the arm, and the
    # saturation, not the model, sets most of its ITAE: the 20 % prior costs whole-body CTP only a few %
    # (at the 10/10/8/8/4 N*m fallback the study once used, it cost over 50 %): recorded in the report,
    # not asserted.


def test_monte_carlo_saturates_at_the_params_file_limits(report: Report) -> None:
    from robot.params import load_params

    p = load_params()
    assert report.monte_carlo["torque_limits"] == {"tau_r": p.base.torque_limit, "tau_l": p.base.torque_limit,
                                                   "tau1": p.arm.torque_limits[0], "tau2": p.arm.torque_limits[1],
                                                   "tau3": p.arm.torque_limits[2]}


def test_monte_carlo_in_report_json_and_markdown(report: Report) -> None:
    data = report_json(report)
    assert data["monte_carlo"]["runs"] == report.monte_carlo["runs"]
    md = report_markdown(report)
    assert "## Monte-Carlo over model errors (reduced)" in md and "| coupled | ctp_wholebody | identified |" in md

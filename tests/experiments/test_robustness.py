"""Robustness study: prior errors, the ensemble's ITAE, the summary statistics and the bench's output."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli import main
from experiments.robustness import PERTURBED, conclusions, directions, perturbed, scenario_for, summarise
from sim.ensemble import run_ensemble
from sim.scenario import Scenario
from sim.simulation import run_scenario

FILE_VALUES = {"arm.m1": 2.867, "arm.m2": 0.633, "arm.m3": 1.300, "base.mass": 12.0, "base.yaw_inertia": 0.505073,
               "base.linear_friction": 12.0, "base.angular_friction": 1.4}


def test_prior_errors_are_the_asked_fraction_of_the_file_values() -> None:
    u = directions(50, 3)
    assert u.shape == (50, len(PERTURBED)) and np.all(np.abs(u) <= 1.0)
    for i in range(50):
        prior = perturbed(u[i], 20.0)
        for key, true in FILE_VALUES.items():
            k = PERTURBED.index(key)
            assert prior[key] == pytest.approx(true * (1.0 + 0.2 * u[i, k]), rel=1e-12)
        for j in range(3):
            assert prior["arm.friction"][j] == pytest.approx(0.42 * (1.0 + 0.2 * u[i, PERTURBED.index(f"arm.friction.{j}")]))
        # the shoulder's and the elbow's COM move along their links (mid-length in the file); the waist's stays
        assert prior["arm.com_fraction"][0] == 0.5
        for j in (1, 2):
            assert prior["arm.com_fraction"][j] == pytest.approx(0.5 * (1.0 + 0.2 * u[i, PERTURBED.index(f"arm.com_fraction.{j}")]))
        Scenario.model_validate(scenario_for("coupled", "ctp_wholebody", prior, seed=i))  # a valid CTP model


def test_ensemble_itae_matches_the_trace_metrics() -> None:
    items = [Scenario.model_validate(scenario_for("step_shoulder", c, {}, seed=2)) for c in ("pd", "ctp_decoupled")]
    for sc, res in zip(items, run_ensemble(items, threads=2), strict=True):
        metrics = run_scenario(sc).metrics()["axes"]
        assert res.status == "finished"
        np.testing.assert_allclose(res.itae, [metrics[a]["itae"] for a in sc.axes()], rtol=1e-12)


def test_perfect_wholebody_ctp_cancels_the_coupling() -> None:
    """Ideal sensors, no saturation, perfect model: whole-body CTP leaves e'' + Kd e' + Kp e = 0 from zero error,
    so it tracks the coupled manoeuvre almost exactly; decoupled CTP misses the arm-base coupling."""
    out = {}
    for ctrl in ("ctp_decoupled", "ctp_wholebody"):
        d = scenario_for("coupled", ctrl, {}, seed=0)
        d["sensor"]["kind"] = "ideal"
        d["controller"]["robot_torque_limits"] = False
        out[ctrl] = sum(run_ensemble([Scenario.model_validate(d)])[0].itae)
    assert out["ctp_wholebody"] < 0.05 * out["ctp_decoupled"]


def test_summary_percentiles_and_diverged_fraction() -> None:
    rows = [{"manoeuvre": "m", "controller": "ctp_wholebody", "model": "prior", "level": 20.0, "sample": i,
             "status": "finished", "itae_total": float(i)} for i in range(1, 101)]
    rows += [{"manoeuvre": "m", "controller": "ctp_wholebody", "model": "prior", "level": 20.0, "sample": 101,
              "status": "diverged", "itae_total": float("nan")}]
    (s,) = summarise(rows)
    assert s["runs"] == 101 and s["diverged_fraction"] == pytest.approx(1 / 101)
    assert s["itae_median"] == pytest.approx(50.5) and s["itae_p05"] == pytest.approx(5.95)


def test_conclusion_gain_is_relative_to_decoupled() -> None:
    summary = [{"manoeuvre": "coupled", "controller": c, "model": m, "level": lv, "itae_median": v}
               for c, m, lv, v in (("ctp_wholebody", "perfect", 0.0, 1.0), ("ctp_decoupled", "perfect", 0.0, 2.0),
                                   ("ctp_wholebody", "identified", 20.0, 1.05), ("ctp_decoupled", "identified", 20.0, 2.0),
                                   ("pd", "none", 0.0, 3.0))]
    row = conclusions(summary)["coupled"]
    assert row["perfect"]["wholebody_gain_percent"] == pytest.approx(50.0)
    assert row["wholebody_identified_vs_perfect_percent"] == pytest.approx(5.0)


def test_bench_prints_one_json_object_with_runs_and_seconds(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robustness", "--bench", "--bench-runs", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runs"] == 4 and out["seconds"] > 0 and out["finished"] == 4

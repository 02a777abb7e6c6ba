"""The whole-body coupling study: one sensor and estimator for every controller, the model error, the report
fields, the CLI and mmlab reproduce's report."""

from __future__ import annotations

from pathlib import Path

import pytest

from experiments import coupling_study as cs
from experiments.coupling_manoeuvres import manoeuvres, payload_overlay
from experiments.coupling_report import coupling_markdown, verdict
from robot.params import load_params


def test_every_controller_sees_the_same_sensor_estimator_reference_and_limits() -> None:
    """Runs of one manoeuvre, case and seed differ only in the controller's kind, gains and model."""
    man = manoeuvres()["turn_traction_arm_swing"]
    dumps = [cs.scenario(man, c, "encoder_model_error", 3, 20.0).model_dump() for c in cs.CONTROLLERS]
    for d in dumps:
        assert d["sensor"]["velocity_filter_hz"] == 20.0 and d["sensor"]["kind"] == "encoder"
        assert d["controller"]["robot_torque_limits"] and not d["controller"]["torque_limits"]
        for key in ("sensor", "reference", "initial", "params", "timing", "base_model"):
            assert d[key] == dumps[0][key], key
    kinds = [d["controller"]["kind"] for d in dumps]
    assert kinds == list(cs.CONTROLLERS)
    assert dumps[1]["controller"]["model_params"] == dumps[2]["controller"]["model_params"] != {}


def test_model_error_is_within_its_level_and_drawn_per_seed() -> None:
    plant = payload_overlay(0.2)
    truth = load_params(plant)
    for seed in range(4):
        wrong = load_params(cs.model_error_overlay(plant, seed))
        for name in ("mass", "yaw_inertia"):
            r = getattr(wrong.base, name) / getattr(truth.base, name)
            assert 0.8 <= r <= 1.2
        assert 0.8 <= wrong.arm.m3 / truth.arm.m3 <= 1.2
    assert cs.model_error_overlay(plant, 1) != cs.model_error_overlay(plant, 2)


def test_verdict_reads_the_interval() -> None:
    assert verdict({"wholebody_advantage_ci95": [1.01, 1.3]}) == "wins"
    assert verdict({"wholebody_advantage_ci95": [0.5, 0.9]}) == "loses"
    assert verdict({"wholebody_advantage_ci95": [0.99, 1.3]}) == "undecided"


@pytest.fixture(scope="module")
def quick_study() -> dict:
    return cs.coupling_study(quick=True)


def test_quick_study_report_fields(quick_study: dict) -> None:
    """report.json's fields for every manoeuvre and sensor case; whole-body's advantage over decoupled is
    large where the model is exact and the wheels never saturate, and the saturation-aware law beats plain
    whole-body where they do."""
    study = quick_study
    assert set(study["manoeuvres"]) == set(manoeuvres())
    for name, m in study["manoeuvres"].items():
        assert set(m["coupling_torque_fraction"]) == {"waist", "shoulder", "elbow"}
        for case in cs.SENSOR_CASES:
            c = m["sensor_cases"][case]
            lo, hi = c["wholebody_advantage_ci95"]
            assert lo <= c["wholebody_advantage_median"] <= hi, (name, case)
    turn = study["manoeuvres"]["turn_traction_arm_swing"]["sensor_cases"]
    assert turn["ideal"]["wholebody_advantage_median"] > 10.0
    assert len(study["gain_sensitivity"]["by_gains"]) == len(cs.GAIN_CANDIDATES)
    beyond = study["manoeuvres"]["turn_beyond_traction_arm_out"]["sensor_cases"]
    assert beyond["ideal"]["saturation_aware_vs_wholebody_median"] > 1.5
    md = coupling_markdown(study)
    assert "**Whole-body wins**" in md and "turn_traction_arm_swing" in md


def test_cli_refuses_an_output_that_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A one-line message naming --out and exit 2, before any run."""
    target = tmp_path / "taken"
    target.write_text("")
    assert cs.main(["--out", str(target)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("--out:") and "\n" not in err


def test_reproduce_report_carries_the_study(quick_study: dict) -> None:
    """mmlab reproduce's report.json gets the study under ``coupling`` (JSON round trip) and report.md its section."""
    import json

    from experiments.reproduce import Report
    from experiments.reproduce_report import report_json, report_markdown

    report = Report(quick=True, coupling=quick_study)
    doc = json.loads(json.dumps(report_json(report)))
    turn = doc["coupling"]["manoeuvres"]["turn_traction_arm_swing"]
    assert turn["coupling_torque_fraction"]["waist"] > 0.2
    assert len(turn["sensor_cases"]["encoder"]["wholebody_advantage_ci95"]) == 2
    assert "Whole-body vs decoupled CTP: a designed experiment" in report_markdown(report)

"""The whole-body coupling study: coupling torques against Newton's closed forms, limits from the params file,
one estimator for every controller, and the advantage's interval on synthetic numbers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from experiments import coupling_study as cs
from experiments.coupling_report import coupling_markdown
from robot.model import load_model
from robot.params import load_params

PARAMS_FILE = Path(__file__).resolve().parents[2] / "robot" / "params" / "mobile_manipulator.yaml"


def _model(payload: float):
    return load_model("mobile_manipulator", load_params(cs.payload_overlay(payload)))


def _first_moment(payload: float) -> tuple[float, float]:
    """(sum m r along the straight arm from the shoulder, the elbow link's own from the elbow) in kg*m:
    rods with mid-length COMs plus a point payload at the tip (thesis annex A.1 numbers)."""
    a = load_params().arm
    return (a.m2 * a.a2 / 2 + a.m3 * (a.a2 + a.a3 / 2) + payload * (a.a2 + a.a3),
            a.m3 * a.a3 / 2 + payload * a.a3)


@pytest.mark.parametrize("payload", [0.0, 0.2])
def test_waist_coupling_of_a_forward_acceleration_with_the_arm_sideways_is_m_a_lever(payload: float) -> None:
    """Base accelerating at a from rest, arm stretched out horizontally to the left: to carry the arm along,
    the waist pushes every mass forward, a torque -a sum(m_i y_i) about the vertical; the shoulder's and the
    elbow's axes then lie along the motion: no torque."""
    acc = 1.1
    q = np.array([0.0, 0.0, 0.0, math.pi / 2, 0.0, 0.0])
    c = cs.coupling_at(_model(payload), q, np.zeros(5), np.array([acc, 0.0, 0.0, 0.0, 0.0]))
    lever, _ = _first_moment(payload)
    np.testing.assert_allclose(c, [-acc * lever, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("elevation", [0.3, 0.9, 1.4])
def test_forward_acceleration_with_the_arm_in_its_plane_loads_shoulder_and_elbow_by_height(elevation: float) -> None:
    """Arm straight, pointing forward at an elevation: no waist torque (symmetry), and the shoulder and
    elbow carry -a sum(m_i z_i) of the masses beyond them, z = r sin(elevation)."""
    acc = 0.7
    q = np.array([0.0, 0.0, 0.0, 0.0, elevation, 0.0])
    c = cs.coupling_at(_model(0.2), q, np.zeros(5), np.array([acc, 0.0, 0.0, 0.0, 0.0]))
    shoulder, elbow = _first_moment(0.2)
    np.testing.assert_allclose(c, [0.0, -acc * np.sin(elevation) * shoulder, -acc * np.sin(elevation) * elbow],
                               atol=1e-12)


def test_yaw_acceleration_loads_the_waist_with_the_arms_inertia_about_it() -> None:
    """Base yawing at alpha from rest, arm stretched forward horizontally (thin rods, no payload): the waist
    turns the arm along, I alpha with I = m2 a2^2 / 3 + m3 (a2^2 + a2 a3 + a3^2 / 3) about the vertical
    through the mount; nothing on the shoulder or elbow."""
    a = load_params().arm
    alpha = 6.0
    c = cs.coupling_at(_model(0.0), np.zeros(6), np.zeros(5), np.array([0.0, alpha, 0.0, 0.0, 0.0]))
    inertia = a.m2 * a.a2**2 / 3 + a.m3 * (a.a2**2 + a.a2 * a.a3 + a.a3**2 / 3)
    np.testing.assert_allclose(c, [inertia * alpha, 0.0, 0.0], atol=1e-12)


def test_coupling_vanishes_when_the_base_is_still() -> None:
    """Arm moving fast, base still: no coupling whatever the arm does (and gravity cancels)."""
    rng = np.random.default_rng(3)
    model = _model(0.2)
    for _ in range(5):
        q = np.array([0.0, 0.0, rng.uniform(-3, 3), *rng.uniform(-1, 1, 3)])
        v = np.array([0.0, 0.0, *rng.uniform(-3, 3, 3)])
        a = np.array([0.0, 0.0, *rng.uniform(-20, 20, 3)])
        np.testing.assert_allclose(cs.coupling_at(model, q, v, a), 0.0, atol=1e-12)


def test_limits_are_the_params_files() -> None:
    """The study's limits are the YAML's own numbers (read here with yaml, not through the project's loader);
    a fraction is the peak over that limit."""
    raw = yaml.safe_load(PARAMS_FILE.read_text())
    want = {"tau_r": raw["base"]["torque_limit"], "tau_l": raw["base"]["torque_limit"],
            **dict(zip(("tau1", "tau2", "tau3"), raw["arm"]["torque_limits"], strict=True))}
    assert cs.torque_limits() == want
    man = cs.manoeuvres()["drive_traction_arm_out"]
    s = cs.coupling_summary(man)
    assert s["coupling_torque_fraction"]["waist"] == pytest.approx(s["coupling_torque_peak"]["waist"] / want["tau1"])


def test_the_designed_manoeuvres_couple_as_designed() -> None:
    """Large: some joint's coupling above a fifth of its limit, moderate 5-20 %, both with the wheels'
    feed-forward at least at their limit; small: every joint's coupling below 1 % of its limit."""
    for man in cs.manoeuvres().values():
        s = cs.coupling_summary(man)
        peak = max(s["coupling_torque_fraction"].values())
        if man.expected == "large":
            assert peak > 0.2 and s["feedforward_wheel_fraction"] > 0.99, man.name
        elif man.expected == "moderate":
            assert 0.05 < peak <= 0.2 and s["feedforward_wheel_fraction"] > 0.99, man.name
        else:
            assert peak < 0.01, man.name


def test_payload_overlay_keeps_mass_and_first_moment() -> None:
    """The overlay's elbow link has the payload's mass and first moment about the elbow."""
    a = load_params().arm
    p = load_params(cs.payload_overlay(0.3)).arm
    assert p.m3 == pytest.approx(a.m3 + 0.3)
    assert p.m3 * p.com_fraction[2] * p.a3 == pytest.approx(a.m3 * a.a3 / 2 + 0.3 * a.a3)
    with pytest.raises(ValueError, match="payload"):
        cs.payload_overlay(-0.1)


def test_every_controller_sees_the_same_sensor_estimator_reference_and_limits() -> None:
    """Runs of one manoeuvre, case and seed differ only in the controller's kind, gains and model."""
    man = cs.manoeuvres()["turn_traction_arm_swing"]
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
    plant = cs.payload_overlay(0.2)
    truth = load_params(plant)
    for seed in range(4):
        wrong = load_params(cs.model_error_overlay(plant, seed))
        for name in ("mass", "yaw_inertia"):
            r = getattr(wrong.base, name) / getattr(truth.base, name)
            assert 0.8 <= r <= 1.2
        assert 0.8 <= wrong.arm.m3 / truth.arm.m3 <= 1.2
    assert cs.model_error_overlay(plant, 1) != cs.model_error_overlay(plant, 2)


def test_median_interval_on_synthetic_numbers() -> None:
    """n = 20: the distribution-free interval for the median is [x_(6), x_(15)] with coverage
    1 - 2 P(Bin(20, 1/2) <= 5) = 0.9586 (published tables); one more order inward falls below 95 %."""
    values = np.arange(20, 0, -1, dtype=float)  # 20..1, unsorted input
    stat = cs.median_ci95(values)
    assert stat["median"] == 10.5 and stat["ci95"] == [6.0, 15.0]
    assert stat["coverage"] == pytest.approx(1 - 2 * sum(math.comb(20, i) for i in range(6)) / 2**20)
    assert stat["coverage"] == pytest.approx(0.9586, abs=1e-4)
    inward = 1 - 2 * sum(math.comb(20, i) for i in range(7)) / 2**20
    assert inward < 0.95
    one = cs.median_ci95([2.5])
    assert one["ci95"] == [2.5, 2.5] and one["coverage"] == 1.0
    five = cs.median_ci95([5.0, 1.0, 3.0, 2.0, 4.0])
    assert five["ci95"] == [1.0, 5.0] and five["coverage"] == pytest.approx(1 - 2 / 32)


def test_median_interval_covers_the_true_median_as_often_as_it_says() -> None:
    """2000 synthetic studies of 20 exponential draws (median ln 2): the interval holds ln 2 in about 95.9 %."""
    rng = np.random.default_rng(11)
    hits = sum(lo <= math.log(2.0) <= hi for lo, hi in (cs.median_ci95(rng.exponential(1.0, 20))["ci95"]
                                                        for _ in range(2000)))
    assert abs(hits / 2000 - 0.9586) < 0.015


def test_verdict_reads_the_interval() -> None:
    assert cs.verdict({"wholebody_advantage_ci95": [1.01, 1.3]}) == "wins"
    assert cs.verdict({"wholebody_advantage_ci95": [0.5, 0.9]}) == "loses"
    assert cs.verdict({"wholebody_advantage_ci95": [0.99, 1.3]}) == "undecided"


@pytest.fixture(scope="module")
def quick_study() -> dict:
    return cs.coupling_study(quick=True)


def test_quick_study_report_fields(quick_study: dict) -> None:
    """report.json's fields for every manoeuvre and sensor case; whole-body's advantage over decoupled is
    large where the model is exact and the wheels never saturate, and the saturation-aware law beats plain
    whole-body where they do."""
    study = quick_study
    assert set(study["manoeuvres"]) == set(cs.manoeuvres())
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

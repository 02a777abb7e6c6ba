"""The coupling study's manoeuvres: coupling torques against Newton's closed forms, limits from the params file."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from experiments import coupling_manoeuvres as cm
from robot.model import load_model
from robot.params import load_params

PARAMS_FILE = Path(__file__).resolve().parents[2] / "robot" / "params" / "mobile_manipulator.yaml"


def _model(payload: float):
    return load_model("mobile_manipulator", load_params(cm.payload_overlay(payload)))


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
    c = cm.coupling_at(_model(payload), q, np.zeros(5), np.array([acc, 0.0, 0.0, 0.0, 0.0]))
    lever, _ = _first_moment(payload)
    np.testing.assert_allclose(c, [-acc * lever, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("elevation", [0.3, 0.9, 1.4])
def test_forward_acceleration_with_the_arm_in_its_plane_loads_shoulder_and_elbow_by_height(elevation: float) -> None:
    """Arm straight, pointing forward at an elevation: no waist torque (symmetry), and the shoulder and
    elbow carry -a sum(m_i z_i) of the masses beyond them, z = r sin(elevation)."""
    acc = 0.7
    q = np.array([0.0, 0.0, 0.0, 0.0, elevation, 0.0])
    c = cm.coupling_at(_model(0.2), q, np.zeros(5), np.array([acc, 0.0, 0.0, 0.0, 0.0]))
    shoulder, elbow = _first_moment(0.2)
    np.testing.assert_allclose(c, [0.0, -acc * np.sin(elevation) * shoulder, -acc * np.sin(elevation) * elbow],
                               atol=1e-12)


def test_yaw_acceleration_loads_the_waist_with_the_arms_inertia_about_it() -> None:
    """Base yawing at alpha from rest, arm stretched forward horizontally (thin rods, no payload): the waist
    turns the arm along, I alpha with I = m2 a2^2 / 3 + m3 (a2^2 + a2 a3 + a3^2 / 3) about the vertical
    through the mount; nothing on the shoulder or elbow."""
    a = load_params().arm
    alpha = 6.0
    c = cm.coupling_at(_model(0.0), np.zeros(6), np.zeros(5), np.array([0.0, alpha, 0.0, 0.0, 0.0]))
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
        np.testing.assert_allclose(cm.coupling_at(model, q, v, a), 0.0, atol=1e-12)


def test_limits_are_the_params_files() -> None:
    """The study's limits are the YAML's own numbers (read here with yaml, not through the project's loader);
    a fraction is the peak over that limit."""
    raw = yaml.safe_load(PARAMS_FILE.read_text())
    want = {"tau_r": raw["base"]["torque_limit"], "tau_l": raw["base"]["torque_limit"],
            **dict(zip(("tau1", "tau2", "tau3"), raw["arm"]["torque_limits"], strict=True))}
    assert cm.torque_limits() == want
    man = cm.manoeuvres()["drive_traction_arm_out"]
    s = cm.coupling_summary(man)
    assert s["coupling_torque_fraction"]["waist"] == pytest.approx(s["coupling_torque_peak"]["waist"] / want["tau1"])


def test_the_designed_manoeuvres_couple_as_designed() -> None:
    """Large: some joint's coupling above a fifth of its limit, moderate 5-20 %, both with the wheels'
    feed-forward at their limit (1.2-2 times it for the turn asked beyond traction); small: every joint's
    coupling below 1 % of its limit. Only the wheels are asked beyond their limit: the arm's feed-forward
    stays within the arm's."""
    for man in cm.manoeuvres().values():
        s = cm.coupling_summary(man)
        peak = max(s["coupling_torque_fraction"].values())
        wheels = s["feedforward_wheel_fraction"]
        assert max(s["feedforward_arm_fraction"].values()) <= 1.0, man.name
        if man.expected == "large":
            assert peak > 0.2, man.name
        elif man.expected == "moderate":
            assert 0.05 < peak <= 0.2, man.name
        else:
            assert peak < 0.01 and wheels < 0.5, man.name
        if "beyond_traction" in man.name:
            assert 1.2 <= wheels <= 2.0, man.name
        elif "traction" in man.name:
            assert wheels == pytest.approx(cm.TRACTION, abs=0.01), man.name


def test_manoeuvres_follow_the_wheel_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    """With the wheels' limit halved (a params file that said so) the manoeuvres are sized again:
    the wheels' feed-forward is at the new limit, and the pure turn takes longer by a factor between
    sqrt(2) and 2: its wheel torque is inertia times a yaw acceleration that scales
    as 1/T^2 plus friction times a yaw rate that scales as 1/T (all inertial: sqrt(2); all friction: 2)."""
    full = cm.torque_limits()
    before = cm.manoeuvres()
    half = full["tau_r"] / 2
    cut = {**full, "tau_r": half, "tau_l": half}
    monkeypatch.setattr(cm, "torque_limits", lambda: cut)
    after = cm.manoeuvres()
    for name, man in after.items():
        s = cm.coupling_summary(man)
        if name.endswith("_traction_arm_swing") or name.startswith("drive_traction"):
            assert s["feedforward_wheel_fraction"] == pytest.approx(cm.TRACTION, abs=0.01), name
    wheels = cm.wheel_torques(after["turn_beyond_traction_arm_out"])
    assert np.max(np.abs(wheels)) / half == pytest.approx(cm.BEYOND_TRACTION, abs=0.01)
    ratio = (after["turn_beyond_traction_arm_out"].references["base_angular"]["duration"]
             / before["turn_beyond_traction_arm_out"].references["base_angular"]["duration"])
    assert math.sqrt(2) < ratio < 2


def test_payload_overlay_keeps_mass_and_first_moment() -> None:
    """The overlay's elbow link has the payload's mass and first moment about the elbow."""
    a = load_params().arm
    p = load_params(cm.payload_overlay(0.3)).arm
    assert p.m3 == pytest.approx(a.m3 + 0.3)
    assert p.m3 * p.com_fraction[2] * p.a3 == pytest.approx(a.m3 * a.a3 / 2 + 0.3 * a.a3)
    with pytest.raises(ValueError, match="payload"):
        cm.payload_overlay(-0.1)

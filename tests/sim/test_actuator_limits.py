"""Actuator limits from the params file: the simulator saturates at them, traces carry both torques."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from robot.params import load_params
from sim.batch import axis_force_limit
from sim.build import model_and_tree
from sim.scenario import Scenario
from sim.simulation import run_scenario

MB, CV, R, L = 12.0, 12.0, 0.111, 0.381  # thesis annex A.3 and the params file's Cv
TAU_SIDE = load_params().base.torque_limit  # N*m per side (derivation checked below)


def _base_run(limits: bool, duration: float = 2.0) -> object:
    return run_scenario(Scenario.model_validate({
        "model": "base", "controller": {"kind": "pd", "gains": {"base_linear": {"kp": 1.0e4, "kd": 0.0}},
                                        "robot_torque_limits": limits},
        "reference": {"base_linear": {"kind": "step", "start": 0.0, "target": 100.0, "t0": 0.0}},
        "locked": ["base_angular"], "timing": {"duration": duration, "control": "discrete", "rate_hz": 1000.0},
    }))


def test_saturated_base_follows_the_closed_form_of_a_constant_force() -> None:
    """Both wheels pinned at the limit: m v' + Cv v = F with F = (tau_r + tau_l) / (2R) (eq. 2.15)."""
    tr = _base_run(limits=True)
    force = 2.0 * TAU_SIDE / (2.0 * R)
    t = tr.t
    s_exact = force / CV * (t - MB / CV * (1.0 - np.exp(-CV * t / MB)))
    assert np.max(np.abs(tr.position[:, 0] - s_exact)) < 1e-9
    assert np.allclose(tr.actuator, TAU_SIDE, rtol=0, atol=1e-12)  # applied: the limit, every sample
    assert np.all(tr.commanded > 100.0 * TAU_SIDE)  # commanded: what PD asked (kp x ~100 m x R)
    peaks = tr.peak_torques()
    assert peaks["tau_r"]["saturated"] and math.isclose(peaks["tau_r"]["applied"], TAU_SIDE)


def test_without_limits_applied_equals_commanded() -> None:
    tr = _base_run(limits=False, duration=0.2)
    assert np.array_equal(tr.actuator, tr.commanded)
    assert tr.peak_torques()["tau_l"]["saturated"] is False


def test_trace_csv_carries_commanded_and_applied_torque() -> None:
    tr = _base_run(limits=True, duration=0.05)
    header = tr.to_csv().splitlines()[0].split(",")
    assert {"u_tau_r", "u_tau_l", "ucmd_tau_r", "ucmd_tau_l"} <= set(header)


def test_axis_force_limits_of_the_base_match_eq_2_15() -> None:
    model, _ = model_and_tree("base")
    assert axis_force_limit("base", "base_linear", model) == pytest.approx(2 * TAU_SIDE / (2 * R))
    assert axis_force_limit("base", "base_angular", model) == pytest.approx(L / (2 * R) * 2 * TAU_SIDE)


def test_shoulder_limit_holds_the_thesis_arm_stretched_out() -> None:
    """The limits are estimates; they must at least let the thesis's arm hold itself horizontal."""
    p = load_params()
    a, g = p.arm, p.gravity
    holding = a.m2 * g * a.a2 / 2 + a.m3 * g * (a.a2 + a.a3 / 2)
    assert holding == pytest.approx(5.1, abs=0.05)
    assert a.torque_limits[1] > holding
    assert a.torque_limits[2] > a.m3 * g * a.a3 / 2


@pytest.mark.parametrize("override", [{"arm.torque_limits": [3.0, -1.0, 4.8]}, {"base.torque_limit": -2.0}])
def test_negative_limit_refused_naming_the_field(override: dict) -> None:
    with pytest.raises(ValidationError) as info:
        load_params(override)
    assert "torque_limit" in str(info.value)
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate({"model": "arm", "params": override})
    assert "torque_limit" in str(info.value)


def test_base_limit_is_the_rated_grade_traction_of_the_loaded_robot_through_the_model_B() -> None:
    """Pioneer 3-AT rated grade 35 % with base and arm (annex A.1/A.3: 12 + 2.867 + 0.633 + 1.3 = 16.8 kg):
    54.4 N of traction; the model's input matrix must turn both wheels at the limit into that force."""
    p = load_params()
    mass = 12.0 + 2.867 + 0.633 + 1.3
    needed = mass * 9.81 * math.sin(math.atan(0.35))
    assert needed == pytest.approx(54.44, abs=0.01)
    _, tree = model_and_tree("base")
    force = float(np.asarray(tree.input_matrix)[0] @ np.array([p.base.torque_limit, p.base.torque_limit]))
    assert force == pytest.approx(needed, rel=0.002)
    assert force != pytest.approx(38.9, rel=0.05)  # the old 2.16 N*m sizing (12 kg, twice B) must not come back


def test_params_overlay_without_limits_is_a_one_line_error_naming_the_field(tmp_path, capsys) -> None:
    from app.cli import main

    path = tmp_path / "nolimits.yaml"
    path.write_text("name: t\nmodel: arm\nparams:\n  arm.torque_limits: null\n"
                    "controller: {kind: pd, robot_torque_limits: true}\n")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "arm.torque_limits" in err

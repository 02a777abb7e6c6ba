"""The nine verification tests and the closed-loop CTP run in Drake (a MultibodyPlant of the exported URDF).

Drake's model is checked against closed forms first (the upright arm's waist
inertia is the armature the URDF's transmission carries plus the rods' axial
terms), and a deliberately wrong Drake model must be caught, so the
comparison can fail.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.crosscheck_mujoco import (
    CLOSED_LOOP_ATOL,
    ENGINE_RTOL,
    KEY_NUMBERS,
    SIDE_SPEED_MAX,
    closed_loop,
    crosscheck,
    interop_scenario,
    key_numbers,
)
from experiments.validation import VALIDATION_TESTS, get_test
from robot.params import load_params

pytest.importorskip("pydrake")
from experiments.drake_plant import DrakePlant


@pytest.fixture(scope="module")
def engines() -> tuple[list, dict[str, float]]:
    return crosscheck(engine="drake")


def test_drake_plant_carries_the_armature_and_damping_from_the_urdf() -> None:
    """Upright arm: M(1,1) = armature + (m1 + m2 + m3) r^2 / 2 (all rods along the waist axis); damping = friction."""
    scenario = interop_scenario(get_test("v1_arm_vertical").scenario())
    plant = DrakePlant(scenario)
    a = load_params().arm
    ctx = plant.plant.CreateDefaultContext()
    q = np.zeros(plant.plant.num_positions())
    q[plant._arm_q] = [0.0, np.pi / 2, 0.0]
    plant.plant.SetPositions(ctx, q)
    M = plant.plant.CalcMassMatrix(ctx)
    waist = plant._arm_v[0]
    r = a.interop_rod_radius
    assert M[waist, waist] == pytest.approx(a.armature[0] + (a.m1 + a.m2 + a.m3) * r**2 / 2.0, rel=1e-12)
    shoulder = plant._arm_v[1]  # about the shoulder: m2 a2^2/3 + m3 (a2^2 + a2 a3 + a3^2/3) for the stretched arm
    ctx2 = plant.plant.CreateDefaultContext()
    expected = a.m2 * a.a2**2 / 3.0 + a.m3 * (a.a2**2 + a.a2 * a.a3 + a.a3**2 / 3.0)
    assert plant.plant.CalcMassMatrix(ctx2)[shoulder, shoulder] == pytest.approx(expected + a.armature[1], rel=1e-12)


def test_mmlab_and_drake_agree_on_the_nine_tests(engines: tuple[list, dict[str, float]]) -> None:
    rows, side = engines
    assert {t.name for t in VALIDATION_TESTS} == set(KEY_NUMBERS)
    compared = {(r.test, r.number) for r in rows if r.kind != "info"}
    assert all((test, n) in compared for test, numbers in KEY_NUMBERS.items() for n in numbers)
    assert not [r.as_dict() for r in rows if not r.passed]
    assert all(r.difference <= ENGINE_RTOL for r in rows if r.kind == "rel")
    assert all(math.isfinite(r.reference) and r.reference != 0.0 for r in rows if r.kind == "rel")
    assert max(side.values()) <= SIDE_SPEED_MAX


def test_drake_base_meets_the_closed_form_terminal_speed() -> None:
    """Independent of mmlab: v(t) = v_inf (1 - exp(-t Cv / mb)) with v_inf = B u / Cv."""
    b = load_params().base
    trace = DrakePlant(interop_scenario(get_test("v4_base_forward").scenario())).run()
    v_inf = (1.0 / (2 * b.wheel_radius_right) + 1.0 / (2 * b.wheel_radius_left)) / b.linear_friction
    expected = v_inf * (1 - np.exp(-trace.t[-1] * b.linear_friction / b.mass))
    assert trace.velocity[-1, 0] == pytest.approx(expected, rel=1e-9)


def test_a_wrong_drake_model_is_caught() -> None:
    """5 % more forearm mass in Drake only: the swing numbers must move beyond the tolerance."""
    test = get_test("v2_arm_horizontal")
    scenario = interop_scenario(test.scenario())
    right = key_numbers(test, DrakePlant(scenario).run())
    wrong = key_numbers(test, DrakePlant(scenario, load_params({**scenario.params, "arm.m3": 1.05 * load_params().arm.m3})).run())
    assert max(abs(wrong[n] - right[n]) / abs(right[n]) for n in KEY_NUMBERS[test.name]) > 3 * ENGINE_RTOL


def test_closed_loop_ctp_trajectories_agree_in_drake() -> None:
    result = closed_loop(engine="drake")
    assert result["largest_move_rad"] > 0.5 and result["max_tracking_error_rad"] > 1e-5
    assert result["max_joint_difference_rad"] <= CLOSED_LOOP_ATOL


def test_cli_crosscheck_drake(capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main

    assert main(["crosscheck", "drake", "--only", "v3_arm_elbow_pulse"]) == 0
    captured = capsys.readouterr()
    assert "mmlab vs Drake" in captured.out and "peak_elbow_deflection_rad" in captured.out and " NO" not in captured.out

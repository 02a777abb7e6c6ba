"""The nine verification tests in MuJoCo (a second engine) against mmlab, and the interop inertia's effect.

MuJoCo's runs are also checked against closed forms (terminal speed and turn
rate, displacement = impulse / Cv), and a deliberately wrong MuJoCo model
must be caught, so the comparison can fail.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.crosscheck_mujoco import (
    CLOSED_LOOP_ATOL,
    ENGINE_RTOL,
    INTEROP_RTOL,
    KEY_NUMBERS,
    SIDE_SPEED_MAX,
    closed_loop,
    crosscheck,
    interop_effect,
    interop_scenario,
    key_numbers,
    side_slip_gap,
)
from experiments.validation import VALIDATION_TESTS, get_test
from robot.params import load_params
from sim.build import model_and_tree

mujoco = pytest.importorskip("mujoco")
from experiments.mujoco_plant import MujocoPlant  # noqa: E402


@pytest.fixture(scope="module")
def engines() -> tuple[list, dict[str, float]]:
    return crosscheck()


def test_every_test_has_key_numbers_compared(engines: tuple[list, dict[str, float]]) -> None:
    rows, _ = engines
    assert {t.name for t in VALIDATION_TESTS} == set(KEY_NUMBERS)
    compared = {(r.test, r.number) for r in rows if r.kind != "info"}
    for test, numbers in KEY_NUMBERS.items():
        assert all((test, n) in compared for n in numbers)


def test_mmlab_and_mujoco_agree_on_the_nine_tests(engines: tuple[list, dict[str, float]]) -> None:
    rows, side = engines
    bad = [r.as_dict() for r in rows if not r.passed]
    assert not bad
    assert all(r.difference <= ENGINE_RTOL for r in rows if r.kind == "rel")
    assert all(math.isfinite(r.reference) and r.reference != 0.0 for r in rows if r.kind == "rel")
    assert max(side.values()) <= SIDE_SPEED_MAX  # the no-side-slip constraint carries no force in these tests


def test_mujoco_runs_meet_the_closed_forms() -> None:
    """Independent of mmlab: MuJoCo's base against the thesis's first-order solutions and momentum balance."""
    p = load_params()
    b = p.base
    force = 1.0 / (2 * b.wheel_radius_right) + 1.0 / (2 * b.wheel_radius_left)
    v_inf = force / b.linear_friction
    trace = MujocoPlant(interop_scenario(get_test("v4_base_forward").scenario())).run()
    t_end = trace.t[-1]
    assert trace.velocity[-1, 0] == pytest.approx(v_inf * (1 - np.exp(-t_end * b.linear_friction / b.mass)), rel=1e-9)
    trace = MujocoPlant(interop_scenario(get_test("v6_base_turn").scenario())).run()
    w_inf = b.track * (1.0 / (2 * b.wheel_radius_right) + 1.0 / (2 * b.wheel_radius_left)) / b.angular_friction
    assert trace.velocity[-1, 1] == pytest.approx(w_inf, rel=1e-6)
    trace = MujocoPlant(interop_scenario(get_test("v9_mm_push_base").scenario())).run()
    assert trace.position[-1, 0] == pytest.approx(1.0 * 0.1 / b.linear_friction, rel=1e-6)  # J / Cv
    trace = MujocoPlant(interop_scenario(get_test("v8_mm_push_arm").scenario())).run()
    assert trace.position[-1, 0] == pytest.approx(3.0 * 0.1 / b.linear_friction, rel=1e-6)


def test_a_wrong_mujoco_model_is_caught() -> None:
    """5 % more forearm mass in MuJoCo only: the swing numbers must move beyond the tolerance."""
    test = get_test("v2_arm_horizontal")
    scenario = interop_scenario(test.scenario())
    right = key_numbers(test, MujocoPlant(scenario).run())
    wrong_params = load_params({**scenario.params, "arm.m3": 1.05 * load_params().arm.m3})
    wrong = key_numbers(test, MujocoPlant(scenario, wrong_params).run())
    rel = [abs(wrong[n] - right[n]) / abs(right[n]) for n in KEY_NUMBERS[test.name]]
    assert max(rel) > 3 * ENGINE_RTOL


def test_interop_rod_radius_moves_no_key_number() -> None:
    """The nine tests run by mmlab with the thesis's rods and with the exports' rods (1 mm)."""
    scenario = interop_scenario(get_test("v1_arm_vertical").scenario())
    a = load_params().arm
    r = a.interop_rod_radius
    upright = np.array([0.0, np.pi / 2, 0.0])
    thesis_M = model_and_tree("arm")[0].mass_matrix(upright)
    interop_M = model_and_tree("arm", scenario.params)[0].mass_matrix(upright)
    # the runs below do carry the change: upright, all three rods lie along the waist axis
    assert interop_M[0, 0] - thesis_M[0, 0] == pytest.approx((a.m1 + a.m2 + a.m3) * r**2 / 2.0, rel=1e-9)
    rows = interop_effect()
    assert len(rows) >= 2 * len(VALIDATION_TESTS)
    assert all(r.passed for r in rows), [r.as_dict() for r in rows if not r.passed]
    assert all(r.difference <= INTEROP_RTOL for r in rows if r.kind == "rel")


def test_closed_loop_ctp_trajectories_agree() -> None:
    result = closed_loop()
    assert result["largest_move_rad"] > 0.5  # the joints really move
    assert result["max_tracking_error_rad"] > 1e-5  # and the discrete loop lags: a nontrivial trajectory
    assert result["max_joint_difference_rad"] <= CLOSED_LOOP_ATOL


def test_the_missing_no_side_slip_constraint_shows_when_driving_and_turning() -> None:
    """The stated limit of the MJCF, run: with a lateral acceleration needed, MuJoCo's base slides sideways."""
    gap = side_slip_gap()
    assert gap["max_side_speed_mps"] > 0.1 and gap["final_position_distance_m"] > 0.1
    assert gap["turn_rate_difference_radps"] < 1e-9  # the yaw axis needs no constraint and agrees


def test_cli_crosscheck_prints_the_table_and_refuses_unknown_engines(capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main

    assert main(["crosscheck", "mujoco", "--only", "v3_arm_elbow_pulse"]) == 0
    out = capsys.readouterr().out
    assert "mmlab vs MuJoCo" in out and "peak_elbow_deflection_rad" in out and " NO" not in out
    with pytest.raises(SystemExit) as exc:
        main(["crosscheck", "bullet"])
    assert exc.value.code == 2 and "'mujoco'" in capsys.readouterr().err

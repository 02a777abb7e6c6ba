"""The compiled kernel's rigid-body algorithms against the pinocchio-backed models.

At random states (arm angles over the full circle, velocities and
accelerations of a few rad/s and rad/s^2, base speeds of a few m/s) the
kernel's RNEA, CRBA and forward dynamics must equal pinocchio's to round-off:

* ``rnea`` = ``inverse_dynamics(q, v, a) - friction(v)`` (M a + C v + G),
* ``mass_matrix`` = ``mass_matrix(q)`` (armature included),
* ``vdot`` = ``forward_dynamics(q, v, u)`` (friction included).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from robot.model import DynamicsModel, load_arm, load_base, load_mobile_manipulator
from sim.kernel.probe import kernel_dynamics

TOL = 1e-11
N_STATES = 25

LOADERS: dict[str, Callable[..., DynamicsModel]] = {
    "arm": load_arm,
    "base": load_base,
    "mobile_manipulator": load_mobile_manipulator,
}
OTHER_ROBOT: dict[str, Any] = {
    "arm.m1": 1.9,
    "arm.m2": 1.7,
    "arm.m3": 0.4,
    "arm.a2": 0.23,
    "arm.armature": [2.0e-3, 1.0e-4, 5.0e-5],
    "arm.friction": [0.1, 0.7, 0.3],
    "arm.mount": [0.05, -0.02, 0.31],
    "base.mass": 20.0,
    "base.yaw_inertia": 0.9,
    "base.wheel_radius_left": 0.1,
    "base.linear_friction": 7.0,
    "gravity": 9.7,
}


def _random_state(model: DynamicsModel, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    n_arm = 3 if model.has_arm else 0
    base_q = rng.uniform([-5.0, -5.0, -np.pi], [5.0, 5.0, np.pi]) if model.has_base else np.zeros(0)
    q = np.concatenate((base_q, rng.uniform(-np.pi, np.pi, n_arm)))
    v = rng.uniform(-3.0, 3.0, model.nv)
    a = rng.uniform(-10.0, 10.0, model.nv)
    u = rng.uniform(-5.0, 5.0, len(model.actuator_names))
    return q, v, a, u


def _assert_close(got: np.ndarray, want: np.ndarray, what: str) -> None:
    scale = max(1.0, float(np.max(np.abs(want))))
    err = float(np.max(np.abs(got - want)))
    assert err <= TOL * scale, f"{what}: kernel differs from pinocchio by {err:.3e} (scale {scale:.3g})"


@pytest.mark.parametrize("overrides", [None, OTHER_ROBOT], ids=["shipped", "other_robot"])
@pytest.mark.parametrize("name", list(LOADERS))
def test_kernel_matches_pinocchio(name: str, overrides: dict[str, Any] | None) -> None:
    model = LOADERS[name](overrides=overrides)
    rng = np.random.default_rng([list(LOADERS).index(name), int(overrides is None)])
    for _ in range(N_STATES):
        q, v, a, u = _random_state(model, rng)
        k = kernel_dynamics(model, q, v, a, u)
        _assert_close(k["rnea"], model.inverse_dynamics(q, v, a) - model.friction(v), f"{name} rnea")
        _assert_close(k["mass_matrix"], model.mass_matrix(q), f"{name} mass matrix")
        _assert_close(k["vdot"], model.forward_dynamics(q, v, u), f"{name} forward dynamics")


def test_kernel_sees_parameter_changes() -> None:
    """The two parameter sets give different dynamics, so the comparison above is not vacuous."""
    shipped, other = load_mobile_manipulator(), load_mobile_manipulator(overrides=OTHER_ROBOT)
    rng = np.random.default_rng(7)
    q, v, a, u = _random_state(shipped, rng)
    k_shipped = kernel_dynamics(shipped, q, v, a, u)
    k_other = kernel_dynamics(other, q, v, a, u)
    assert np.max(np.abs(k_shipped["rnea"] - k_other["rnea"])) > 1e-2
    assert np.max(np.abs(k_shipped["mass_matrix"] - k_other["mass_matrix"])) > 1e-2


def test_kernel_mass_matrix_with_vertical_arm_is_positive_definite() -> None:
    """Arm straight up: the rod model's waist inertia is only the armature."""
    model = load_arm()
    q = np.array([0.3, np.pi / 2.0, 0.0])
    k = kernel_dynamics(model, q, np.zeros(3), np.zeros(3), np.zeros(3))
    assert abs(k["mass_matrix"][0, 0] - model.params.arm.armature[0]) <= 1e-15
    assert np.all(np.linalg.eigvalsh(k["mass_matrix"]) > 0.0)
    gravity_only = k["vdot"]
    assert abs(gravity_only[0]) <= 1e-12

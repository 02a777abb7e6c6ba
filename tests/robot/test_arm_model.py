"""The 3-DOF arm model against the thesis's annex A.2 closed forms and hand physics."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from robot.model import DynamicsModel, load_arm
from tests.support import annex_closed_forms as annex

TOL = 1e-9
N_SAMPLES = 40
NO_ARMATURE = {"arm.armature": [0.0, 0.0, 0.0]}
NO_FRICTION = {"arm.friction": [0.0, 0.0, 0.0]}


def _states(seed: int, n: int = N_SAMPLES) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-np.pi, np.pi, 3), rng.uniform(-4.0, 4.0, 3), rng.uniform(-20.0, 20.0, 3)) for _ in range(n)]


@pytest.fixture(scope="module")
def arm() -> DynamicsModel:
    return load_arm()


@pytest.fixture(scope="module")
def arm_rigid() -> DynamicsModel:
    """The arm without rotor inertia: the annex's M exactly."""
    return load_arm(overrides=NO_ARMATURE)


@pytest.fixture(scope="module")
def k(arm: DynamicsModel) -> annex.ArmConstants:
    return annex.ArmConstants.from_params(arm.params)


def _hand_energy(k: annex.ArmConstants, armature: np.ndarray, q: np.ndarray, qd: np.ndarray) -> float:
    """Kinetic (annex M plus rotor inertia) plus potential energy, mount at z = 0."""
    _, th2, th3 = q
    kinetic = 0.5 * qd @ (annex.mass_matrix(k, q) + np.diag(armature)) @ qd
    z1 = k.d1 / 2.0
    z2 = k.d1 + k.a2 / 2.0 * np.sin(th2)
    z3 = k.d1 + k.a2 * np.sin(th2) + k.a3 / 2.0 * np.sin(th2 + th3)
    return float(kinetic + k.g * (k.m1 * z1 + k.m2 * z2 + k.m3 * z3))


# ----- the annex transcription itself --------------------------------------
def test_annex_transcription_matches_hand_lagrange(k: annex.ArmConstants) -> None:
    for q, qd, _ in _states(1):
        M, cqd, G = annex.lagrange_reference(k, q, qd)
        np.testing.assert_allclose(annex.mass_matrix(k, q), M, rtol=0, atol=1e-13)
        np.testing.assert_allclose(annex.coriolis_vector(k, q, qd), cqd, rtol=0, atol=1e-12)
        np.testing.assert_allclose(annex.gravity_vector(k, q), G, rtol=0, atol=1e-12)


# ----- model vs annex -------------------------------------------------------
def test_mass_matrix_matches_annex(arm_rigid: DynamicsModel, k: annex.ArmConstants) -> None:
    for q, _, _ in _states(2):
        np.testing.assert_allclose(arm_rigid.mass_matrix(q), annex.mass_matrix(k, q), rtol=0, atol=TOL)


def test_mass_matrix_with_armature_is_annex_plus_rotor(arm: DynamicsModel, k: annex.ArmConstants) -> None:
    armature = np.array(arm.params.arm.armature)
    for q, _, _ in _states(3):
        np.testing.assert_allclose(arm.mass_matrix(q), annex.mass_matrix(k, q) + np.diag(armature), rtol=0, atol=TOL)


def test_bias_matches_annex_coriolis_plus_gravity(arm: DynamicsModel, k: annex.ArmConstants) -> None:
    for q, qd, _ in _states(4):
        expected = annex.coriolis_vector(k, q, qd) + annex.gravity_vector(k, q)
        np.testing.assert_allclose(arm.bias(q, qd), expected, rtol=0, atol=TOL)


def test_gravity_matches_annex(arm: DynamicsModel, k: annex.ArmConstants) -> None:
    for q, _, _ in _states(5):
        np.testing.assert_allclose(arm.gravity(q), annex.gravity_vector(k, q), rtol=0, atol=TOL)


def test_friction_matches_annex(arm: DynamicsModel, k: annex.ArmConstants) -> None:
    for _, qd, _ in _states(6):
        np.testing.assert_allclose(arm.friction(qd), annex.friction_vector(k, qd), rtol=0, atol=TOL)
    # distinct coefficients catch a reversed order
    distinct = load_arm(overrides={"arm.friction": [0.1, 0.2, 0.3]})
    kd = annex.ArmConstants.from_params(distinct.params)
    qd = np.array([1.0, -2.0, 3.0])
    np.testing.assert_allclose(distinct.friction(qd), annex.friction_vector(kd, qd), rtol=0, atol=TOL)
    np.testing.assert_allclose(distinct.friction(qd), [0.1, -0.4, 0.9], rtol=0, atol=TOL)


def test_inverse_dynamics_matches_annex(arm: DynamicsModel, k: annex.ArmConstants) -> None:
    armature = np.array(arm.params.arm.armature)
    for q, qd, qdd in _states(7):
        expected = annex.inverse_dynamics(k, q, qd, qdd, armature)
        np.testing.assert_allclose(arm.inverse_dynamics(q, qd, qdd), expected, rtol=0, atol=TOL)


def test_forward_dynamics_matches_annex(arm: DynamicsModel, k: annex.ArmConstants) -> None:
    armature = np.array(arm.params.arm.armature)
    rng = np.random.default_rng(8)
    for q, qd, _ in _states(8):
        tau = rng.uniform(-5.0, 5.0, 3)
        expected = annex.forward_dynamics(k, q, qd, tau, armature)
        np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau), expected, rtol=1e-9, atol=1e-9)


def test_energy_functions_match_hand_forms(arm: DynamicsModel, k: annex.ArmConstants) -> None:
    armature = np.array(arm.params.arm.armature)
    for q, qd, _ in _states(9, 10):
        assert arm.kinetic_energy(q, qd) + arm.potential_energy(q) == pytest.approx(_hand_energy(k, armature, q, qd), abs=TOL)


# ----- structure of M -------------------------------------------------------
@pytest.mark.parametrize(
    "q",
    [
        [0.0, np.pi / 2, 0.0],
        [1.0, -np.pi / 2, 0.0],
        [-2.0, np.pi / 2, 0.0],
        [0.5, np.pi / 2 + 0.3, -0.3],  # forearm vertical too: still on the axis
        [0.0, 0.0, 0.0],
        [0.3, 0.0, np.pi],  # folded back
    ],
)
def test_mass_matrix_symmetric_positive_definite(arm: DynamicsModel, q: list[float]) -> None:
    M = arm.mass_matrix(np.array(q))
    np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-15)
    assert np.linalg.eigvalsh(M).min() > 0.0
    np.linalg.cholesky(M)


def test_mass_matrix_positive_definite_random(arm: DynamicsModel) -> None:
    for q, _, _ in _states(10):
        M = arm.mass_matrix(q)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-15)
        assert np.linalg.eigvalsh(M).min() > 0.0


def test_vertical_arm_waist_inertia_is_the_armature(arm: DynamicsModel, arm_rigid: DynamicsModel) -> None:
    for th2 in (np.pi / 2, -np.pi / 2):
        q = np.array([0.4, th2, 0.0])
        assert arm_rigid.mass_matrix(q)[0, 0] == pytest.approx(0.0, abs=1e-15)
        assert arm.mass_matrix(q)[0, 0] == pytest.approx(arm.params.arm.armature[0], abs=1e-15)


def test_mass_matrix_from_inverse_dynamics_columns(arm: DynamicsModel) -> None:
    zero = np.zeros(3)
    for q, _, _ in _states(11, 15):
        h0 = arm.inverse_dynamics(q, zero, zero)
        columns = [arm.inverse_dynamics(q, zero, e) - h0 for e in np.eye(3)]
        np.testing.assert_allclose(np.column_stack(columns), arm.mass_matrix(q), rtol=0, atol=1e-12)


def test_forward_dynamics_inverts_inverse_dynamics(arm: DynamicsModel) -> None:
    for q, qd, qdd in _states(12):
        tau = arm.inverse_dynamics(q, qd, qdd)
        np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau), qdd, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(arm.inverse_dynamics(q, qd, arm.forward_dynamics(q, qd, tau)), tau, rtol=1e-10, atol=1e-9)


# ----- gravity against hand statics ----------------------------------------
def test_gravity_horizontal_arm_statics(arm: DynamicsModel) -> None:
    a = arm.params.arm
    g = arm.params.gravity
    for th1 in (0.0, 1.3, -2.5):
        G = arm.gravity(np.array([th1, 0.0, 0.0]))
        assert G[0] == pytest.approx(0.0, abs=1e-12)
        assert G[1] == pytest.approx(g * (a.m2 * a.a2 / 2.0 + a.m3 * (a.a2 + a.a3 / 2.0)), abs=1e-12)
        assert G[2] == pytest.approx(g * a.m3 * a.a3 / 2.0, abs=1e-12)


def test_gravity_vertical_arm_is_zero(arm: DynamicsModel) -> None:
    for q in ([0.0, np.pi / 2, 0.0], [0.7, -np.pi / 2, 0.0], [-1.0, np.pi / 2, np.pi]):
        np.testing.assert_allclose(arm.gravity(np.array(q)), np.zeros(3), rtol=0, atol=1e-12)


def test_gravity_forearm_horizontal_statics(arm: DynamicsModel) -> None:
    """th2 + th3 = 0: the forearm's weight acts at a3/2 beyond the elbow."""
    a = arm.params.arm
    g = arm.params.gravity
    for th2 in (0.4, -0.9, 1.2):
        G = arm.gravity(np.array([0.0, th2, -th2]))
        c2 = np.cos(th2)
        assert G[1] == pytest.approx(g * (a.m2 * a.a2 / 2.0 * c2 + a.m3 * (a.a2 * c2 + a.a3 / 2.0)), abs=1e-12)
        assert G[2] == pytest.approx(g * a.m3 * a.a3 / 2.0, abs=1e-12)


def test_gravity_is_gradient_of_potential(arm: DynamicsModel, k: annex.ArmConstants) -> None:
    h = 1e-6
    zero = np.zeros(3)
    armature = np.zeros(3)
    for q, _, _ in _states(13, 10):
        grad = [
            (_hand_energy(k, armature, q + h * e, zero) - _hand_energy(k, armature, q - h * e, zero)) / (2 * h) for e in np.eye(3)
        ]
        np.testing.assert_allclose(arm.gravity(q), grad, rtol=0, atol=1e-8)


# ----- energy ---------------------------------------------------------------
def _integrate(model: DynamicsModel, x0: np.ndarray, t_end: float) -> Any:
    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        q, v = x[:3], x[3:]
        return np.concatenate((model.configuration_rate(q, v), model.forward_dynamics(q, v, np.zeros(3))))

    sol = solve_ivp(rhs, (0.0, t_end), x0, method="DOP853", rtol=1e-10, atol=1e-12, dense_output=True)
    assert sol.success, sol.message
    return sol


def test_energy_conserved_without_friction() -> None:
    model = load_arm(overrides=NO_FRICTION)
    k = annex.ArmConstants.from_params(model.params)
    armature = np.array(model.params.arm.armature)
    x0 = np.array([0.3, 0.4, -0.8, 1.5, -0.5, 2.0])
    sol = _integrate(model, x0, 10.0)
    ts = np.linspace(0.0, 10.0, 401)
    xs = sol.sol(ts)
    energy = np.array([_hand_energy(k, armature, x[:3], x[3:]) for x in xs.T])
    kinetic = np.array([0.5 * x[3:] @ (annex.mass_matrix(k, x[:3]) + np.diag(armature)) @ x[3:] for x in xs.T])
    assert np.ptp(xs[1]) > 1.0  # the shoulder really swings
    drift = np.max(np.abs(energy - energy[0])) / np.max(kinetic)
    assert drift < 1e-6, f"relative energy drift {drift:.3e}"


def test_friction_dissipates_energy(arm: DynamicsModel, k: annex.ArmConstants) -> None:
    armature = np.array(arm.params.arm.armature)
    F = np.diag(arm.friction_coefficients())
    x0 = np.array([0.0, 0.2, 0.5, 2.0, 1.0, -1.0])
    sol = _integrate(arm, x0, 5.0)
    ts = np.linspace(0.0, 5.0, 251)
    xs = sol.sol(ts)
    energy = np.array([_hand_energy(k, armature, x[:3], x[3:]) for x in xs.T])
    assert np.all(np.diff(energy) <= 1e-9), f"energy rises by up to {np.max(np.diff(energy)):.3e} J"
    assert energy[-1] < energy[0] - 0.1
    # dE/dt along the flow, at states on the trajectory, equals -v' F v
    h = 1e-5
    zero = np.zeros(3)
    for x in xs.T[::25]:
        q, v = x[:3], x[3:]
        qd, vd = arm.configuration_rate(q, v), arm.forward_dynamics(q, v, zero)
        dE = (_hand_energy(k, armature, q + h * qd, v + h * vd) - _hand_energy(k, armature, q - h * qd, v - h * vd)) / (2 * h)
        assert dE == pytest.approx(-v @ F @ v, rel=1e-6, abs=1e-8)


def test_torque_power_balance(arm: DynamicsModel, k: annex.ArmConstants) -> None:
    """dE/dt = u' v - v' F v with joint torques applied."""
    armature = np.array(arm.params.arm.armature)
    F = np.diag(arm.friction_coefficients())
    h = 1e-5
    rng = np.random.default_rng(14)
    for q, v, _ in _states(14, 10):
        u = rng.uniform(-3.0, 3.0, 3)
        qd, vd = arm.configuration_rate(q, v), arm.forward_dynamics(q, v, u)
        dE = (_hand_energy(k, armature, q + h * qd, v + h * vd) - _hand_energy(k, armature, q - h * qd, v - h * vd)) / (2 * h)
        assert dE == pytest.approx(u @ v - v @ F @ v, rel=1e-6, abs=1e-7)

"""The mobile manipulator model against its limits, symmetries and balance laws.

The energies and momenta here are computed independently of the model's
mass matrix: from the world poses of the bodies (``body_placements``),
differentiated numerically along ``dq/dt = configuration_rate(q, v)``, and the
thin-rod masses and inertias of the thesis (COM at mid-length, m l^2 / 12
across the rod, 0 along it; link frames with x along the rod for the shoulder
and elbow links, z along the waist axis for the waist link).

Physics of the no-side-slip base: the only horizontal external forces are the
wheel traction and friction along the heading (generalized forces Q_v, Q_w)
and the constraint force along the base's lateral axis, acting at the base
origin O. Hence, with P the total linear momentum and H_O the angular momentum
about the vertical through O::

    d(P . e_x)/dt = Q_v + omega (P . e_y)      (e_x rotates at omega)
    d(H_O . e_z)/dt = Q_w - v (P . e_y)        (O moves at v e_x)

and when everything stays in the base's x-z plane (waist at 0, no yaw) the
constraint force vanishes, so the whole horizontal momentum is conserved: the
system's centre of mass does not move horizontally while the arm falls.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from robot.model import DynamicsModel, load_arm, load_base, load_mobile_manipulator
from robot.model.dynamics import BodyWrench
from robot.params import RobotParams

FRICTIONLESS = {"base.linear_friction": 0.0, "base.angular_friction": 0.0, "arm.friction": [0.0, 0.0, 0.0]}
MASSLESS_ARM = {"arm.m1": 1e-12, "arm.m2": 1e-12, "arm.m3": 1e-12, "arm.armature": [0.0, 0.0, 0.0]}


@dataclass(frozen=True)
class RigidBody:
    name: str
    mass: float
    com: np.ndarray  # in the body frame
    inertia: np.ndarray  # about the COM, body axes


def _bodies(p: RobotParams) -> list[RigidBody]:
    a, b = p.arm, p.base
    return [
        # The base only yaws, so only its yaw inertia Jb enters.
        RigidBody(
            "base_link",
            b.mass,
            np.array([0.0, 0.0, b.chassis_bottom + b.chassis_height / 2.0]),
            np.diag([0.0, 0.0, b.yaw_inertia]),
        ),
        RigidBody("waist_link", a.m1, np.array([0.0, 0.0, a.d1 / 2.0]), np.diag([1.0, 1.0, 0.0]) * a.m1 * a.d1**2 / 12.0),
        RigidBody("shoulder_link", a.m2, np.array([a.a2 / 2.0, 0.0, 0.0]), np.diag([0.0, 1.0, 1.0]) * a.m2 * a.a2**2 / 12.0),
        RigidBody("elbow_link", a.m3, np.array([a.a3 / 2.0, 0.0, 0.0]), np.diag([0.0, 1.0, 1.0]) * a.m3 * a.a3**2 / 12.0),
    ]


@dataclass(frozen=True)
class BodyMotion:
    com: np.ndarray  # world
    com_velocity: np.ndarray
    rotation: np.ndarray
    angular_velocity: np.ndarray  # world


def _motions(model: DynamicsModel, q: np.ndarray, v: np.ndarray, h: float = 1e-4) -> dict[str, BodyMotion]:
    """Body COM positions/velocities and angular velocities by 4th-order central differences along dq/dt."""
    qd = model.configuration_rate(q, v)
    now = model.body_placements(q)
    poses = {s: model.body_placements(q + s * h * qd) for s in (-2, -1, 1, 2)}
    out: dict[str, BodyMotion] = {}
    for body in _bodies(model.params):
        p0, R0 = now[body.name]
        com = {s: poses[s][body.name][0] + poses[s][body.name][1] @ body.com for s in poses}
        rot = {s: poses[s][body.name][1] for s in poses}
        vc = _stencil(com, h)
        W = _stencil(rot, h) @ R0.T
        W = 0.5 * (W - W.T)
        out[body.name] = BodyMotion(p0 + R0 @ body.com, vc, R0, np.array([W[2, 1], W[0, 2], W[1, 0]]))
    return out


def _stencil(values: dict[int, np.ndarray], h: float) -> np.ndarray:
    """d/ds at s = 0 from samples at s = -2h, -h, h, 2h (error O(h^4))."""
    return (8.0 * (values[1] - values[-1]) - (values[2] - values[-2])) / (12.0 * h)


def _flow_derivative(
    f: Callable[[np.ndarray, np.ndarray], object],
    model: DynamicsModel,
    q: np.ndarray,
    v: np.ndarray,
    u: np.ndarray,
    h: float = 1e-3,
) -> np.ndarray:
    """d/dt f(q, v) along the model's flow: directional derivative along (dq/dt, dv/dt)."""
    qd, vd = model.configuration_rate(q, v), model.forward_dynamics(q, v, u)
    samples = {s: np.asarray(f(q + s * h * qd, v + s * h * vd)) for s in (-2, -1, 1, 2)}
    return _stencil(samples, h)


def _energy(model: DynamicsModel, q: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """(kinetic, potential) from the body motions; rotor inertia 1/2 I th_d^2 on the arm joints."""
    g = model.params.gravity
    motions = _motions(model, q, v)
    kinetic = 0.5 * float(np.sum(np.array(model.params.arm.armature) * v[2:] ** 2))
    potential = 0.0
    for body in _bodies(model.params):
        m = motions[body.name]
        I_world = m.rotation @ body.inertia @ m.rotation.T
        kinetic += 0.5 * body.mass * m.com_velocity @ m.com_velocity + 0.5 * m.angular_velocity @ I_world @ m.angular_velocity
        potential += body.mass * g * m.com[2]
    return kinetic, potential


def _momenta(model: DynamicsModel, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, float]:
    """Total linear momentum (world) and angular momentum about the vertical through the base origin."""
    origin = model.body_placements(q)["base_link"][0]
    motions = _motions(model, q, v)
    P = np.zeros(3)
    H = np.zeros(3)
    for body in _bodies(model.params):
        m = motions[body.name]
        P += body.mass * m.com_velocity
        H += body.mass * np.cross(m.com - origin, m.com_velocity) + m.rotation @ body.inertia @ m.rotation.T @ m.angular_velocity
    return P, float(H[2])


def _system_com(model: DynamicsModel, q: np.ndarray) -> np.ndarray:
    poses = model.body_placements(q)
    bodies = _bodies(model.params)
    total = sum(b.mass for b in bodies)
    return sum(b.mass * (poses[b.name][0] + poses[b.name][1] @ b.com) for b in bodies) / total


def _random_states(seed: int, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = np.concatenate((rng.uniform(-3.0, 3.0, 2), rng.uniform(-np.pi, np.pi, 4)))
        v = np.concatenate((rng.uniform(-1.0, 1.0, 2), rng.uniform(-3.0, 3.0, 3)))
        out.append((q, v))
    return out


def _integrate(model: DynamicsModel, x0: np.ndarray, t_end: float, ts: np.ndarray) -> np.ndarray:
    u = np.zeros(5)

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        q, v = x[:6], x[6:]
        return np.concatenate((model.configuration_rate(q, v), model.forward_dynamics(q, v, u)))

    sol = solve_ivp(rhs, (0.0, t_end), x0, method="DOP853", rtol=1e-10, atol=1e-12, t_eval=ts)
    assert sol.success, sol.message
    return sol.y


@pytest.fixture(scope="module")
def mm() -> DynamicsModel:
    return load_mobile_manipulator()


@pytest.fixture(scope="module")
def arm() -> DynamicsModel:
    return load_arm()


# ----- limits -----------------------------------------------------------------
def test_locked_base_reduces_to_arm(mm: DynamicsModel, arm: DynamicsModel) -> None:
    for q, v in _random_states(1, 30):
        th, thd = q[3:], v[2:]
        v_locked = np.concatenate(([0.0, 0.0], thd))
        np.testing.assert_allclose(mm.mass_matrix(q)[2:, 2:], arm.mass_matrix(th), rtol=0, atol=1e-12)
        np.testing.assert_allclose(mm.bias(q, v_locked)[2:], arm.bias(th, thd), rtol=0, atol=1e-12)
        np.testing.assert_allclose(mm.gravity(q)[2:], arm.gravity(th), rtol=0, atol=1e-12)
        np.testing.assert_allclose(mm.friction(v)[2:], arm.friction(thd), rtol=0, atol=1e-15)


def test_gravity_does_no_work_on_the_base(mm: DynamicsModel) -> None:
    for q, _ in _random_states(2, 10):
        np.testing.assert_allclose(mm.gravity(q)[:2], 0.0, rtol=0, atol=1e-12)


def test_massless_arm_reduces_to_base() -> None:
    # Joint friction on massless joints would give them huge accelerations
    # that feed back through the 1e-12 couplings; the limit needs it off.
    light = load_mobile_manipulator(overrides={**MASSLESS_ARM, "arm.friction": [0.0, 0.0, 0.0]})
    base = load_base()
    b = light.params.base
    rng = np.random.default_rng(3)
    for q, v in _random_states(3, 20):
        M = light.mass_matrix(q)
        np.testing.assert_allclose(M[:2, :2], np.diag([b.mass, b.yaw_inertia]), rtol=0, atol=1e-9)
        np.testing.assert_allclose(M[:2, 2:], 0.0, rtol=0, atol=1e-9)
        np.testing.assert_allclose(light.bias(q, v)[:2], 0.0, rtol=0, atol=1e-9)
        u = rng.uniform(-2.0, 2.0, 2)
        vd = light.forward_dynamics(q, v, np.concatenate((u, [0.0, 0.0, 0.0])))
        np.testing.assert_allclose(vd[:2], base.forward_dynamics(q[:3], v[:2], u), rtol=1e-9, atol=1e-9)


# ----- structure --------------------------------------------------------------
def test_total_mass(mm: DynamicsModel) -> None:
    p = mm.params
    total = p.base.mass + p.arm.m1 + p.arm.m2 + p.arm.m3
    for q, _ in _random_states(4, 10):
        assert mm.mass_matrix(q)[0, 0] == pytest.approx(total, abs=1e-12)


@pytest.mark.parametrize("waist", [0.0, np.pi])
def test_arm_in_base_plane_has_no_yaw_or_lateral_coupling(mm: DynamicsModel, waist: float) -> None:
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = np.array([*rng.uniform(-2.0, 2.0, 2), rng.uniform(-np.pi, np.pi), waist, *rng.uniform(-np.pi, np.pi, 2)])
        M = mm.mass_matrix(q)
        np.testing.assert_allclose(M[1, 3:], 0.0, rtol=0, atol=1e-12)
        assert M[0, 1] == pytest.approx(0.0, abs=1e-12)
        assert M[0, 2] == pytest.approx(0.0, abs=1e-12)
        # moving in the plane keeps it in the plane: no yaw or waist force
        v_plane = np.array([rng.uniform(-1.0, 1.0), 0.0, 0.0, *rng.uniform(-3.0, 3.0, 2)])
        np.testing.assert_allclose(mm.bias(q, v_plane)[1:3], 0.0, rtol=0, atol=1e-12)


def test_arm_on_the_yaw_axis_has_no_yaw_shoulder_coupling(mm: DynamicsModel) -> None:
    """The mount is on the base's vertical axis, so the arm's plane contains it at any waist angle."""
    assert mm.params.arm.mount[:2] == [0.0, 0.0]
    for q, _ in _random_states(6, 10):
        np.testing.assert_allclose(mm.mass_matrix(q)[1, 3:], 0.0, rtol=0, atol=1e-12)


def test_mass_matrix_symmetric_positive_definite(mm: DynamicsModel) -> None:
    vertical = [np.array([0.0, 0.0, 0.0, 0.3, np.pi / 2, 0.0]), np.array([1.0, 2.0, 0.5, -1.0, -np.pi / 2, 0.0])]
    for q in vertical + [q for q, _ in _random_states(7, 10)]:
        M = mm.mass_matrix(q)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-14)
        np.linalg.cholesky(M)


def test_kinetic_energy_matches_body_motions(mm: DynamicsModel) -> None:
    for q, v in _random_states(8, 10):
        kinetic, potential = _energy(mm, q, v)
        assert mm.kinetic_energy(q, v) == pytest.approx(kinetic, rel=1e-8, abs=1e-9)
        assert mm.potential_energy(q) == pytest.approx(potential, rel=1e-12, abs=1e-12)


# ----- external forces -----------------------------------------------------
def test_force_along_heading_on_base(mm: DynamicsModel) -> None:
    for q, _ in _random_states(9, 10):
        phi = q[2]
        heading = BodyWrench(force=(np.cos(phi), np.sin(phi), 0.0))
        np.testing.assert_allclose(mm.generalized_force(q, "base_link", heading), [1.0, 0.0, 0.0, 0.0, 0.0], rtol=0, atol=1e-12)
        # a lateral force at a point ahead of the origin only turns the base
        lateral = BodyWrench(force=(-np.sin(phi), np.cos(phi), 0.0), point=(0.2, 0.0, 0.1))
        np.testing.assert_allclose(mm.generalized_force(q, "base_link", lateral), [0.0, 0.2, 0.0, 0.0, 0.0], rtol=0, atol=1e-12)
        vertical = BodyWrench(force=(0.0, 0.0, -5.0), point=(0.1, 0.1, 0.0))
        np.testing.assert_allclose(mm.generalized_force(q, "base_link", vertical), 0.0, rtol=0, atol=1e-12)


def test_generalized_force_is_virtual_work(mm: DynamicsModel) -> None:
    """Q_j = F . dp/dv_j + tau . dw/dv_j, the point's motion found from body poses."""
    rng = np.random.default_rng(10)
    h = 1e-6
    for q, _ in _random_states(10, 8):
        for body in ("shoulder_link", "elbow_link", "tool_link"):
            force, torque, point = rng.uniform(-3.0, 3.0, 3), rng.uniform(-1.0, 1.0, 3), rng.uniform(-0.1, 0.1, 3)
            expected = np.zeros(5)
            _, R0 = mm.body_placements(q)[body]
            for j, e in enumerate(np.eye(5)):
                dq = mm.configuration_rate(q, e)
                pa, Ra = mm.body_placements(q + h * dq)[body]
                pb, Rb = mm.body_placements(q - h * dq)[body]
                dp = ((pa + Ra @ point) - (pb + Rb @ point)) / (2.0 * h)
                W = (Ra - Rb) / (2.0 * h) @ R0.T
                dw = np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2.0
                expected[j] = force @ dp + torque @ dw
            got = mm.generalized_force(q, body, BodyWrench(force=tuple(force), torque=tuple(torque), point=tuple(point)))
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-8)


# ----- balance laws ---------------------------------------------------------
def test_momentum_balance_along_heading_and_about_base_axis() -> None:
    """At arbitrary states, torques and friction (see module docstring)."""
    model = load_mobile_manipulator()
    Fc = model.friction_coefficients()
    B = model.input_matrix()

    def heading_momentum_and_spin(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        P, H = _momenta(model, q, v)
        return np.array([P @ np.array([np.cos(q[2]), np.sin(q[2]), 0.0]), H])

    rng = np.random.default_rng(11)
    for q, v in _random_states(11, 8):
        q[:2] = 0.0  # the laws are translation invariant; near the origin the differences lose fewer digits
        u = rng.uniform(-2.0, 2.0, 5)
        P, _ = _momenta(model, q, v)
        p_lateral = P @ np.array([-np.sin(q[2]), np.cos(q[2]), 0.0])
        Q = B @ u - Fc * v
        d_px, d_hz = _flow_derivative(heading_momentum_and_spin, model, q, v, u)
        assert d_px == pytest.approx(Q[0] + v[1] * p_lateral, abs=1e-7)
        assert d_hz == pytest.approx(Q[1] - v[0] * p_lateral, abs=1e-7)


def test_falling_arm_in_base_plane_keeps_system_com_still() -> None:
    """Thesis test 7 without friction: the base moves opposite to the arm's horizontal COM motion."""
    model = load_mobile_manipulator(overrides=FRICTIONLESS)
    phi0 = 0.6
    x0 = np.array([0.3, -0.1, phi0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    ts = np.linspace(0.0, 3.0, 61)
    xs = _integrate(model, x0, 3.0, ts)
    com0 = _system_com(model, x0[:6])
    heading = np.array([np.cos(phi0), np.sin(phi0)])
    base_shift = []
    for x in xs.T:
        q, v = x[:6], x[6:]
        np.testing.assert_allclose(_system_com(model, q)[:2], com0[:2], rtol=0, atol=1e-11)
        P, _ = _momenta(model, q, v)
        np.testing.assert_allclose(P[:2], 0.0, rtol=0, atol=1e-8)  # arm momenta reach ~20 kg*m/s
        base_shift.append((q[:2] - x0[:2]) @ heading)
        lateral = (q[:2] - x0[:2]) @ np.array([-heading[1], heading[0]])
        assert lateral == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(xs[2], phi0, rtol=0, atol=1e-12)  # no yaw
    np.testing.assert_allclose(xs[3], 0.0, rtol=0, atol=1e-12)  # waist still
    np.testing.assert_allclose(xs[7], 0.0, rtol=0, atol=1e-12)
    assert np.min(xs[4]) < -1.0  # the arm really falls
    assert max(base_shift) > 0.01  # the arm's COM swings back, the base forward


def test_energy_conserved_without_friction() -> None:
    model = load_mobile_manipulator(overrides=FRICTIONLESS)
    x0 = np.array([0.1, -0.2, 0.3, 0.5, 0.6, -0.9, 0.2, 0.5, 1.0, -0.7, 1.2])
    ts = np.linspace(0.0, 10.0, 201)
    xs = _integrate(model, x0, 10.0, ts)
    parts = np.array([_energy(model, x[:6], x[6:]) for x in xs.T])
    total = parts.sum(axis=1)
    drift = np.max(np.abs(total - total[0])) / np.max(parts[:, 0])
    assert np.ptp(xs[4]) > 1.0 and np.ptp(xs[2]) > 0.1  # arm swings, base turns
    assert drift < 1e-6, f"relative energy drift {drift:.3e}"


def test_friction_power_balance() -> None:
    """dE/dt = (B u)' v - v' F v at random states (E from the body motions)."""
    model = load_mobile_manipulator()
    Fc = model.friction_coefficients()
    B = model.input_matrix()
    rng = np.random.default_rng(12)
    for q, v in _random_states(12, 6):
        q[:2] = 0.0  # see test_momentum_balance_along_heading_and_about_base_axis
        u = rng.uniform(-2.0, 2.0, 5)
        dE = _flow_derivative(lambda q_, v_: sum(_energy(model, q_, v_)), model, q, v, u)
        assert float(dE) == pytest.approx((B @ u) @ v - Fc @ v**2, abs=1e-7)

"""The base model against the thesis's eqs. 2.13-2.14 and their analytic solutions.

Written out independently::

    Jb phi_dd + Cw phi_d = L/(2 Rr) tau_r - L/(2 Rl) tau_l
    mb v_d    + Cv v     = tau_r/(2 Rr) + tau_l/(2 Rl)
    x_d = v cos(phi),  y_d = v sin(phi)

With constant torques both are first-order lags: v(t) = v_inf (1 - exp(-t Cv/mb)),
v_inf = (1/(2 Rr) tau_r + 1/(2 Rl) tau_l) / Cv, and likewise for omega with Jb, Cw.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from robot.model import DynamicsModel, load_base
from robot.params import RobotParams, load_params

UNEQUAL_WHEELS = {"base.wheel_radius_right": 0.10, "base.wheel_radius_left": 0.125}


def _thesis_accelerations(p: RobotParams, v: np.ndarray, u: np.ndarray) -> np.ndarray:
    b = p.base
    tau_r, tau_l = u
    lin, ang = v
    v_d = (tau_r / (2.0 * b.wheel_radius_right) + tau_l / (2.0 * b.wheel_radius_left) - b.linear_friction * lin) / b.mass
    w_d = (
        b.track / (2.0 * b.wheel_radius_right) * tau_r - b.track / (2.0 * b.wheel_radius_left) * tau_l - b.angular_friction * ang
    ) / b.yaw_inertia
    return np.array([v_d, w_d])


def _terminal(p: RobotParams, u: tuple[float, float]) -> tuple[float, float]:
    b = p.base
    tau_r, tau_l = u
    v_inf = (tau_r / (2.0 * b.wheel_radius_right) + tau_l / (2.0 * b.wheel_radius_left)) / b.linear_friction
    w_inf = (b.track / (2.0 * b.wheel_radius_right) * tau_r - b.track / (2.0 * b.wheel_radius_left) * tau_l) / b.angular_friction
    return v_inf, w_inf


def _lag(x_inf: float, rate: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First-order lag from rest: value and its integral."""
    value = x_inf * (1.0 - np.exp(-rate * t))
    integral = x_inf * (t - (1.0 - np.exp(-rate * t)) / rate)
    return value, integral


def _simulate(model: DynamicsModel, x0: np.ndarray, u: tuple[float, float], t_end: float, ts: np.ndarray) -> np.ndarray:
    u_arr = np.array(u, dtype=float)

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        q, v = x[:3], x[3:]
        return np.concatenate((model.configuration_rate(q, v), model.forward_dynamics(q, v, u_arr)))

    sol = solve_ivp(rhs, (0.0, t_end), x0, method="DOP853", rtol=1e-11, atol=1e-12, t_eval=ts)
    assert sol.success, sol.message
    return sol.y


@pytest.fixture(scope="module")
def base() -> DynamicsModel:
    return load_base()


@pytest.mark.parametrize("overrides", [None, UNEQUAL_WHEELS])
def test_forward_dynamics_is_thesis_eqs_2_13_2_14(overrides: dict[str, float] | None) -> None:
    model = load_base(overrides=overrides)
    p = load_params(overrides)
    rng = np.random.default_rng(1)
    for _ in range(30):
        q = np.array([*rng.uniform(-5.0, 5.0, 2), rng.uniform(-np.pi, np.pi)])
        v = rng.uniform(-2.0, 2.0, 2)
        u = rng.uniform(-3.0, 3.0, 2)
        np.testing.assert_allclose(model.forward_dynamics(q, v, u), _thesis_accelerations(p, v, u), rtol=1e-12, atol=1e-12)


def test_mass_matrix_bias_input(base: DynamicsModel) -> None:
    b = load_params().base
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = np.array([*rng.uniform(-5.0, 5.0, 2), rng.uniform(-np.pi, np.pi)])
        v = rng.uniform(-2.0, 2.0, 2)
        np.testing.assert_allclose(base.mass_matrix(q), np.diag([b.mass, b.yaw_inertia]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(base.bias(q, v), np.zeros(2), rtol=0, atol=1e-12)
        np.testing.assert_allclose(base.gravity(q), np.zeros(2), rtol=0, atol=1e-12)
        np.testing.assert_allclose(base.friction(v), [b.linear_friction * v[0], b.angular_friction * v[1]], rtol=0, atol=1e-12)
    B = np.array(
        [
            [1.0 / (2.0 * b.wheel_radius_right), 1.0 / (2.0 * b.wheel_radius_left)],
            [b.track / (2.0 * b.wheel_radius_right), -b.track / (2.0 * b.wheel_radius_left)],
        ]
    )
    np.testing.assert_allclose(base.input_matrix(), B, rtol=0, atol=1e-15)


def test_yaw_inertia_is_the_documented_box() -> None:
    b = load_params().base
    assert b.yaw_inertia == pytest.approx(b.mass * (b.length**2 + b.width**2) / 12.0, rel=1e-6)


def test_terminal_speeds_by_hand() -> None:
    """The yaml's own numbers worked by hand: 1/(2*0.111)*2/12 and 0.381/(2*0.111)*2/1.4."""
    v_inf, _ = _terminal(load_params(), (1.0, 1.0))
    _, w_inf = _terminal(load_params(), (1.0, -1.0))
    assert v_inf == pytest.approx((2.0 / (2.0 * 0.111)) / 12.0, rel=1e-12)
    assert v_inf == pytest.approx(0.75075, abs=1e-5)
    assert w_inf == pytest.approx((2.0 * 0.381 / (2.0 * 0.111)) / 1.4, rel=1e-12)
    assert w_inf == pytest.approx(2.45174, abs=1e-5)


def test_forward_drive_first_order_response(base: DynamicsModel) -> None:
    """Thesis test 4: +1/+1 N*m, speed rises to v_inf along the heading; no turning."""
    p = load_params()
    b = p.base
    v_inf, w_inf = _terminal(p, (1.0, 1.0))
    assert w_inf == 0.0
    ts = np.linspace(0.0, 10.0, 101)
    phi0 = 0.3
    y = _simulate(base, np.array([0.0, 0.0, phi0, 0.0, 0.0]), (1.0, 1.0), 10.0, ts)
    v_exact, s_exact = _lag(v_inf, b.linear_friction / b.mass, ts)
    np.testing.assert_allclose(y[3], v_exact, rtol=0, atol=1e-9)
    np.testing.assert_allclose(y[4], 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y[2], phi0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y[0], s_exact * np.cos(phi0), rtol=0, atol=1e-8)
    np.testing.assert_allclose(y[1], s_exact * np.sin(phi0), rtol=0, atol=1e-8)
    assert y[3, -1] == pytest.approx(v_inf, rel=1e-4)


def test_turn_in_place_first_order_response(base: DynamicsModel) -> None:
    """Thesis test 6: +1/-1 N*m at heading pi/4 turns in place toward omega_inf."""
    p = load_params()
    b = p.base
    v_inf, w_inf = _terminal(p, (1.0, -1.0))
    assert v_inf == 0.0
    ts = np.linspace(0.0, 5.0, 51)
    y = _simulate(base, np.array([0.2, -0.1, np.pi / 4, 0.0, 0.0]), (1.0, -1.0), 5.0, ts)
    w_exact, turned = _lag(w_inf, b.angular_friction / b.yaw_inertia, ts)
    np.testing.assert_allclose(y[4], w_exact, rtol=0, atol=1e-9)
    np.testing.assert_allclose(y[2], np.pi / 4 + turned, rtol=0, atol=1e-8)
    np.testing.assert_allclose(y[3], 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y[0], 0.2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y[1], -0.1, rtol=0, atol=1e-12)
    assert y[4, -1] == pytest.approx(w_inf, rel=1e-4)


def test_reverse_along_heading_line(base: DynamicsModel) -> None:
    """Thesis test 5: -1/-1 N*m at heading pi/4 moves backwards along the pi/4 line."""
    p = load_params()
    b = p.base
    v_inf, _ = _terminal(p, (-1.0, -1.0))
    assert v_inf < 0.0
    ts = np.linspace(0.5, 8.0, 16)
    y = _simulate(base, np.array([0.0, 0.0, np.pi / 4, 0.0, 0.0]), (-1.0, -1.0), 8.0, ts)
    assert np.all(y[0] < 0.0)
    np.testing.assert_allclose(y[1] / y[0], 1.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(y[2], np.pi / 4, rtol=0, atol=1e-12)
    _, s_exact = _lag(v_inf, b.linear_friction / b.mass, ts)
    np.testing.assert_allclose(np.hypot(y[0], y[1]), -s_exact, rtol=0, atol=1e-8)


def test_unequal_wheels_terminal_speeds() -> None:
    """Rr != Rl: equal torques also turn the base; both lags settle to the formulas."""
    model = load_base(overrides=UNEQUAL_WHEELS)
    p = load_params(UNEQUAL_WHEELS)
    v_inf, w_inf = _terminal(p, (1.0, 1.0))
    assert w_inf > 0.0  # the smaller right wheel pushes harder
    y = _simulate(model, np.zeros(5), (1.0, 1.0), 20.0, np.array([20.0]))
    assert y[3, -1] == pytest.approx(v_inf, rel=1e-6)
    assert y[4, -1] == pytest.approx(w_inf, rel=1e-6)


def test_configuration_rate_is_unicycle(base: DynamicsModel) -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = np.array([*rng.uniform(-5.0, 5.0, 2), rng.uniform(-4.0, 4.0)])
        v = rng.uniform(-2.0, 2.0, 2)
        expected = [v[0] * np.cos(q[2]), v[0] * np.sin(q[2]), v[1]]
        np.testing.assert_allclose(base.configuration_rate(q, v), expected, rtol=0, atol=1e-15)


def test_body_pose_follows_q(base: DynamicsModel) -> None:
    q = np.array([1.5, -0.7, 2.2])
    position, rotation = base.body_placements(q)["base_link"]
    np.testing.assert_allclose(position, [1.5, -0.7, 0.0], rtol=0, atol=1e-15)
    c, s = np.cos(2.2), np.sin(2.2)
    np.testing.assert_allclose(rotation, [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], rtol=0, atol=1e-15)


def test_energy_balance(base: DynamicsModel) -> None:
    """d/dt (mb v^2/2 + Jb w^2/2) = (B u)' v - Cv v^2 - Cw w^2."""
    b = load_params().base
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        v = rng.uniform(-2.0, 2.0, 2)
        u = rng.uniform(-3.0, 3.0, 2)
        vd = base.forward_dynamics(q, v, u)
        power = b.mass * v[0] * vd[0] + b.yaw_inertia * v[1] * vd[1]
        expected = (base.input_matrix() @ u) @ v - b.linear_friction * v[0] ** 2 - b.angular_friction * v[1] ** 2
        assert power == pytest.approx(expected, rel=1e-12, abs=1e-12)
        assert base.kinetic_energy(q, v) == pytest.approx(0.5 * b.mass * v[0] ** 2 + 0.5 * b.yaw_inertia * v[1] ** 2, rel=1e-12)

"""Compiled plant of the skid-steer base with wheel slip (:mod:`robot.model.slip_base`, :mod:`robot.model.slip_wheels`).

The packed tree has ``has_base = 2``: velocities ``[v, omega, arm..., v_lat]``
(the lateral velocity last, so the first ``nv - 1`` entries line up with the
control axes and the no-slip model), and after the locked-axis mask a tyre
block ``[mu, v_eps, n, x (n), y (n), N (n), wheels, J, Rr, Rl, L]`` (see
:func:`pack_slip_tree`; ``wheels`` = 1 for the longitudinal option).

Plant state ``y = [p (n), v (n), x, y, v_lat]`` with ``n = nv - 1`` axes: the
no-slip layout, with the lateral velocity appended, so the closed loops of
:mod:`sim.kernel.discrete_loop` and :mod:`sim.kernel.continuous` (controller, sensors, recording) run on it unchanged.
With wheel spin (:mod:`robot.model.slip_wheels`) the state ends with the
wheel speeds ``[w_r, w_l]`` (rad/s); the applied generalized forces of the
base rows (the thesis's ``B u``) are turned back into the two wheel torques,
which drive the wheels, and the chassis is moved by the contact forces only.

Stiffness: the friction law ``-mu N tanh(v_lat / v_eps)`` has the slope
``mu N / v_eps``; with the parameter file's v_eps the sliding modes have
time constants near 2 ms, which the discrete loop's RK4 at 1 kHz resolves
(h |lambda| ~ 0.5-0.7, stable below 2.78): the regularisation, not the
integrator, keeps the law non-stiff. The continuous Radau loop integrates it
implicitly as well (Newton to convergence). The wheel-spin mode is stiffer
(about 2e3 1/s for the whole robot): the discrete loop's RK4 takes the
sub-steps :func:`sim.build.plant_substeps` asks for, the continuous loops
are implicit in it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.kernel.dynamics import (
    BODY,
    G_A,
    G_Q,
    G_RHS,
    G_TAU,
    G_TD,
    G_U,
    G_V,
    G_X,
    H_NB,
    H_NV,
    HEADER,
    INNER,
    held_accelerations,
    kinematics,
    rnea,
    ws_layout,
)


def tyre_block_offset(nb: int, nv: int) -> int:
    """Where the tyre block starts in a packed slip tree."""
    return HEADER + BODY * (nb + 1) + 3 * nv


def pack_slip_tree(packed: np.ndarray, mu: float, v_eps: float, contacts: np.ndarray, loads: np.ndarray,
                   wheel_inertia: float = 0.0, radii: tuple[float, float] = (1.0, 1.0), track: float = 1.0) -> np.ndarray:
    """A packed slip tree (``has_base = 2``, one more velocity) followed by its tyre block.

    ``packed``: the kernel tree of the ``has_base = 2`` layout (see
    :func:`sim.build.plant_model_and_tree`); ``contacts`` (n, 2) m in the base
    frame (``y < 0``: a right wheel); ``loads`` (n,) N. ``wheel_inertia`` > 0
    (kg*m^2 per side) turns on wheel spin, with the wheel radii (right, left)
    and the track (m) that decode the thesis's B.
    """
    n = contacts.shape[0]
    wheels = [1.0 if wheel_inertia > 0.0 else 0.0, wheel_inertia, radii[0], radii[1], track]
    block = np.concatenate(([mu, v_eps, n], contacts[:, 0], contacts[:, 1], loads, wheels))
    return np.concatenate((packed, block))


@njit(**INNER)
def _lateral_tyres(tree: np.ndarray, ws: np.ndarray, o_t: int, o_v: int, o_rhs: int, n: int) -> None:
    """Rolling wheels: lateral forces ``-mu N tanh(v_lat_i / v_eps)`` into the yaw and lateral rows."""
    mu, v_eps, nc = tree[o_t], tree[o_t + 1], int(tree[o_t + 2])
    wz, vy = ws[o_v + 1], ws[o_v + n]
    for c in range(nc):
        x = tree[o_t + 3 + c]
        f = -mu * tree[o_t + 3 + 2 * nc + c] * np.tanh((vy + wz * x) / v_eps)
        ws[o_rhs + n] += f
        ws[o_rhs + 1] += x * f


@njit(**INNER)
def _spinning_tyres(tree: np.ndarray, ws: np.ndarray, o_t: int, o_v: int, o_rhs: int, o_u: int, n: int,
                    w_r: float, w_l: float) -> tuple[float, float]:
    """Wheel spin: friction-circle contact forces into the chassis rows; returns the wheels' accelerations.

    The base rows of the applied forces (``B u``, thesis eq. 2.15; kept off
    the chassis by the caller) are decoded into the wheel torques
    ``tau_r = Rr (F + T/L)``, ``tau_l = Rl (F - T/L)``.
    """
    mu, v_eps, nc = tree[o_t], tree[o_t + 1], int(tree[o_t + 2])
    o_w = o_t + 3 + 3 * nc
    inertia, r_r, r_l, track = tree[o_w + 1], tree[o_w + 2], tree[o_w + 3], tree[o_w + 4]
    force, torque = ws[o_u], ws[o_u + 1]
    vx, wz, vy = ws[o_v], ws[o_v + 1], ws[o_v + n]
    pull_r = 0.0
    pull_l = 0.0
    for c in range(nc):
        x, y, load = tree[o_t + 3 + c], tree[o_t + 3 + nc + c], tree[o_t + 3 + 2 * nc + c]
        right = y < 0.0
        sx = vx - wz * y - (r_r * w_r if right else r_l * w_l)
        sy = vy + wz * x
        speed = np.sqrt(sx * sx + sy * sy)
        k = mu * load * (np.tanh(speed / v_eps) / speed if speed > 1e-9 * v_eps else 1.0 / v_eps)
        fx, fy = -k * sx, -k * sy
        ws[o_rhs] += fx
        ws[o_rhs + n] += fy
        ws[o_rhs + 1] += x * fy - y * fx
        if right:
            pull_r += fx
        else:
            pull_l += fx
    tau_r = r_r * (force + torque / track)
    tau_l = r_l * (force - torque / track)
    return (tau_r - r_r * pull_r) / inertia, (tau_l - r_l * pull_l) / inertia


@njit(**INNER)
def slip_plant_rate(tree: np.ndarray, ws: np.ndarray) -> bool:
    """Rate of the slipping plant: workspace y block -> dy block (False if M is not SPD).

    Same inputs as :func:`sim.kernel.plant.plant_rate` (applied generalized
    forces in row G_U, disturbances in the fext block and row G_TD), plus the
    tyre forces at the contacts (lateral only, or the friction circle of
    spinning wheels).
    """
    nb, nv = int(tree[H_NB]), int(tree[H_NV])
    n = nv - 1
    _, _, _, _, _, _, _, o_gen, _, o_y, o_dy, _ = ws_layout(nb, nv)
    o_fric = HEADER + BODY * (nb + 1) + nv
    o_t = o_fric + 2 * nv
    o_q = o_gen + G_Q * nv
    for i in range(nb):
        ws[o_q + i] = ws[o_y + 2 + i]
    kinematics(tree, ws)
    o_v = o_gen + G_V * nv
    o_a = o_gen + G_A * nv
    for i in range(n):
        ws[o_v + i] = ws[o_y + n + i]
    ws[o_v + n] = ws[o_y + 2 * n + 2]
    for i in range(nv):
        ws[o_a + i] = 0.0
    rnea(tree, ws, 1.0)
    o_h = o_gen + G_TAU * nv
    o_td = o_gen + G_TD * nv
    o_rhs = o_gen + G_RHS * nv
    o_u = o_gen + G_U * nv
    spins = tree[o_t + 3 + 3 * int(tree[o_t + 2])] > 0.5
    for i in range(nv):
        applied = 0.0 if spins and i < 2 else ws[o_u + i]  # spinning wheels: the motors drive the wheels
        ws[o_rhs + i] = applied + ws[o_td + i] - ws[o_h + i] - tree[o_fric + i] * ws[o_v + i]
    wr_dot = 0.0
    wl_dot = 0.0
    if spins:
        wr_dot, wl_dot = _spinning_tyres(tree, ws, o_t, o_v, o_rhs, o_u, n, ws[o_y + 2 * n + 3],
                                         ws[o_y + 2 * n + 4])
    else:
        _lateral_tyres(tree, ws, o_t, o_v, o_rhs, n)
    ok = held_accelerations(tree, ws)
    o_x = o_gen + G_X * nv
    for i in range(n):
        ws[o_dy + i] = ws[o_v + i]
        ws[o_dy + n + i] = ws[o_x + i]
    phi = ws[o_y + 1]
    c, s = np.cos(phi), np.sin(phi)
    vx, vy = ws[o_v], ws[o_v + n]
    ws[o_dy + 2 * n] = vx * c - vy * s
    ws[o_dy + 2 * n + 1] = vx * s + vy * c
    ws[o_dy + 2 * n + 2] = ws[o_x + n]
    if spins:
        ws[o_dy + 2 * n + 3] = wr_dot
        ws[o_dy + 2 * n + 4] = wl_dot
    return ok


@njit(cache=True)
def slip_rate(tree: np.ndarray, ws: np.ndarray, y: np.ndarray, tau: np.ndarray, dy: np.ndarray) -> bool:
    """Array-in, array-out :func:`slip_plant_rate` (tests, tools): applied generalized forces ``tau`` (nv - 1);
    ``y`` with the wheel speeds at its end when the tree spins its wheels."""
    nb, nv = int(tree[H_NB]), int(tree[H_NV])
    _, _, _, o_fext, _, _, _, o_gen, _, o_y, o_dy, _ = ws_layout(nb, nv)
    for i in range(nv):
        ws[o_gen + G_U * nv + i] = tau[i] if i < nv - 1 else 0.0
        ws[o_gen + G_TD * nv + i] = 0.0
    for i in range(6 * (nb + 1)):
        ws[o_fext + i] = 0.0
    for i in range(y.shape[0]):
        ws[o_y + i] = y[i]
    ok = slip_plant_rate(tree, ws)
    for i in range(y.shape[0]):
        dy[i] = ws[o_dy + i]
    return ok

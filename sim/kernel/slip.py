"""Compiled plant of the skid-steer base with lateral wheel slip (:mod:`robot.model.slip_base`).

The packed tree has ``has_base = 2``: velocities ``[v, omega, arm..., v_lat]``
(the lateral velocity last, so the first ``nv - 1`` entries line up with the
control axes and the no-slip model), and after the locked-axis mask a tyre
block ``[mu, v_eps, n, x (n), y (n), N (n)]`` (see :func:`pack_slip_tree`).

Plant state ``y = [p (n), v (n), x, y, v_lat]`` with ``n = nv - 1`` axes: the
no-slip layout, with the lateral velocity appended, so the closed loops of
:mod:`sim.kernel.loop` (controller, sensors, recording) run on it unchanged.

Stiffness: the friction law ``-mu N tanh(v_lat / v_eps)`` has the slope
``mu N / v_eps``; with the parameter file's v_eps the sliding modes have
time constants near 2 ms, which the discrete loop's RK4 at 1 kHz resolves
(h |lambda| ~ 0.5-0.7, stable below 2.78): the regularisation, not the
integrator, keeps the law non-stiff. The continuous Radau loop integrates it
implicitly as well (Newton to convergence).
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
    cholesky_solve,
    crba,
    kinematics,
    rnea,
    ws_layout,
)


def tyre_block_offset(nb: int, nv: int) -> int:
    """Where the tyre block starts in a packed slip tree."""
    return HEADER + BODY * (nb + 1) + 3 * nv


def pack_slip_tree(packed: np.ndarray, mu: float, v_eps: float, contacts: np.ndarray, loads: np.ndarray) -> np.ndarray:
    """A packed slip tree (``has_base = 2``, one more velocity) followed by its tyre block.

    ``packed``: the kernel tree of the ``has_base = 2`` layout (see
    :func:`sim.build.slip_plant_tree`); ``contacts`` (n, 2) m in the base
    frame; ``loads`` (n,) N.
    """
    n = contacts.shape[0]
    block = np.concatenate(([mu, v_eps, n], contacts[:, 0], contacts[:, 1], loads))
    return np.concatenate((packed, block))


@njit(**INNER)
def slip_plant_rate(tree: np.ndarray, ws: np.ndarray) -> bool:
    """Rate of the slipping plant: workspace y block -> dy block (False if M is not SPD).

    Same inputs as :func:`sim.kernel.loop.plant_rate` (applied generalized
    forces in row G_U, disturbances in the fext block and row G_TD), plus the
    lateral tyre forces at the contacts.
    """
    nb, nv = int(tree[H_NB]), int(tree[H_NV])
    n = nv - 1
    _, _, _, _, _, o_M, _, o_gen, _, o_y, o_dy, _ = ws_layout(nb, nv)
    o_fric = HEADER + BODY * (nb + 1) + nv
    o_lock = o_fric + nv
    o_t = o_lock + nv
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
    for i in range(nv):
        ws[o_rhs + i] = ws[o_u + i] + ws[o_td + i] - ws[o_h + i] - tree[o_fric + i] * ws[o_v + i]
    mu, v_eps, nc = tree[o_t], tree[o_t + 1], int(tree[o_t + 2])
    wz, vy = ws[o_v + 1], ws[o_v + n]
    for c in range(nc):
        x = tree[o_t + 3 + c]
        f = -mu * tree[o_t + 3 + 2 * nc + c] * np.tanh((vy + wz * x) / v_eps)
        ws[o_rhs + n] += f
        ws[o_rhs + 1] += x * f
    crba(tree, ws)
    for i in range(nv):
        if tree[o_lock + i] > 0.5:  # held still, as in plant_rate
            for j in range(nv):
                ws[o_M + i * nv + j] = 0.0
                ws[o_M + j * nv + i] = 0.0
            ws[o_M + i * nv + i] = 1.0
            ws[o_rhs + i] = 0.0
    ok = cholesky_solve(tree, ws)
    o_x = o_gen + G_X * nv
    for i in range(n):
        ws[o_dy + i] = ws[o_v + i]
        ws[o_dy + n + i] = ws[o_x + i]
    phi = ws[o_y + 1]
    c, s = np.cos(phi), np.sin(phi)
    vx = ws[o_v]
    ws[o_dy + 2 * n] = vx * c - vy * s
    ws[o_dy + 2 * n + 1] = vx * s + vy * c
    ws[o_dy + 2 * n + 2] = ws[o_x + n]
    return ok


@njit(cache=True)
def slip_rate(tree: np.ndarray, ws: np.ndarray, y: np.ndarray, tau: np.ndarray, dy: np.ndarray) -> bool:
    """Array-in, array-out :func:`slip_plant_rate` (tests, tools): applied generalized forces ``tau`` (nv - 1)."""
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

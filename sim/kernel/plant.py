"""The plant's state rate ``dy/dt`` on its packed tree: the closed forms where they apply (no held axis, no
external wrench), the no-slip trees of :data:`sim.kernel.dynamics.SHAPES` by code of their own, any other
tree by the general recursions, the slipping base by :mod:`sim.kernel.slip`; and the disturbance inputs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.kernel.closed_form_generated import (
    arm_bias_and_mass,
    arm_sparse_bias_and_mass,
    is_arm,
    is_arm_sparse,
    is_mm,
    is_mm_sparse,
    mm_bias_and_mass,
    mm_sparse_bias_and_mass,
)
from sim.kernel.control_law import closed_inverse_dynamics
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
    H_HAS_BASE,
    H_NB,
    H_NV,
    HEADER,
    INLINE,
    INNER,
    held_accelerations_n,
    kinematics,
    kinematics_n,
    ldlt_solve_n,
    rnea_n,
    set_angles,
    shape_of,
    ws_layout,
)
from sim.kernel.signals import disturbance_forces
from sim.kernel.slip import slip_plant_rate


@njit(**INNER)
def plant_disturbances(tree: np.ndarray, ws: np.ndarray, dist: np.ndarray, t: float) -> None:
    """Disturbance inputs at time ``t`` (s) for the plant state in the workspace (see :func:`plant_rate`)."""
    nb, nv, has_base = int(tree[H_NB]), int(tree[H_NV]), int(tree[H_HAS_BASE])
    o_y = ws_layout(nb, nv)[9]
    set_angles(tree, ws, ws[o_y:], 2 if has_base >= 1 else 0)
    kinematics(tree, ws)
    disturbance_forces(dist, t, tree, ws, ws[o_y + 1] if has_base >= 1 else 0.0)


@njit(**INNER)
def plant_rate(tree: np.ndarray, ws: np.ndarray) -> bool:
    """Plant state rate: workspace y block -> dy block (False if M is not SPD).

    Applied generalized forces are read from row G_U, disturbances from the
    fext block and row G_TD (kept zero, or set by :func:`plant_disturbances`).
    """
    nb, nv, has_base = int(tree[H_NB]), int(tree[H_NV]), int(tree[H_HAS_BASE])
    if has_base == 2:  # skid-steer base with lateral slip
        return slip_plant_rate(tree, ws)
    closed = closed_form_kind(tree, ws)
    if closed > 0:
        return plant_rate_closed_kind(tree, ws, closed)
    shape = shape_of(tree)  # the trees of sim.kernel.dynamics.SHAPES: code of their own
    if shape == 2:
        return plant_rate_n(tree, ws, np.int64(3), np.int64(5), np.int64(1), np.bool_(True))
    if shape == 1:
        return plant_rate_n(tree, ws, np.int64(3), np.int64(3), np.int64(0), np.bool_(True))
    if shape == 3:
        return plant_rate_n(tree, ws, np.int64(0), np.int64(2), np.int64(1), np.bool_(True))
    return plant_rate_n(tree, ws, nb, nv, has_base, np.bool_(False))


@njit(**INLINE)
def _closed_form_applies(tree: np.ndarray, ws: np.ndarray, nb: int, nv: int) -> bool:
    """No held axis and no external wrench (the closed form has neither)."""
    o_lock = HEADER + BODY * (nb + 1) + 2 * nv
    for i in range(nv):
        if tree[o_lock + i] > 0.5:
            return False
    o_fext = ws_layout(nb, nv)[3]
    for i in range(6 * (nb + 1)):  # noqa: SIM110 - a loop numba compiles (no generator in all())
        if ws[o_fext + i] != 0.0:
            return False
    return True


@njit(**INNER)
def closed_form_kind(tree: np.ndarray, ws: np.ndarray) -> int:
    """Which closed form applies to this plant tree with the external wrenches now in ``ws``: 1 the arm's,
    2 the mobile manipulator's, 3 and 4 their sparse variants, 0 none (the general code)."""
    if is_arm(tree) and _closed_form_applies(tree, ws, 3, 3):
        return 3 if is_arm_sparse(tree) else 1
    if is_mm(tree) and _closed_form_applies(tree, ws, 3, 5):
        return 4 if is_mm_sparse(tree) else 2
    return 0


@njit(**INLINE)
def _load_rhs(tree: np.ndarray, ws: np.ndarray, nb: int, nv: int) -> None:
    """Right-hand side of ``M v_dot = rhs``: applied + disturbance forces - bias - viscous friction (row G_RHS)."""
    o_gen = ws_layout(nb, nv)[7]
    o_fric = HEADER + BODY * (nb + 1) + nv
    o_v, o_h, o_td = o_gen + G_V * nv, o_gen + G_TAU * nv, o_gen + G_TD * nv
    o_rhs, o_u = o_gen + G_RHS * nv, o_gen + G_U * nv
    for i in range(nv):
        ws[o_rhs + i] = ws[o_u + i] + ws[o_td + i] - ws[o_h + i] - tree[o_fric + i] * ws[o_v + i]


@njit(**INLINE)
def _store_rate(ws: np.ndarray, nb: int, nv: int, has_base: int) -> None:
    """The state's derivative (dy block) from v and the solved accelerations (row G_X); the no-slip base's
    path from its speed and heading."""
    _, _, _, _, _, _, _, o_gen, _, o_y, o_dy, _ = ws_layout(nb, nv)
    o_v, o_x = o_gen + G_V * nv, o_gen + G_X * nv
    for i in range(nv):
        ws[o_dy + i] = ws[o_v + i]
        ws[o_dy + nv + i] = ws[o_x + i]
    if has_base == 1:
        ws[o_dy + 2 * nv] = ws[o_v] * np.cos(ws[o_y + 1])
        ws[o_dy + 2 * nv + 1] = ws[o_v] * np.sin(ws[o_y + 1])


@njit(**INLINE)
def plant_rate_closed_kind(tree: np.ndarray, ws: np.ndarray, closed: int) -> bool:
    """:func:`_plant_rate_closed` for a kind of :func:`closed_form_kind` (> 0)."""
    if closed == 1:
        return _plant_rate_closed(tree, ws, 3, 3, 0, False)
    if closed == 2:
        return _plant_rate_closed(tree, ws, 3, 5, 1, False)
    if closed == 3:
        return _plant_rate_closed(tree, ws, 3, 3, 0, True)
    return _plant_rate_closed(tree, ws, 3, 5, 1, True)


@njit(**INLINE)
def _plant_rate_closed(tree: np.ndarray, ws: np.ndarray, nb: int, nv: int, has_base: int, sparse: bool) -> bool:
    """:func:`plant_rate` by the closed form of :mod:`sim.kernel.closed_form_generated` (same layout, same results to
    round-off)."""
    _, _, _, _, _, o_M, _, o_gen, _, o_y, _, _ = ws_layout(nb, nv)
    off = 2 if has_base == 1 else 0
    o_q = o_gen + G_Q * nv
    o_v = o_gen + G_V * nv
    for i in range(nb):
        ws[o_q + i] = ws[o_y + off + i]
    for i in range(nv):
        ws[o_v + i] = ws[o_y + nv + i]
    o_h = o_gen + G_TAU * nv
    if has_base == 1 and sparse:
        mm_sparse_bias_and_mass(tree, ws, o_q, o_v, o_h, o_M)
    elif has_base == 1:
        mm_bias_and_mass(tree, ws, o_q, o_v, o_h, o_M)
    elif sparse:
        arm_sparse_bias_and_mass(tree, ws, o_q, o_v, o_h, o_M)
    else:
        arm_bias_and_mass(tree, ws, o_q, o_v, o_h, o_M)
    _load_rhs(tree, ws, nb, nv)
    ok = ldlt_solve_n(ws, nb, nv)
    _store_rate(ws, nb, nv, has_base)
    return ok


@njit(**INLINE)
def plant_rate_n(tree: np.ndarray, ws: np.ndarray, nb: int, nv: int, has_base: int, chain: bool) -> bool:
    """:func:`plant_rate` of a no-slip tree of the given sizes."""
    _, _, _, _, _, _, _, o_gen, _, o_y, _, _ = ws_layout(nb, nv)
    off = 2 if has_base == 1 else 0
    o_q = o_gen + G_Q * nv
    for i in range(nb):
        ws[o_q + i] = ws[o_y + off + i]
    kinematics_n(tree, ws, nb, nv)
    o_v = o_gen + G_V * nv
    o_a = o_gen + G_A * nv
    for i in range(nv):
        ws[o_v + i] = ws[o_y + nv + i]
        ws[o_a + i] = 0.0
    rnea_n(tree, ws, 1.0, nb, nv, has_base, chain)
    _load_rhs(tree, ws, nb, nv)
    ok = held_accelerations_n(tree, ws, nb, nv, has_base, chain)
    _store_rate(ws, nb, nv, has_base)
    return ok


@njit(**INNER)
def plant_io(tree: np.ndarray) -> tuple[int, int, int]:
    """Workspace offsets of the plant's y and dy blocks and of the applied-force row."""
    nb, nv = int(tree[H_NB]), int(tree[H_NV])
    lay = ws_layout(nb, nv)
    return lay[9], lay[10], lay[7] + G_U * nv


@njit(cache=True)
def closed_form_rate(tree: np.ndarray, ws: np.ndarray, y: np.ndarray, u: np.ndarray, dy: np.ndarray) -> int:
    """Plant state rate ``dy`` for state ``y`` and applied generalized forces ``u`` (for tests); returns the
    closed form that ran (:func:`closed_form_kind`; 0: the general code), -1 when M is not SPD."""
    nb, nv = int(tree[H_NB]), int(tree[H_NV])
    _, _, _, o_fext, _, _, _, o_gen, _, o_y, o_dy, _ = ws_layout(nb, nv)
    for i in range(6 * (nb + 1)):
        ws[o_fext + i] = 0.0
    for i in range(nv):
        ws[o_gen + G_U * nv + i] = u[i]
        ws[o_gen + G_TD * nv + i] = 0.0
    for i in range(y.shape[0]):
        ws[o_y + i] = y[i]
    used = closed_form_kind(tree, ws)
    ok = plant_rate(tree, ws)
    for i in range(dy.shape[0]):
        dy[i] = ws[o_dy + i]
    return used if ok else -1


@njit(cache=True)
def closed_form_inverse_dynamics(tree: np.ndarray, ws: np.ndarray, q_arm: np.ndarray, v: np.ndarray,
                                 a: np.ndarray, tau: np.ndarray) -> bool:
    """``tau = M a + C v + G`` by the CTP's closed form (for tests); False when the tree has no closed form."""
    nb, nv = int(tree[H_NB]), int(tree[H_NV])
    o_gen = ws_layout(nb, nv)[7]
    o_q, o_v, o_a, o_t = o_gen + G_Q * nv, o_gen + G_V * nv, o_gen + G_A * nv, o_gen + G_TAU * nv
    for i in range(nb):
        ws[o_q + i] = q_arm[i]
    for i in range(nv):
        ws[o_v + i] = v[i]
        ws[o_a + i] = a[i]
    if is_mm_sparse(tree):
        closed_inverse_dynamics(tree, ws, 5, 1, True)
    elif is_mm(tree):
        closed_inverse_dynamics(tree, ws, 5, 1, False)
    elif is_arm_sparse(tree):
        closed_inverse_dynamics(tree, ws, 3, 0, True)
    elif is_arm(tree):
        closed_inverse_dynamics(tree, ws, 3, 0, False)
    else:
        return False
    for i in range(nv):
        tau[i] = ws[o_t + i]
    return True

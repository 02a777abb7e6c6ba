"""Compiled rigid-body algorithms on a packed :class:`~sim.kernel.tree.CompiledTree`.

Spatial vectors use pinocchio's order: motion ``[v; w]``, force ``[f; n]``,
each in a body's own frame; a spatial inertia is (mass m, first moment
h = m c, rotational inertia about the body origin), so ``I [v; w] =
[m v - h x w; Ibar w + h x v]``. The root is either the fixed world (arm
alone) or the planar base reduced to ``[v, omega]`` (no side slip; header
``has_base = 1``) or with all three velocities free, ``[v, omega, arm...,
v_lat]`` (``has_base = 2``, :mod:`sim.kernel.slip`); the base
frame stays level, so gravity enters as an upward acceleration ``g`` of the
root (the usual RNEA trick).

Data layout (so that hot functions take two or three flat arrays, not tuples):

* the **tree** is one float64 vector (:attr:`CompiledTree.packed`): a header
  ``[nb, nv, has_base, g]``, then ``nb + 1`` body blocks of :data:`BODY`
  numbers (block ``nb`` is the base; see the ``B_*`` offsets), then the
  armature and the friction coefficients (``nv`` each);
* the **workspace** of one tree is one float64 vector (:func:`workspace`);
  :func:`ws_layout` gives the offsets of its parts.

The algorithms read their inputs from and write their results to the
workspace (``G_*`` rows of the generalized scratch), so a simulation step
allocates nothing. The arithmetic is the same, operation for operation, as
the straightforward 2-D/3-D array version, so results are bitwise identical.
"""

from __future__ import annotations

import numpy as np
from numba import njit

INNER = {"cache": True, "error_model": "numpy", "no_cpython_wrapper": True}
"""Options of the kernel's internal functions (not callable from Python; no division checks)."""
INLINE = {**INNER, "forceinline": True}
"""Options of the bodies behind the kernel's entry points: always inlined by LLVM, so a call with
constant tree sizes (:data:`SHAPES`) becomes code for exactly that tree (loops unrolled, offsets folded;
the same arithmetic in the same order, so the same results bit for bit).

The general recursions (:func:`rnea_n`, :func:`crba_n`, :func:`held_accelerations_n`, the bodies that call
them) take those sizes as ``np.int64(3)`` and flags as ``np.bool_(True)``, not as bare literals: numba would
otherwise type, lower and optimise each once per literal value (a separate compile each, a third of the
kernel's first compile). Typed as plain ``int64``/``bool`` each is compiled once, and LLVM still sees the
constants in every inlined copy. The closed-form paths (small and hot: the plant rate, the CTP torque, the
LDLT solve) keep literal sizes, compiled per size: that unrolls them in their own compile, about 10 % faster
runs than unrolling after the inlining."""

SHAPES = ((3, 3, 0), (3, 5, 1), (0, 2, 1))
"""Tree sizes (nb, nv, has_base) with code of their own when the bodies form one chain from the root
(body i's parent is i - 1): the arm alone, the mobile manipulator with the no-slip base, the base
alone (see :func:`shape_of`). Any other tree runs the general code."""

# ----- packed tree --------------------------------------------------------
H_NB, H_NV, H_HAS_BASE, H_GRAVITY = range(4)
HEADER = 4
B_PARENT = 0  # parent body index; nb for the root (base body or fixed world)
B_ROT = 1  # 9: child joint frame rotation in the parent at zero angle (row-major)
B_TRANS = 10  # 3: child joint frame origin in the parent (m)
B_AXIS = 13  # 3: joint axis in the child frame
B_MASS = 16  # kg
B_MOMENT = 17  # 3: first moment m*c in the body frame (kg*m)
B_INERTIA = 20  # 9: rotational inertia about the body origin (kg*m^2, row-major)
BODY = 32  # numbers per body block (29 used)

# ----- generalized scratch rows of the workspace (nv numbers each) --------
G_V, G_A, G_TAU, G_RHS, G_X, G_TD, G_Q, G_U = range(8)
GEN_ROWS = 8
COMP = 13  # composite inertia per body: m, h (3), I (9)


def packed_size(nb: int, nv: int) -> int:
    """Length of a packed tree with ``nb`` revolute bodies and ``nv`` velocities."""
    return HEADER + BODY * (nb + 1) + 3 * nv


@njit(**INLINE)
def ws_layout(nb: int, nv: int) -> tuple[int, int, int, int, int, int, int, int, int, int, int, int]:
    """Offsets into a workspace: (vel, acc, frc, fext, comp, M, L, gen, Rw, y, dy, size).

    The workspace starts with the nb x 9 child-in-parent rotations (row-major);
    vel/acc/frc/fext: (nb + 1) x 6 spatial vectors (row nb: the base); comp:
    (nb + 1) x 13 composite inertias; M, L: nv x nv mass matrix and Cholesky
    factor (row-major); gen: GEN_ROWS x nv scratch (the G_* rows); Rw:
    (nb + 1) x 9 world rotations (disturbances); y, dy: plant state and its
    rate (2 nv + 3 each: the slip base with wheel spin, :mod:`sim.kernel.slip`, fills all of them).
    """
    o_vel = 9 * nb
    o_acc = o_vel + 6 * (nb + 1)
    o_frc = o_acc + 6 * (nb + 1)
    o_fext = o_frc + 6 * (nb + 1)
    o_comp = o_fext + 6 * (nb + 1)
    o_M = o_comp + COMP * (nb + 1)
    o_L = o_M + nv * nv
    o_gen = o_L + nv * nv
    o_rw = o_gen + GEN_ROWS * nv
    o_y = o_rw + 9 * (nb + 1)
    o_dy = o_y + 2 * nv + 3
    size = o_dy + 2 * nv + 3
    return o_vel, o_acc, o_frc, o_fext, o_comp, o_M, o_L, o_gen, o_rw, o_y, o_dy, size


def workspace(nb: int, nv: int) -> np.ndarray:
    """Work vector for one tree (see :func:`ws_layout`)."""
    return np.zeros(ws_layout.py_func(nb, nv)[-1])


@njit(**INNER)
def shape_of(tree: np.ndarray) -> int:
    """1 + the index in :data:`SHAPES` of a chain tree of those sizes, else 0."""
    nb, nv, has_base = int(tree[H_NB]), int(tree[H_NV]), int(tree[H_HAS_BASE])
    for i in range(nb):
        if int(tree[HEADER + BODY * i + B_PARENT]) != (i - 1 if i > 0 else nb):
            return 0
    if nb == 3 and nv == 3 and has_base == 0:
        return 1
    if nb == 3 and nv == 5 and has_base == 1:
        return 2
    if nb == 0 and nv == 2 and has_base == 1:
        return 3
    return 0


@njit(**INLINE)
def parent_of(tree: np.ndarray, i: int, nb: int, chain: bool) -> int:
    """Parent body of body ``i`` (nb: the root); ``chain``: the tree is known to be one chain."""
    if chain:
        return i - 1 if i > 0 else nb
    return int(tree[HEADER + BODY * i + B_PARENT])


@njit(**INNER)
def tree_dims(tree: np.ndarray) -> tuple[int, int, int]:
    """(nb, nv, has_base) of a packed tree."""
    return int(tree[H_NB]), int(tree[H_NV]), int(tree[H_HAS_BASE])


@njit(**INNER)
def set_angles(tree: np.ndarray, ws: np.ndarray, q: np.ndarray, q_off: int) -> None:
    """Copy the arm angles ``q[q_off:q_off + nb]`` (rad) into the workspace row G_Q."""
    nb, nv = int(tree[H_NB]), int(tree[H_NV])
    o_q = ws_layout(nb, nv)[7] + G_Q * nv
    for i in range(nb):
        ws[o_q + i] = q[q_off + i]


@njit(**INLINE)
def _cross(ax: float, ay: float, az: float, bx: float, by: float, bz: float) -> tuple[float, float, float]:
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(**INNER)
def kinematics(tree: np.ndarray, ws: np.ndarray) -> None:
    """Child-in-parent rotation of every body for the arm angles (rad) in the workspace row G_Q."""
    kinematics_n(tree, ws, int(tree[H_NB]), int(tree[H_NV]))


@njit(**INLINE)
def kinematics_n(tree: np.ndarray, ws: np.ndarray, nb: int, nv: int) -> None:
    """:func:`kinematics` for a tree of ``nb`` bodies and ``nv`` velocities."""
    o_q = ws_layout(nb, nv)[7] + G_Q * nv
    for i in range(nb):
        b = HEADER + BODY * i
        ux, uy, uz = tree[b + B_AXIS], tree[b + B_AXIS + 1], tree[b + B_AXIS + 2]
        qi = ws[o_q + i]
        c = np.cos(qi)
        s = np.sin(qi)
        t = 1.0 - c
        j00 = c + ux * ux * t
        j01 = ux * uy * t - uz * s
        j02 = ux * uz * t + uy * s
        j10 = uy * ux * t + uz * s
        j11 = c + uy * uy * t
        j12 = uy * uz * t - ux * s
        j20 = uz * ux * t - uy * s
        j21 = uz * uy * t + ux * s
        j22 = c + uz * uz * t
        for r in range(3):
            a0, a1, a2 = tree[b + B_ROT + 3 * r], tree[b + B_ROT + 3 * r + 1], tree[b + B_ROT + 3 * r + 2]
            o = 9 * i + 3 * r
            ws[o] = a0 * j00 + a1 * j10 + a2 * j20
            ws[o + 1] = a0 * j01 + a1 * j11 + a2 * j21
            ws[o + 2] = a0 * j02 + a1 * j12 + a2 * j22


@njit(**INLINE)
def _motion_to_child(tree: np.ndarray, ws: np.ndarray, i: int, src: int, dst: int) -> None:
    """ws[dst:dst+6] = X_i ws[src:src+6]: w_c = R' w, v_c = R' (v + w x p)."""
    b = HEADER + BODY * i + B_TRANS
    wx, wy, wz = ws[src + 3], ws[src + 4], ws[src + 5]
    cx, cy, cz = _cross(wx, wy, wz, tree[b], tree[b + 1], tree[b + 2])
    vx, vy, vz = ws[src] + cx, ws[src + 1] + cy, ws[src + 2] + cz
    o = 9 * i
    for r in range(3):
        R0, R1, R2 = ws[o + r], ws[o + 3 + r], ws[o + 6 + r]
        ws[dst + r] = R0 * vx + R1 * vy + R2 * vz
        ws[dst + 3 + r] = R0 * wx + R1 * wy + R2 * wz


@njit(**INLINE)
def _force_to_parent(tree: np.ndarray, ws: np.ndarray, i: int, f0: float, f1: float, f2: float, n0: float, n1: float,
                     n2: float) -> tuple[float, float, float, float, float, float]:
    """X_i' [f; n]: f_p = R f, n_p = R n + p x f_p."""
    o = 9 * i
    b = HEADER + BODY * i + B_TRANS
    fx = ws[o] * f0 + ws[o + 1] * f1 + ws[o + 2] * f2
    fy = ws[o + 3] * f0 + ws[o + 4] * f1 + ws[o + 5] * f2
    fz = ws[o + 6] * f0 + ws[o + 7] * f1 + ws[o + 8] * f2
    cx, cy, cz = _cross(tree[b], tree[b + 1], tree[b + 2], fx, fy, fz)
    nx = ws[o] * n0 + ws[o + 1] * n1 + ws[o + 2] * n2 + cx
    ny = ws[o + 3] * n0 + ws[o + 4] * n1 + ws[o + 5] * n2 + cy
    nz = ws[o + 6] * n0 + ws[o + 7] * n1 + ws[o + 8] * n2 + cz
    return fx, fy, fz, nx, ny, nz


@njit(**INNER, inline="always")
def _inertia_force(tree: np.ndarray, ws: np.ndarray, i: int, o_a: int, o_v: int, o_f: int, o_e: int) -> None:
    """ws[o_f:o_f+6] = I_i a + v x* (I_i v) - fext (a, v, fext at ws offsets)."""
    b = HEADER + BODY * i
    m = tree[b + B_MASS]
    hx, hy, hz = tree[b + B_MOMENT], tree[b + B_MOMENT + 1], tree[b + B_MOMENT + 2]
    bi = b + B_INERTIA
    I00, I01, I02 = tree[bi], tree[bi + 1], tree[bi + 2]
    I10, I11, I12 = tree[bi + 3], tree[bi + 4], tree[bi + 5]
    I20, I21, I22 = tree[bi + 6], tree[bi + 7], tree[bi + 8]
    v0, v1, v2, v3, v4, v5 = ws[o_v], ws[o_v + 1], ws[o_v + 2], ws[o_v + 3], ws[o_v + 4], ws[o_v + 5]
    a0, a1, a2, a3, a4, a5 = ws[o_a], ws[o_a + 1], ws[o_a + 2], ws[o_a + 3], ws[o_a + 4], ws[o_a + 5]
    # I v
    c1 = _cross(hx, hy, hz, v3, v4, v5)
    c2 = _cross(hx, hy, hz, v0, v1, v2)
    lx, ly, lz = m * v0 - c1[0], m * v1 - c1[1], m * v2 - c1[2]
    kx = I00 * v3 + I01 * v4 + I02 * v5 + c2[0]
    ky = I10 * v3 + I11 * v4 + I12 * v5 + c2[1]
    kz = I20 * v3 + I21 * v4 + I22 * v5 + c2[2]
    # I a
    d1 = _cross(hx, hy, hz, a3, a4, a5)
    d2 = _cross(hx, hy, hz, a0, a1, a2)
    # v x* (l, k) = (w x l, w x k + v x l)
    e1 = _cross(v3, v4, v5, lx, ly, lz)
    e2 = _cross(v3, v4, v5, kx, ky, kz)
    e3 = _cross(v0, v1, v2, lx, ly, lz)
    ws[o_f] = m * a0 - d1[0] + e1[0] - ws[o_e]
    ws[o_f + 1] = m * a1 - d1[1] + e1[1] - ws[o_e + 1]
    ws[o_f + 2] = m * a2 - d1[2] + e1[2] - ws[o_e + 2]
    ws[o_f + 3] = I00 * a3 + I01 * a4 + I02 * a5 + d2[0] + e2[0] + e3[0] - ws[o_e + 3]
    ws[o_f + 4] = I10 * a3 + I11 * a4 + I12 * a5 + d2[1] + e2[1] + e3[1] - ws[o_e + 4]
    ws[o_f + 5] = I20 * a3 + I21 * a4 + I22 * a5 + d2[2] + e2[2] + e3[2] - ws[o_e + 5]


@njit(**INNER)
def rnea(tree: np.ndarray, ws: np.ndarray, gravity_on: float) -> None:
    """Generalized forces ``M a + C v + gravity_on * G - J' fext`` (no friction).

    Reads ``v`` and ``a`` from the workspace rows G_V, G_A and the external
    wrenches (each body's, in its own frame at its origin; row nb the base)
    from the fext block; writes the result to row G_TAU. Needs
    :func:`kinematics` for the current angles first.
    """
    rnea_n(tree, ws, gravity_on, int(tree[H_NB]), int(tree[H_NV]), int(tree[H_HAS_BASE]), np.bool_(False))


@njit(**INLINE)
def rnea_n(tree: np.ndarray, ws: np.ndarray, gravity_on: float, nb: int, nv: int, has_base: int,
           chain: bool) -> None:
    """:func:`rnea` for a tree of the given sizes (``chain``: see :func:`parent_of`)."""
    g = tree[H_GRAVITY]
    o_vel, o_acc, o_frc, o_fext, _, _, _, o_gen, _, _, _, _ = ws_layout(nb, nv)
    o_v = o_gen + G_V * nv
    o_a = o_gen + G_A * nv
    o_t = o_gen + G_TAU * nv
    o_arm = HEADER + BODY * (nb + 1)
    off = 2 if has_base >= 1 else 0
    vb, ab, fb = o_vel + 6 * nb, o_acc + 6 * nb, o_frc + 6 * nb
    for r in range(6):
        ws[vb + r] = 0.0
        ws[ab + r] = 0.0
        ws[fb + r] = 0.0
    ws[ab + 2] = g * gravity_on
    if has_base >= 1:
        ws[vb] = ws[o_v]
        ws[vb + 5] = ws[o_v + 1]
        ws[ab] = ws[o_a]
        ws[ab + 5] = ws[o_a + 1]
    if has_base == 2:  # slipping base: lateral velocity last (sim.kernel.slip)
        ws[vb + 1] = ws[o_v + nv - 1]
        ws[ab + 1] = ws[o_a + nv - 1]
    for i in range(nb):
        b = HEADER + BODY * i
        qd = ws[o_v + off + i]
        qdd = ws[o_a + off + i]
        ux, uy, uz = tree[b + B_AXIS], tree[b + B_AXIS + 1], tree[b + B_AXIS + 2]
        pr = parent_of(tree, i, nb, chain)
        vi, ai = o_vel + 6 * i, o_acc + 6 * i
        _motion_to_child(tree, ws, i, o_vel + 6 * pr, vi)
        ws[vi + 3] += ux * qd
        ws[vi + 4] += uy * qd
        ws[vi + 5] += uz * qd
        _motion_to_child(tree, ws, i, o_acc + 6 * pr, ai)
        sx, sy, sz = ux * qd, uy * qd, uz * qd
        c1 = _cross(ws[vi], ws[vi + 1], ws[vi + 2], sx, sy, sz)
        c2 = _cross(ws[vi + 3], ws[vi + 4], ws[vi + 5], sx, sy, sz)
        ws[ai] += c1[0]
        ws[ai + 1] += c1[1]
        ws[ai + 2] += c1[2]
        ws[ai + 3] = ws[ai + 3] + ux * qdd + c2[0]
        ws[ai + 4] = ws[ai + 4] + uy * qdd + c2[1]
        ws[ai + 5] = ws[ai + 5] + uz * qdd + c2[2]
        _inertia_force(tree, ws, i, ai, vi, o_frc + 6 * i, o_fext + 6 * i)
    if has_base >= 1:
        _inertia_force(tree, ws, nb, ab, vb, fb, o_fext + 6 * nb)
    for i in range(nb - 1, -1, -1):
        b = HEADER + BODY * i
        fi = o_frc + 6 * i
        f0, f1, f2, n0, n1, n2 = ws[fi], ws[fi + 1], ws[fi + 2], ws[fi + 3], ws[fi + 4], ws[fi + 5]
        ws[o_t + off + i] = (tree[b + B_AXIS] * n0 + tree[b + B_AXIS + 1] * n1 + tree[b + B_AXIS + 2] * n2
                             + tree[o_arm + off + i] * ws[o_a + off + i])
        fp = o_frc + 6 * parent_of(tree, i, nb, chain)
        px, py, pz, qx, qy, qz = _force_to_parent(tree, ws, i, f0, f1, f2, n0, n1, n2)
        ws[fp] += px
        ws[fp + 1] += py
        ws[fp + 2] += pz
        ws[fp + 3] += qx
        ws[fp + 4] += qy
        ws[fp + 5] += qz
    if has_base >= 1:
        ws[o_t] = ws[fb]
        ws[o_t + 1] = ws[fb + 5]
    if has_base == 2:
        ws[o_t + nv - 1] = ws[fb + 1]


@njit(**INNER)
def crba(tree: np.ndarray, ws: np.ndarray) -> None:
    """Mass matrix (armature included) into the workspace's M block; needs :func:`kinematics` first."""
    crba_n(tree, ws, int(tree[H_NB]), int(tree[H_NV]), int(tree[H_HAS_BASE]), np.bool_(False))


@njit(**INLINE)
def crba_n(tree: np.ndarray, ws: np.ndarray, nb: int, nv: int, has_base: int, chain: bool) -> None:
    """:func:`crba` for a tree of the given sizes (``chain``: see :func:`parent_of`).

    Long on purpose: the composite-inertia pass and the column pass share the composite inertias and the
    constant sizes that unroll both; split, they would go through the workspace and out of registers.
    """
    _, _, _, _, o_c, o_M, _, _, _, _, _, _ = ws_layout(nb, nv)
    o_arm = HEADER + BODY * (nb + 1)
    off = 2 if has_base >= 1 else 0
    for i in range(nb + 1):
        b = HEADER + BODY * i
        c = o_c + COMP * i
        ws[c] = tree[b + B_MASS]
        for r in range(3):
            ws[c + 1 + r] = tree[b + B_MOMENT + r]
        for r in range(9):
            ws[c + 4 + r] = tree[b + B_INERTIA + r]
    for i in range(nb - 1, -1, -1):
        b = HEADER + BODY * i
        ci = o_c + COMP * i
        cp = o_c + COMP * parent_of(tree, i, nb, chain)
        o = 9 * i
        R00, R01, R02 = ws[o], ws[o + 1], ws[o + 2]
        R10, R11, R12 = ws[o + 3], ws[o + 4], ws[o + 5]
        R20, R21, R22 = ws[o + 6], ws[o + 7], ws[o + 8]
        m = ws[ci]
        # h' = R h ; I' = R I R' + m (|p|^2 1 - p p') + 2 (p.h') 1 - p h'' - h' p'
        h0, h1, h2 = ws[ci + 1], ws[ci + 2], ws[ci + 3]
        hx = R00 * h0 + R01 * h1 + R02 * h2
        hy = R10 * h0 + R11 * h1 + R12 * h2
        hz = R20 * h0 + R21 * h1 + R22 * h2
        px, py, pz = tree[b + B_TRANS], tree[b + B_TRANS + 1], tree[b + B_TRANS + 2]
        pp = px * px + py * py + pz * pz
        ph = px * hx + py * hy + pz * hz
        # Ti = cI R' (row k, column c)
        I = ci + 4
        T00 = ws[I] * R00 + ws[I + 1] * R01 + ws[I + 2] * R02
        T01 = ws[I] * R10 + ws[I + 1] * R11 + ws[I + 2] * R12
        T02 = ws[I] * R20 + ws[I + 1] * R21 + ws[I + 2] * R22
        T10 = ws[I + 3] * R00 + ws[I + 4] * R01 + ws[I + 5] * R02
        T11 = ws[I + 3] * R10 + ws[I + 4] * R11 + ws[I + 5] * R12
        T12 = ws[I + 3] * R20 + ws[I + 4] * R21 + ws[I + 5] * R22
        T20 = ws[I + 6] * R00 + ws[I + 7] * R01 + ws[I + 8] * R02
        T21 = ws[I + 6] * R10 + ws[I + 7] * R11 + ws[I + 8] * R12
        T22 = ws[I + 6] * R20 + ws[I + 7] * R21 + ws[I + 8] * R22
        dg = m * pp + 2.0 * ph
        Ip = cp + 4
        for r in range(3):
            pr_r = px if r == 0 else (py if r == 1 else pz)
            hr = hx if r == 0 else (hy if r == 1 else hz)
            Ra = R00 if r == 0 else (R10 if r == 1 else R20)
            Rb = R01 if r == 0 else (R11 if r == 1 else R21)
            Rc = R02 if r == 0 else (R12 if r == 1 else R22)
            v0 = Ra * T00 + Rb * T10 + Rc * T20
            v0 += -m * pr_r * px - pr_r * hx - hr * px
            v1 = Ra * T01 + Rb * T11 + Rc * T21
            v1 += -m * pr_r * py - pr_r * hy - hr * py
            v2 = Ra * T02 + Rb * T12 + Rc * T22
            v2 += -m * pr_r * pz - pr_r * hz - hr * pz
            if r == 0:
                v0 += dg
            elif r == 1:
                v1 += dg
            else:
                v2 += dg
            ws[Ip + 3 * r] += v0
            ws[Ip + 3 * r + 1] += v1
            ws[Ip + 3 * r + 2] += v2
        ws[cp] += m
        ws[cp + 1] += hx + m * px
        ws[cp + 2] += hy + m * py
        ws[cp + 3] += hz + m * pz
    for i in range(nb):
        b = HEADER + BODY * i
        ci = o_c + COMP * i
        ux, uy, uz = tree[b + B_AXIS], tree[b + B_AXIS + 1], tree[b + B_AXIS + 2]
        # F = Ic S, S = [0; u]: f = -h x u, n = Ibar u
        c = _cross(ws[ci + 1], ws[ci + 2], ws[ci + 3], ux, uy, uz)
        f0, f1, f2 = -c[0], -c[1], -c[2]
        I = ci + 4
        n0 = ws[I] * ux + ws[I + 1] * uy + ws[I + 2] * uz
        n1 = ws[I + 3] * ux + ws[I + 4] * uy + ws[I + 5] * uz
        n2 = ws[I + 6] * ux + ws[I + 7] * uy + ws[I + 8] * uz
        ii = off + i
        ws[o_M + ii * nv + ii] = ux * n0 + uy * n1 + uz * n2 + tree[o_arm + ii]
        j = i
        while True:
            f0, f1, f2, n0, n1, n2 = _force_to_parent(tree, ws, j, f0, f1, f2, n0, n1, n2)
            pj = parent_of(tree, j, nb, chain)
            if pj == nb:
                break
            j = pj
            bj = HEADER + BODY * j + B_AXIS
            val = tree[bj] * n0 + tree[bj + 1] * n1 + tree[bj + 2] * n2
            jj = off + j
            ws[o_M + jj * nv + ii] = val
            ws[o_M + ii * nv + jj] = val
        if has_base >= 1:
            ws[o_M + ii] = f0
            ws[o_M + ii * nv] = f0
            ws[o_M + nv + ii] = n2
            ws[o_M + ii * nv + 1] = n2
        if has_base == 2:
            ws[o_M + (nv - 1) * nv + ii] = f1
            ws[o_M + ii * nv + nv - 1] = f1
    if has_base >= 1:
        cb = o_c + COMP * nb
        ws[o_M] = ws[cb]
        ws[o_M + nv + 1] = ws[cb + 4 + 8]
        ws[o_M + 1] = -ws[cb + 2]
        ws[o_M + nv] = -ws[cb + 2]
        if has_base == 2:  # lateral row: m, coupling h_x with the yaw, none with vx
            last = (nv - 1) * nv
            ws[o_M + last + nv - 1] = ws[cb]
            ws[o_M + last + 1] = ws[cb + 1]
            ws[o_M + nv + nv - 1] = ws[cb + 1]
            ws[o_M + last] = 0.0
            ws[o_M + nv - 1] = 0.0


@njit(**INNER)
def cholesky_solve(tree: np.ndarray, ws: np.ndarray) -> bool:
    """Solve ``M x = rhs`` (M block, row G_RHS -> row G_X) by Cholesky; False if M is not SPD."""
    return cholesky_solve_n(ws, int(tree[H_NB]), int(tree[H_NV]))


@njit(**INLINE)
def cholesky_solve_n(ws: np.ndarray, nb: int, n: int) -> bool:
    """:func:`cholesky_solve` for a tree of ``nb`` bodies and ``n`` velocities (indices into ``ws``, no views:
    a view costs two reference-count updates)."""
    _, _, _, _, _, M, L, o_gen, _, _, _, _ = ws_layout(nb, n)
    b = o_gen + G_RHS * n
    x = o_gen + G_X * n
    for i in range(n):
        ri = i * n
        for j in range(i + 1):
            rj = j * n
            s = ws[M + ri + j]
            for k in range(j):
                s -= ws[L + ri + k] * ws[L + rj + k]
            if i == j:
                if not s > 0.0:
                    return False
                ws[L + ri + i] = np.sqrt(s)
            else:
                ws[L + ri + j] = s / ws[L + rj + j]
    for i in range(n):
        s = ws[b + i]
        for k in range(i):
            s -= ws[L + i * n + k] * ws[x + k]
        ws[x + i] = s / ws[L + i * n + i]
    for i in range(n - 1, -1, -1):
        s = ws[x + i]
        for k in range(i + 1, n):
            s -= ws[L + k * n + i] * ws[x + k]
        ws[x + i] = s / ws[L + i * n + i]
    return True


@njit(**INLINE)
def ldlt_solve_n(ws: np.ndarray, nb: int, n: int) -> bool:
    """:func:`cholesky_solve_n` by ``M = L D L'`` (unit L, in the L block below the diagonal; 1/D on its
    diagonal): no square roots and one division per row, so with literal sizes it is straight-line code of
    multiplications. The same solution to round-off; False if M is not positive definite."""
    _, _, _, _, _, M, L, o_gen, _, _, _, _ = ws_layout(nb, n)
    b = o_gen + G_RHS * n
    x = o_gen + G_X * n
    for i in range(n):
        ri = i * n
        for j in range(i):
            rj = j * n
            s = ws[M + ri + j]
            for k in range(j):  # w_ij = M_ij - sum_k w_ik l_jk, w_ik = l_ik d_k
                s -= ws[L + ri + k] * ws[L + rj + k]
            ws[L + ri + j] = s
        d = ws[M + ri + i]
        for k in range(i):
            lk = ws[L + ri + k] * ws[L + k * n + k]  # l_ik = w_ik / d_k
            d -= lk * ws[L + ri + k]
            ws[L + ri + k] = lk
        if not d > 0.0:
            return False
        ws[L + ri + i] = 1.0 / d
    for i in range(n):
        s = ws[b + i]
        for k in range(i):
            s -= ws[L + i * n + k] * ws[x + k]
        ws[x + i] = s
    for i in range(n - 1, -1, -1):
        s = ws[x + i] * ws[L + i * n + i]
        for k in range(i + 1, n):
            s -= ws[L + k * n + i] * ws[x + k]
        ws[x + i] = s
    return True


@njit(**INNER)
def held_accelerations(tree: np.ndarray, ws: np.ndarray) -> bool:
    """Accelerations ``M^-1 rhs`` (row G_RHS -> row G_X) with the held axes still; False if M is not SPD.

    Builds M (:func:`crba`, needs :func:`kinematics` first); an axis held by
    the tree's locked-axis mask gets its row and column of M cleared, a unit
    diagonal and a zero right-hand side, so its acceleration is exactly zero
    (an ideal brake); then :func:`cholesky_solve`.
    """
    return held_accelerations_n(tree, ws, int(tree[H_NB]), int(tree[H_NV]), int(tree[H_HAS_BASE]), np.bool_(False))


@njit(**INLINE)
def held_accelerations_n(tree: np.ndarray, ws: np.ndarray, nb: int, nv: int, has_base: int, chain: bool) -> bool:
    """:func:`held_accelerations` for a tree of the given sizes (``chain``: see :func:`parent_of`)."""
    crba_n(tree, ws, nb, nv, has_base, chain)
    o_M = ws_layout(nb, nv)[5]
    o_rhs = ws_layout(nb, nv)[7] + G_RHS * nv
    o_lock = HEADER + BODY * (nb + 1) + 2 * nv
    for i in range(nv):
        if tree[o_lock + i] > 0.5:
            for j in range(nv):
                ws[o_M + i * nv + j] = 0.0
                ws[o_M + j * nv + i] = 0.0
            ws[o_M + i * nv + i] = 1.0
            ws[o_rhs + i] = 0.0
    return cholesky_solve_n(ws, nb, nv)


# ----- array-in, array-out entry points (tests, tools) --------------------
@njit(cache=True)
def inverse_dynamics(tree: np.ndarray, ws: np.ndarray, q_arm: np.ndarray, v: np.ndarray, a: np.ndarray,
                     gravity_on: float, fext: np.ndarray, tau: np.ndarray) -> None:
    """``tau = M a + C v + gravity_on * G - J' fext`` (no friction); ``fext`` (nb + 1, 6) as in :func:`rnea`."""
    nb, nv, _ = tree_dims(tree)
    _, _, _, o_fext, _, _, _, o_gen, _, _, _, _ = ws_layout(nb, nv)
    set_angles(tree, ws, q_arm, 0)
    kinematics(tree, ws)
    for i in range(nv):
        ws[o_gen + G_V * nv + i] = v[i]
        ws[o_gen + G_A * nv + i] = a[i]
    for i in range(nb + 1):
        for c in range(6):
            ws[o_fext + 6 * i + c] = fext[i, c]
    rnea(tree, ws, gravity_on)
    for i in range(nv):
        tau[i] = ws[o_gen + G_TAU * nv + i]


@njit(cache=True)
def mass_matrix(tree: np.ndarray, ws: np.ndarray, q_arm: np.ndarray, M: np.ndarray) -> None:
    """Mass matrix (nv x nv, armature included) for the arm angles ``q_arm`` (rad)."""
    nb, nv, _ = tree_dims(tree)
    o_M = ws_layout(nb, nv)[5]
    set_angles(tree, ws, q_arm, 0)
    kinematics(tree, ws)
    crba(tree, ws)
    for i in range(nv):
        for j in range(nv):
            M[i, j] = ws[o_M + i * nv + j]


@njit(cache=True)
def forward_dynamics(tree: np.ndarray, ws: np.ndarray, q_arm: np.ndarray, v: np.ndarray, tau: np.ndarray,
                     fext: np.ndarray, vdot: np.ndarray) -> bool:
    """``vdot = M^-1 (tau - h - F v)`` with external wrenches ``fext``; False if M is not SPD."""
    nb, nv, _ = tree_dims(tree)
    _, _, _, o_fext, _, _, _, o_gen, _, _, _, _ = ws_layout(nb, nv)
    o_fric = HEADER + BODY * (nb + 1) + nv
    set_angles(tree, ws, q_arm, 0)
    kinematics(tree, ws)
    for i in range(nv):
        ws[o_gen + G_V * nv + i] = v[i]
        ws[o_gen + G_A * nv + i] = 0.0
    for i in range(nb + 1):
        for c in range(6):
            ws[o_fext + 6 * i + c] = fext[i, c]
    rnea(tree, ws, 1.0)
    for i in range(nv):
        ws[o_gen + G_RHS * nv + i] = tau[i] - ws[o_gen + G_TAU * nv + i] - tree[o_fric + i] * v[i]
    crba(tree, ws)
    ok = cholesky_solve(tree, ws)
    for i in range(nv):
        vdot[i] = ws[o_gen + G_X * nv + i]
    return ok

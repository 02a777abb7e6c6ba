"""Compiled rigid-body algorithms on a :class:`~sim.kernel.tree.CompiledTree`.

Spatial vectors use pinocchio's order: motion ``[v; w]``, force ``[f; n]``,
each expressed in a body's own frame. The root is either the fixed world (arm
alone) or the planar base reduced to ``[v, omega]`` (no side slip); the base
frame stays level, so gravity is ``+g`` along its z axis in the usual RNEA
trick. Functions write into preallocated work arrays (see :func:`workspace`)
so that a simulation step allocates nothing.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def workspace(nb: int, nv: int) -> tuple:
    """Work arrays for one tree: (R, p, X, vel, acc, frc, Ic, Ic0, M, h, L, tmp)."""
    return (
        np.zeros((nb, 3, 3)),
        np.zeros((nb, 3)),
        np.zeros((nb, 6, 6)),
        np.zeros((nb, 6)),
        np.zeros((nb, 6)),
        np.zeros((nb, 6)),
        np.zeros((nb, 6, 6)),
        np.zeros((6, 6)),
        np.zeros((nv, nv)),
        np.zeros(nv),
        np.zeros((nv, nv)),
        np.zeros(12),
    )


@njit(cache=True)
def kinematics(tree: tuple, q_arm: np.ndarray, ws: tuple) -> None:
    """Child-in-parent rotation/translation and 6x6 motion transform of every body."""
    _, rot, trans, axis, _, _, _, _, _, _ = tree
    R, p, X = ws[0], ws[1], ws[2]
    nb = rot.shape[0]
    for i in range(nb):
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        c = np.cos(q_arm[i])
        s = np.sin(q_arm[i])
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
            a0, a1, a2 = rot[i, r, 0], rot[i, r, 1], rot[i, r, 2]
            R[i, r, 0] = a0 * j00 + a1 * j10 + a2 * j20
            R[i, r, 1] = a0 * j01 + a1 * j11 + a2 * j21
            R[i, r, 2] = a0 * j02 + a1 * j12 + a2 * j22
        p[i, 0] = trans[i, 0]
        p[i, 1] = trans[i, 1]
        p[i, 2] = trans[i, 2]
        # X = [[R', -R' [p]x], [0, R']]
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        for r in range(6):
            for col in range(6):
                X[i, r, col] = 0.0
        for r in range(3):
            Rt0, Rt1, Rt2 = R[i, 0, r], R[i, 1, r], R[i, 2, r]  # row r of R'
            X[i, r, 0] = Rt0
            X[i, r, 1] = Rt1
            X[i, r, 2] = Rt2
            X[i, r + 3, 3] = Rt0
            X[i, r + 3, 4] = Rt1
            X[i, r + 3, 5] = Rt2
            # -(R' [p]x) row r: -(Rt x-products)
            X[i, r, 3] = -(Rt1 * pz - Rt2 * py)
            X[i, r, 4] = -(Rt2 * px - Rt0 * pz)
            X[i, r, 5] = -(Rt0 * py - Rt1 * px)


@njit(cache=True)
def _motion_to_child(X: np.ndarray, i: int, m: np.ndarray, out: np.ndarray) -> None:
    for r in range(6):
        acc = 0.0
        for c in range(6):
            acc += X[i, r, c] * m[c]
        out[r] = acc


@njit(cache=True)
def _force_to_parent_add(X: np.ndarray, i: int, f: np.ndarray, out: np.ndarray) -> None:
    for c in range(6):
        acc = 0.0
        for r in range(6):
            acc += X[i, r, c] * f[r]
        out[c] += acc


@njit(cache=True)
def _inertia_force(I: np.ndarray, a: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """out = I a + v x* (I v)."""
    hv = np.empty(6)
    for r in range(6):
        s1 = 0.0
        s2 = 0.0
        for c in range(6):
            s1 += I[r, c] * a[c]
            s2 += I[r, c] * v[c]
        out[r] = s1
        hv[r] = s2
    vx, vy, vz, wx, wy, wz = v[0], v[1], v[2], v[3], v[4], v[5]
    fx, fy, fz, nx, ny, nz = hv[0], hv[1], hv[2], hv[3], hv[4], hv[5]
    out[0] += wy * fz - wz * fy
    out[1] += wz * fx - wx * fz
    out[2] += wx * fy - wy * fx
    out[3] += wy * nz - wz * ny + vy * fz - vz * fy
    out[4] += wz * nx - wx * nz + vz * fx - vx * fz
    out[5] += wx * ny - wy * nx + vx * fy - vy * fx


@njit(cache=True)
def rnea(tree: tuple, ws: tuple, v: np.ndarray, a: np.ndarray, gravity_on: float, fext: np.ndarray, tau: np.ndarray) -> None:
    """Generalized forces ``M a + C v + gravity_on * G - J' fext`` (no friction).

    Needs :func:`kinematics` for the current angles first. ``fext`` is
    (nb + 1, 6): the external wrench on each body in its own frame at its
    origin, row ``nb`` for the base.
    """
    parent, _, _, axis, inertia, base_inertia, has_base, armature, _, g = tree
    X, vel, acc, frc = ws[2], ws[3], ws[4], ws[5]
    nb = parent.shape[0]
    off = 2 if has_base == 1 else 0
    v0 = np.zeros(6)
    a0 = np.zeros(6)
    a0[2] = g * gravity_on
    if has_base == 1:
        v0[0] = v[0]
        v0[5] = v[1]
        a0[0] = a[0]
        a0[5] = a[1]
    tmp = np.empty(6)
    for i in range(nb):
        qd = v[off + i]
        qdd = a[off + i]
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        if parent[i] < 0:
            _motion_to_child(X, i, v0, tmp)
        else:
            _motion_to_child(X, i, vel[parent[i]], tmp)
        for r in range(6):
            vel[i, r] = tmp[r]
        vel[i, 3] += ux * qd
        vel[i, 4] += uy * qd
        vel[i, 5] += uz * qd
        if parent[i] < 0:
            _motion_to_child(X, i, a0, tmp)
        else:
            _motion_to_child(X, i, acc[parent[i]], tmp)
        # v x (S qd) with S qd = [0; u qd]
        sx, sy, sz = ux * qd, uy * qd, uz * qd
        vx, vy, vz, wx, wy, wz = vel[i, 0], vel[i, 1], vel[i, 2], vel[i, 3], vel[i, 4], vel[i, 5]
        acc[i, 0] = tmp[0] + (vy * sz - vz * sy)
        acc[i, 1] = tmp[1] + (vz * sx - vx * sz)
        acc[i, 2] = tmp[2] + (vx * sy - vy * sx)
        acc[i, 3] = tmp[3] + ux * qdd + (wy * sz - wz * sy)
        acc[i, 4] = tmp[4] + uy * qdd + (wz * sx - wx * sz)
        acc[i, 5] = tmp[5] + uz * qdd + (wx * sy - wy * sx)
        _inertia_force(inertia[i], acc[i], vel[i], frc[i])
        for r in range(6):
            frc[i, r] -= fext[i, r]
    f0 = np.zeros(6)
    for i in range(nb - 1, -1, -1):
        tau[off + i] = axis[i, 0] * frc[i, 3] + axis[i, 1] * frc[i, 4] + axis[i, 2] * frc[i, 5] + armature[off + i] * a[off + i]
        if parent[i] < 0:
            _force_to_parent_add(X, i, frc[i], f0)
        else:
            _force_to_parent_add(X, i, frc[i], frc[parent[i]])
    if has_base == 1:
        _inertia_force(base_inertia, a0, v0, tmp)
        for r in range(6):
            f0[r] += tmp[r] - fext[nb, r]
        tau[0] = f0[0]
        tau[1] = f0[5]


@njit(cache=True)
def crba(tree: tuple, ws: tuple, M: np.ndarray) -> None:
    """Mass matrix (armature included) into ``M``; needs :func:`kinematics` first."""
    parent, _, _, axis, inertia, base_inertia, has_base, armature, _, _ = tree
    X, Ic, Ic0 = ws[2], ws[6], ws[7]
    nb = parent.shape[0]
    off = 2 if has_base == 1 else 0
    for r in range(6):
        for c in range(6):
            Ic0[r, c] = base_inertia[r, c]
    for i in range(nb):
        for r in range(6):
            for c in range(6):
                Ic[i, r, c] = inertia[i, r, c]
    tmp = np.empty((6, 6))
    for i in range(nb - 1, -1, -1):
        # X' Ic X
        for r in range(6):
            for c in range(6):
                s = 0.0
                for k in range(6):
                    s += Ic[i, r, k] * X[i, k, c]
                tmp[r, c] = s
        target = Ic0 if parent[i] < 0 else Ic[parent[i]]
        for r in range(6):
            for c in range(6):
                s = 0.0
                for k in range(6):
                    s += X[i, k, r] * tmp[k, c]
                target[r, c] += s
    F = np.empty(6)
    G = np.empty(6)
    for i in range(nb):
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        for r in range(6):
            F[r] = Ic[i, r, 3] * ux + Ic[i, r, 4] * uy + Ic[i, r, 5] * uz
        M[off + i, off + i] = ux * F[3] + uy * F[4] + uz * F[5] + armature[off + i]
        j = i
        while True:
            for r in range(6):
                G[r] = 0.0
            _force_to_parent_add(X, j, F, G)
            for r in range(6):
                F[r] = G[r]
            pj = parent[j]
            if pj < 0:
                break
            j = pj
            val = axis[j, 0] * F[3] + axis[j, 1] * F[4] + axis[j, 2] * F[5]
            M[off + j, off + i] = val
            M[off + i, off + j] = val
        if has_base == 1:
            M[0, off + i] = F[0]
            M[off + i, 0] = F[0]
            M[1, off + i] = F[5]
            M[off + i, 1] = F[5]
    if has_base == 1:
        M[0, 0] = Ic0[0, 0]
        M[1, 1] = Ic0[5, 5]
        M[0, 1] = Ic0[0, 5]
        M[1, 0] = Ic0[5, 0]


@njit(cache=True)
def cholesky_solve(M: np.ndarray, b: np.ndarray, L: np.ndarray, x: np.ndarray) -> bool:
    """Solve ``M x = b`` for symmetric positive definite ``M``; False if not SPD."""
    n = M.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return True


@njit(cache=True)
def forward_dynamics(tree: tuple, ws: tuple, q_arm: np.ndarray, v: np.ndarray, tau: np.ndarray, fext: np.ndarray, vdot: np.ndarray) -> bool:
    """``vdot = M^-1 (tau - h - F v)`` with external wrenches ``fext``; False if M is not SPD."""
    friction = tree[8]
    nv = v.shape[0]
    kinematics(tree, q_arm, ws)
    h = ws[9]
    zero = np.zeros(nv)
    rnea(tree, ws, v, zero, 1.0, fext, h)
    rhs = np.empty(nv)
    for i in range(nv):
        rhs[i] = tau[i] - h[i] - friction[i] * v[i]
    M = ws[8]
    crba(tree, ws, M)
    return cholesky_solve(M, rhs, ws[10], vdot)

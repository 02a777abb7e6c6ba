"""Compiled rigid-body algorithms on a :class:`~sim.kernel.tree.CompiledTree`.

Spatial vectors use pinocchio's order: motion ``[v; w]``, force ``[f; n]``,
each in a body's own frame; a spatial inertia is (mass m, first moment
h = m c, rotational inertia about the body origin), so ``I [v; w] =
[m v - h x w; Ibar w + h x v]``. The root is either the fixed world (arm
alone) or the planar base reduced to ``[v, omega]`` (no side slip); the base
frame stays level, so gravity enters as an upward acceleration ``g`` of the
root (the usual RNEA trick). All functions write into the preallocated
arrays of :func:`workspace`, so a simulation step allocates nothing.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# indices into CompiledTree.as_tuple()
T_PARENT, T_ROT, T_TRANS, T_AXIS, T_MASS, T_MOMENT, T_INERTIA, T_HAS_BASE, T_ARMATURE, T_FRICTION, T_GRAVITY = range(11)
# indices into workspace()
W_R, W_P, W_VEL, W_ACC, W_FRC, W_CM, W_CH, W_CI, W_M, W_H, W_L, W_S6, W_SNV, W_FEXT, W_QARM, W_S33 = range(16)


def workspace(nb: int, nv: int) -> tuple:
    """Work arrays for one tree (see the W_* indices)."""
    return (
        np.zeros((nb, 3, 3)),  # R: child rotation in parent
        np.zeros((nb, 3)),  # p: child origin in parent
        np.zeros((nb + 1, 6)),  # body velocities (row nb: base)
        np.zeros((nb + 1, 6)),  # body accelerations
        np.zeros((nb + 1, 6)),  # body forces
        np.zeros(nb + 1),  # composite mass
        np.zeros((nb + 1, 3)),  # composite first moment
        np.zeros((nb + 1, 3, 3)),  # composite inertia about origin
        np.zeros((nv, nv)),  # M
        np.zeros(nv),  # h
        np.zeros((nv, nv)),  # Cholesky factor
        np.zeros((4, 6)),  # spatial scratch
        np.zeros((8, nv)),  # generalized scratch
        np.zeros((nb + 1, 6)),  # external wrenches
        np.zeros(max(nb, 1)),  # arm angles
        np.zeros((3, 3)),  # 3x3 scratch
    )


@njit(cache=True, inline="always")
def _cross(ax: float, ay: float, az: float, bx: float, by: float, bz: float) -> tuple[float, float, float]:
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True, inline="always")
def kinematics(tree: tuple, q_arm: np.ndarray, ws: tuple) -> None:
    """Child-in-parent rotation and translation of every body for the arm angles."""
    rot, trans, axis = tree[T_ROT], tree[T_TRANS], tree[T_AXIS]
    R, p = ws[W_R], ws[W_P]
    for i in range(rot.shape[0]):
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
            p[i, r] = trans[i, r]


@njit(cache=True, inline="always")
def _motion_to_child(R: np.ndarray, p: np.ndarray, i: int, m: np.ndarray, out: np.ndarray) -> None:
    """out = X_i m: w_c = R' w, v_c = R' (v + w x p)."""
    wx, wy, wz = m[3], m[4], m[5]
    cx, cy, cz = _cross(wx, wy, wz, p[i, 0], p[i, 1], p[i, 2])
    vx, vy, vz = m[0] + cx, m[1] + cy, m[2] + cz
    for r in range(3):
        out[r] = R[i, 0, r] * vx + R[i, 1, r] * vy + R[i, 2, r] * vz
        out[3 + r] = R[i, 0, r] * wx + R[i, 1, r] * wy + R[i, 2, r] * wz


@njit(cache=True, inline="always")
def _force_to_parent_add(R: np.ndarray, p: np.ndarray, i: int, f: np.ndarray, out: np.ndarray) -> None:
    """out += X_i' f: f_p = R f, n_p = R n + p x f_p."""
    fx = R[i, 0, 0] * f[0] + R[i, 0, 1] * f[1] + R[i, 0, 2] * f[2]
    fy = R[i, 1, 0] * f[0] + R[i, 1, 1] * f[1] + R[i, 1, 2] * f[2]
    fz = R[i, 2, 0] * f[0] + R[i, 2, 1] * f[1] + R[i, 2, 2] * f[2]
    cx, cy, cz = _cross(p[i, 0], p[i, 1], p[i, 2], fx, fy, fz)
    out[0] += fx
    out[1] += fy
    out[2] += fz
    out[3] += R[i, 0, 0] * f[3] + R[i, 0, 1] * f[4] + R[i, 0, 2] * f[5] + cx
    out[4] += R[i, 1, 0] * f[3] + R[i, 1, 1] * f[4] + R[i, 1, 2] * f[5] + cy
    out[5] += R[i, 2, 0] * f[3] + R[i, 2, 1] * f[4] + R[i, 2, 2] * f[5] + cz


@njit(cache=True, inline="always")
def _inertia_force(m: float, h: np.ndarray, Ib: np.ndarray, a: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """out = I a + v x* (I v)."""
    hx, hy, hz = h[0], h[1], h[2]
    # I v
    c1 = _cross(hx, hy, hz, v[3], v[4], v[5])
    c2 = _cross(hx, hy, hz, v[0], v[1], v[2])
    lx, ly, lz = m * v[0] - c1[0], m * v[1] - c1[1], m * v[2] - c1[2]
    kx = Ib[0, 0] * v[3] + Ib[0, 1] * v[4] + Ib[0, 2] * v[5] + c2[0]
    ky = Ib[1, 0] * v[3] + Ib[1, 1] * v[4] + Ib[1, 2] * v[5] + c2[1]
    kz = Ib[2, 0] * v[3] + Ib[2, 1] * v[4] + Ib[2, 2] * v[5] + c2[2]
    # I a
    d1 = _cross(hx, hy, hz, a[3], a[4], a[5])
    d2 = _cross(hx, hy, hz, a[0], a[1], a[2])
    # v x* (l, k) = (w x l, w x k + v x l)
    e1 = _cross(v[3], v[4], v[5], lx, ly, lz)
    e2 = _cross(v[3], v[4], v[5], kx, ky, kz)
    e3 = _cross(v[0], v[1], v[2], lx, ly, lz)
    out[0] = m * a[0] - d1[0] + e1[0]
    out[1] = m * a[1] - d1[1] + e1[1]
    out[2] = m * a[2] - d1[2] + e1[2]
    out[3] = Ib[0, 0] * a[3] + Ib[0, 1] * a[4] + Ib[0, 2] * a[5] + d2[0] + e2[0] + e3[0]
    out[4] = Ib[1, 0] * a[3] + Ib[1, 1] * a[4] + Ib[1, 2] * a[5] + d2[1] + e2[1] + e3[1]
    out[5] = Ib[2, 0] * a[3] + Ib[2, 1] * a[4] + Ib[2, 2] * a[5] + d2[2] + e2[2] + e3[2]


@njit(cache=True, inline="always")
def rnea(tree: tuple, ws: tuple, v: np.ndarray, a: np.ndarray, gravity_on: float, fext: np.ndarray, tau: np.ndarray) -> None:
    """Generalized forces ``M a + C v + gravity_on * G - J' fext`` (no friction).

    Needs :func:`kinematics` for the current angles first. ``fext`` is
    (nb + 1, 6): the external wrench on each body in its own frame at its
    origin, row ``nb`` for the base.
    """
    parent, axis = tree[T_PARENT], tree[T_AXIS]
    mass, moment, inertia = tree[T_MASS], tree[T_MOMENT], tree[T_INERTIA]
    has_base, armature, g = tree[T_HAS_BASE], tree[T_ARMATURE], tree[T_GRAVITY]
    R, p, vel, acc, frc, tmp = ws[W_R], ws[W_P], ws[W_VEL], ws[W_ACC], ws[W_FRC], ws[W_S6][0]
    nb = parent.shape[0]
    off = 2 if has_base == 1 else 0
    for r in range(6):
        vel[nb, r] = 0.0
        acc[nb, r] = 0.0
        frc[nb, r] = 0.0
    acc[nb, 2] = g * gravity_on
    if has_base == 1:
        vel[nb, 0] = v[0]
        vel[nb, 5] = v[1]
        acc[nb, 0] = a[0]
        acc[nb, 5] = a[1]
    for i in range(nb):
        qd = v[off + i]
        qdd = a[off + i]
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        pr = nb if parent[i] < 0 else parent[i]
        _motion_to_child(R, p, i, vel[pr], tmp)
        for r in range(6):
            vel[i, r] = tmp[r]
        vel[i, 3] += ux * qd
        vel[i, 4] += uy * qd
        vel[i, 5] += uz * qd
        _motion_to_child(R, p, i, acc[pr], tmp)
        sx, sy, sz = ux * qd, uy * qd, uz * qd
        c1 = _cross(vel[i, 0], vel[i, 1], vel[i, 2], sx, sy, sz)
        c2 = _cross(vel[i, 3], vel[i, 4], vel[i, 5], sx, sy, sz)
        acc[i, 0] = tmp[0] + c1[0]
        acc[i, 1] = tmp[1] + c1[1]
        acc[i, 2] = tmp[2] + c1[2]
        acc[i, 3] = tmp[3] + ux * qdd + c2[0]
        acc[i, 4] = tmp[4] + uy * qdd + c2[1]
        acc[i, 5] = tmp[5] + uz * qdd + c2[2]
        _inertia_force(mass[i], moment[i], inertia[i], acc[i], vel[i], frc[i])
        for r in range(6):
            frc[i, r] -= fext[i, r]
    if has_base == 1:
        _inertia_force(mass[nb], moment[nb], inertia[nb], acc[nb], vel[nb], frc[nb])
        for r in range(6):
            frc[nb, r] -= fext[nb, r]
    for i in range(nb - 1, -1, -1):
        tau[off + i] = axis[i, 0] * frc[i, 3] + axis[i, 1] * frc[i, 4] + axis[i, 2] * frc[i, 5] + armature[off + i] * a[off + i]
        pr = nb if parent[i] < 0 else parent[i]
        _force_to_parent_add(R, p, i, frc[i], frc[pr])
    if has_base == 1:
        tau[0] = frc[nb, 0]
        tau[1] = frc[nb, 5]


@njit(cache=True, inline="always")
def crba(tree: tuple, ws: tuple, M: np.ndarray) -> None:
    """Mass matrix (armature included) into ``M``; needs :func:`kinematics` first."""
    parent, axis = tree[T_PARENT], tree[T_AXIS]
    mass, moment, inertia = tree[T_MASS], tree[T_MOMENT], tree[T_INERTIA]
    has_base, armature = tree[T_HAS_BASE], tree[T_ARMATURE]
    R, p, cm, ch, cI, F = ws[W_R], ws[W_P], ws[W_CM], ws[W_CH], ws[W_CI], ws[W_S6][1]
    nb = parent.shape[0]
    off = 2 if has_base == 1 else 0
    for i in range(nb + 1):
        cm[i] = mass[i]
        for r in range(3):
            ch[i, r] = moment[i, r]
            for c in range(3):
                cI[i, r, c] = inertia[i, r, c]
    for i in range(nb - 1, -1, -1):
        pr = nb if parent[i] < 0 else parent[i]
        m = cm[i]
        # h' = R h ; I' = R I R' + m (|p|^2 1 - p p') + 2 (p.h') 1 - p h'' - h' p'
        hx = R[i, 0, 0] * ch[i, 0] + R[i, 0, 1] * ch[i, 1] + R[i, 0, 2] * ch[i, 2]
        hy = R[i, 1, 0] * ch[i, 0] + R[i, 1, 1] * ch[i, 1] + R[i, 1, 2] * ch[i, 2]
        hz = R[i, 2, 0] * ch[i, 0] + R[i, 2, 1] * ch[i, 1] + R[i, 2, 2] * ch[i, 2]
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        pp = px * px + py * py + pz * pz
        ph = px * hx + py * hy + pz * hz
        Ti = ws[W_S33]
        for k in range(3):  # Ti = cI R'
            for c in range(3):
                Ti[k, c] = cI[i, k, 0] * R[i, c, 0] + cI[i, k, 1] * R[i, c, 1] + cI[i, k, 2] * R[i, c, 2]
        for r in range(3):
            pr_r = px if r == 0 else (py if r == 1 else pz)
            hr = hx if r == 0 else (hy if r == 1 else hz)
            for c in range(3):
                pc = px if c == 0 else (py if c == 1 else pz)
                hc = hx if c == 0 else (hy if c == 1 else hz)
                val = R[i, r, 0] * Ti[0, c] + R[i, r, 1] * Ti[1, c] + R[i, r, 2] * Ti[2, c]
                val += -m * pr_r * pc - pr_r * hc - hr * pc
                if r == c:
                    val += m * pp + 2.0 * ph
                cI[pr, r, c] += val
        cm[pr] += m
        ch[pr, 0] += hx + m * px
        ch[pr, 1] += hy + m * py
        ch[pr, 2] += hz + m * pz
    for i in range(nb):
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        # F = Ic S, S = [0; u]: f = -h x u, n = Ibar u
        c = _cross(ch[i, 0], ch[i, 1], ch[i, 2], ux, uy, uz)
        F[0], F[1], F[2] = -c[0], -c[1], -c[2]
        for r in range(3):
            F[3 + r] = cI[i, r, 0] * ux + cI[i, r, 1] * uy + cI[i, r, 2] * uz
        M[off + i, off + i] = ux * F[3] + uy * F[4] + uz * F[5] + armature[off + i]
        j = i
        G = ws[W_S6][2]
        while True:
            for r in range(6):
                G[r] = 0.0
            _force_to_parent_add(R, p, j, F, G)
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
        M[0, 0] = cm[nb]
        M[1, 1] = cI[nb, 2, 2]
        M[0, 1] = -ch[nb, 1]
        M[1, 0] = -ch[nb, 1]


@njit(cache=True, inline="always")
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
    friction = tree[T_FRICTION]
    nv = v.shape[0]
    kinematics(tree, q_arm, ws)
    h = ws[W_H]
    scratch = ws[W_SNV]
    zero = scratch[0]
    rhs = scratch[1]
    for i in range(nv):
        zero[i] = 0.0
    rnea(tree, ws, v, zero, 1.0, fext, h)
    for i in range(nv):
        rhs[i] = tau[i] - h[i] - friction[i] * v[i]
    M = ws[W_M]
    crba(tree, ws, M)
    return cholesky_solve(M, rhs, ws[W_L], vdot)

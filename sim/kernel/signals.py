"""Compiled references, disturbances and sensor samples.

Reference kinds (per axis, parameters in one row of ``params``):

=====  ============  =========================================================
code   kind          params
=====  ============  =========================================================
0      hold          value
1      step          t0, y0, y1
2      exponential   t0, y0, y1, tau       (y1 + (y0 - y1) exp(-(t - t0)/tau))
3      ramp          t0, y0, rate, t1      (rate from t0 to t1, then hold)
4      min-jerk      t0, y0, y1, T         (quintic, zero v and a at both ends)
5      waypoints     n, t_1..t_n, y_1..y_n (min-jerk between successive points)
6      fourier       t0, y0, w, L, a_1..a_L, b_1..b_L
                     (y0 + sum_l a_l sin(l w s) + b_l (1 - cos(l w s)), s = t - t0)
=====  ============  =========================================================

Disturbance rows: ``[kind, target, t0, t1, fx, fy, fz, nx, ny, nz, px, py, pz]``;
kind 0 = generalized force ``fx`` on axis ``target``; kind 1 = wrench (world
axes, force at point ``p`` in the body frame) on body ``target`` (arm body
index, or ``nb`` for the base).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sim.kernel.dynamics import B_PARENT, BODY, G_TD, H_NB, H_NV, HEADER, INLINE, INNER, ws_layout

REF_HOLD, REF_STEP, REF_EXPONENTIAL, REF_RAMP, REF_MINJERK, REF_WAYPOINTS = 0, 1, 2, 3, 4, 5
REF_FOURIER = 6
DIST_AXIS, DIST_BODY = 0, 1
DIST_COLUMNS = 13


@njit(cache=True)
def _minjerk(t: float, t0: float, y0: float, y1: float, T: float) -> tuple[float, float, float]:
    if t <= t0:
        return y0, 0.0, 0.0
    if t >= t0 + T:
        return y1, 0.0, 0.0
    s = (t - t0) / T
    d = y1 - y0
    s2 = s * s
    s3 = s2 * s
    p = y0 + d * (10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2)
    v = d / T * (30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2)
    a = d / (T * T) * (60.0 * s - 180.0 * s2 + 120.0 * s3)
    return p, v, a


@njit(cache=True)
def _fourier(t: float, prm: np.ndarray) -> tuple[float, float, float]:
    t0, y0, w, n = prm[0], prm[1], prm[2], int(prm[3])
    if t <= t0:
        return y0, 0.0, 0.0
    s = t - t0
    p, v, a = y0, 0.0, 0.0
    for k in range(n):
        lw = (k + 1) * w
        sn, cs = np.sin(lw * s), np.cos(lw * s)
        ak, bk = prm[4 + k], prm[4 + n + k]
        p += ak * sn + bk * (1.0 - cs)
        v += lw * (ak * cs + bk * sn)
        a += lw * lw * (bk * cs - ak * sn)
    return p, v, a


@njit(cache=True)
def reference_axis(kind: int, prm: np.ndarray, t: float) -> tuple[float, float, float]:
    """Position, velocity and acceleration of one axis's reference at ``t`` (s)."""
    if kind == 0:
        return prm[0], 0.0, 0.0
    if kind == 1:
        return (prm[2] if t >= prm[0] else prm[1]), 0.0, 0.0
    if kind == 2:
        t0, y0, y1, tau = prm[0], prm[1], prm[2], prm[3]
        if t < t0:
            return y0, 0.0, 0.0
        e = np.exp(-(t - t0) / tau)
        d = y1 - y0
        return y1 - d * e, d / tau * e, -d / (tau * tau) * e
    if kind == 3:
        t0, y0, rate, t1 = prm[0], prm[1], prm[2], prm[3]
        if t < t0:
            return y0, 0.0, 0.0
        if t >= t1:
            return y0 + rate * (t1 - t0), 0.0, 0.0
        return y0 + rate * (t - t0), rate, 0.0
    if kind == 4:
        return _minjerk(t, prm[0], prm[1], prm[2], prm[3])
    if kind == 6:
        return _fourier(t, prm)
    n = int(prm[0])
    if t <= prm[1]:
        return prm[1 + n], 0.0, 0.0
    for k in range(n - 1):
        ta, tb = prm[1 + k], prm[2 + k]
        if t < tb:
            return _minjerk(t, ta, prm[1 + n + k], prm[2 + n + k], tb - ta)
    return prm[2 * n], 0.0, 0.0


@njit(cache=True)
def reference(kinds: np.ndarray, params: np.ndarray, t: float, r: np.ndarray, rd: np.ndarray, rdd: np.ndarray) -> None:
    """All axes' references at ``t`` into ``r``, ``rd``, ``rdd``."""
    for i in range(kinds.shape[0]):
        p, v, a = reference_axis(kinds[i], params[i], t)
        r[i] = p
        rd[i] = v
        rdd[i] = a


@njit(**INLINE)
def reference_rows(kinds: np.ndarray, params: np.ndarray, t: float, out: np.ndarray, row: int) -> None:
    """All axes' references at ``t`` (s) into rows ``row``, ``row + 1``, ``row + 2`` of ``out`` (p, v, a)."""
    for i in range(kinds.shape[0]):
        p, v, a = reference_axis(kinds[i], params[i], t)
        out[row, i] = p
        out[row + 1, i] = v
        out[row + 2, i] = a


@njit(**INNER)
def clear_disturbances(tree: np.ndarray, ws: np.ndarray) -> None:
    """Zero the disturbance inputs (fext block, row G_TD) of the workspace of ``tree``."""
    nb, nv = int(tree[H_NB]), int(tree[H_NV])
    _, _, _, o_fext, _, _, _, o_gen, _, _, _, _ = ws_layout(nb, nv)
    for i in range(nv):
        ws[o_gen + G_TD * nv + i] = 0.0
    for i in range(6 * (nb + 1)):
        ws[o_fext + i] = 0.0


@njit(**INNER)
def disturbance_forces(dist: np.ndarray, t: float, tree: np.ndarray, ws: np.ndarray, phi: float) -> None:
    """Active disturbances at ``t`` (s) into the workspace of ``tree``.

    Axis forces go to the generalized scratch row G_TD, body wrenches (in each
    body's frame at its origin) to the fext block. Needs the kinematics of the
    current angles (the rotations at the start of the workspace); ``phi`` is
    the base heading (rad).
    """
    nb, nv = int(tree[H_NB]), int(tree[H_NV])
    _, _, _, o_fext, _, _, _, o_gen, o_rw, _, _, _ = ws_layout(nb, nv)
    o_td = o_gen + G_TD * nv
    for i in range(nv):
        ws[o_td + i] = 0.0
    for i in range(6 * (nb + 1)):
        ws[o_fext + i] = 0.0
    any_body = False
    if dist.shape[0] == 0:
        return
    active = False
    for row in range(dist.shape[0]):
        if dist[row, 2] <= t < dist[row, 3]:
            active = True
    if not active:
        return
    # world rotation of each body (row-major 3x3 blocks): Rz(phi) for the base, then the chain
    c, s = np.cos(phi), np.sin(phi)
    w = o_rw + 9 * nb
    ws[w], ws[w + 1], ws[w + 2] = c, -s, 0.0
    ws[w + 3], ws[w + 4], ws[w + 5] = s, c, 0.0
    ws[w + 6], ws[w + 7], ws[w + 8] = 0.0, 0.0, 1.0
    for row in range(dist.shape[0]):
        if t < dist[row, 2] or t >= dist[row, 3]:
            continue
        if dist[row, 0] == 0:
            ws[o_td + int(dist[row, 1])] += dist[row, 4]
            continue
        if not any_body:
            for i in range(nb):
                wp = o_rw + 9 * int(tree[HEADER + BODY * i + B_PARENT])
                wi = o_rw + 9 * i
                for a in range(3):
                    for b in range(3):
                        acc = 0.0
                        for k in range(3):
                            acc += ws[wp + 3 * a + k] * ws[9 * i + 3 * k + b]
                        ws[wi + 3 * a + b] = acc
        any_body = True
        body = int(dist[row, 1])
        wb = o_rw + 9 * body
        d4, d5, d6, d7, d8, d9 = dist[row, 4], dist[row, 5], dist[row, 6], dist[row, 7], dist[row, 8], dist[row, 9]
        f0 = ws[wb] * d4 + ws[wb + 3] * d5 + ws[wb + 6] * d6
        f1 = ws[wb + 1] * d4 + ws[wb + 4] * d5 + ws[wb + 7] * d6
        f2 = ws[wb + 2] * d4 + ws[wb + 5] * d5 + ws[wb + 8] * d6
        n0 = ws[wb] * d7 + ws[wb + 3] * d8 + ws[wb + 6] * d9
        n1 = ws[wb + 1] * d7 + ws[wb + 4] * d8 + ws[wb + 7] * d9
        n2 = ws[wb + 2] * d7 + ws[wb + 5] * d8 + ws[wb + 8] * d9
        px, py, pz = dist[row, 10], dist[row, 11], dist[row, 12]
        fe = o_fext + 6 * body
        ws[fe] += f0
        ws[fe + 1] += f1
        ws[fe + 2] += f2
        ws[fe + 3] += n0 + py * f2 - pz * f1
        ws[fe + 4] += n1 + pz * f0 - px * f2
        ws[fe + 5] += n2 + px * f1 - py * f0

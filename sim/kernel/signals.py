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
=====  ============  =========================================================

Disturbance rows: ``[kind, target, t0, t1, fx, fy, fz, nx, ny, nz, px, py, pz]``;
kind 0 = generalized force ``fx`` on axis ``target``; kind 1 = wrench (world
axes, force at point ``p`` in the body frame) on body ``target`` (arm body
index, or ``nb`` for the base).
"""

from __future__ import annotations

import numpy as np
from numba import njit

REF_HOLD, REF_STEP, REF_EXPONENTIAL, REF_RAMP, REF_MINJERK, REF_WAYPOINTS = 0, 1, 2, 3, 4, 5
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


@njit(cache=True, inline="always")
def disturbance_forces(
    dist: np.ndarray, t: float, R: np.ndarray, parent: np.ndarray, phi: float, tau_axis: np.ndarray, fext: np.ndarray
) -> None:
    """Active disturbances at ``t``: axis forces into ``tau_axis``, wrenches into ``fext``.

    ``R`` holds each body's rotation in its parent (from the kinematics of the
    current angles), ``phi`` the base heading (rad).
    """
    nb = R.shape[0]
    for i in range(tau_axis.shape[0]):
        tau_axis[i] = 0.0
    for i in range(fext.shape[0]):
        for c in range(6):
            fext[i, c] = 0.0
    any_body = False
    if dist.shape[0] == 0:
        return
    active = False
    for row in range(dist.shape[0]):
        if dist[row, 2] <= t < dist[row, 3]:
            active = True
    if not active:
        return
    # world rotation of each body: Rz(phi) for the base, then the chain
    Rw = np.empty((nb + 1, 3, 3))
    c, s = np.cos(phi), np.sin(phi)
    Rw[nb, 0, 0], Rw[nb, 0, 1], Rw[nb, 0, 2] = c, -s, 0.0
    Rw[nb, 1, 0], Rw[nb, 1, 1], Rw[nb, 1, 2] = s, c, 0.0
    Rw[nb, 2, 0], Rw[nb, 2, 1], Rw[nb, 2, 2] = 0.0, 0.0, 1.0
    for row in range(dist.shape[0]):
        d = dist[row]
        if t < d[2] or t >= d[3]:
            continue
        if d[0] == 0:
            tau_axis[int(d[1])] += d[4]
            continue
        if not any_body:
            for i in range(nb):
                pr = nb if parent[i] < 0 else parent[i]
                for a in range(3):
                    for b in range(3):
                        acc = 0.0
                        for k in range(3):
                            acc += Rw[pr, a, k] * R[i, k, b]
                        Rw[i, a, b] = acc
        any_body = True
        body = int(d[1])
        f = np.empty(3)
        n = np.empty(3)
        for a in range(3):
            f[a] = Rw[body, 0, a] * d[4] + Rw[body, 1, a] * d[5] + Rw[body, 2, a] * d[6]
            n[a] = Rw[body, 0, a] * d[7] + Rw[body, 1, a] * d[8] + Rw[body, 2, a] * d[9]
        px, py, pz = d[10], d[11], d[12]
        fext[body, 0] += f[0]
        fext[body, 1] += f[1]
        fext[body, 2] += f[2]
        fext[body, 3] += n[0] + py * f[2] - pz * f[1]
        fext[body, 4] += n[1] + pz * f[0] - px * f[2]
        fext[body, 5] += n[2] + px * f[1] - py * f[0]

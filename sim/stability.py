"""Will a discrete (zero-order hold) loop hold these gains? Linearised check.

Around a configuration q0 at rest, the plant is linearised as
``M q'' + F q' + K_g q = tau`` (K_g = dG/dq, by central differences of the
model's gravity) and discretised exactly with a zero-order hold over the
control period. PD feeds back ``tau = -Kp q - Kd v_m``; CTP with its model
cancels M, F and K_g, leaving ``q'' = -Kp q - Kd v_m``. ``v_m`` is the true
velocity (ideal sensors) or the backward difference of positions (encoders),
which adds one sample of state. The loop holds when the spectral radius of
the closed-loop transition matrix is below 1. Gravity's configuration
dependence and Coriolis terms are left out, so this is a warning, not a
proof.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from robot.model import DynamicsModel


@dataclass(frozen=True)
class StabilityReport:
    """Spectral radius of the linearised discrete loop (< 1: it holds)."""

    spectral_radius: float
    stable: bool

    def message(self) -> str:
        if self.stable:
            return f"the discrete loop holds these gains (spectral radius {self.spectral_radius:.3f})"
        return (f"the discrete loop cannot hold these gains at this rate (spectral radius {self.spectral_radius:.3g} > 1): "
                "lower Kd (and Kp) or use continuous control")


def gravity_stiffness(model: DynamicsModel, q0: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """dG/dq on the axis positions (nv x nv); base positions do not enter G."""
    nv = model.nv
    K = np.zeros((nv, nv))
    offset = 1 if model.has_base else 0  # q has x, y before phi; axis i>=1 maps to q[i+1]
    for j in range(nv):
        if model.has_base and j == 0:
            continue  # path length: no gravity
        qi = j + offset
        qp, qm = q0.copy(), q0.copy()
        qp[qi] += step
        qm[qi] -= step
        K[:, j] = (model.gravity(qp) - model.gravity(qm)) / (2.0 * step)
    return K


def discrete_loop_stability(model: DynamicsModel, q0: np.ndarray, kp: np.ndarray, kd: np.ndarray, dt: float,
                            controller: str = "pd", encoder: bool = False) -> StabilityReport:
    """Spectral radius of the linearised closed loop at ``q0`` (see module doc)."""
    nv = model.nv
    if controller == "pd":
        M = model.mass_matrix(q0)
        Minv = np.linalg.inv(M)
        A = np.block([[np.zeros((nv, nv)), np.eye(nv)],
                      [-Minv @ gravity_stiffness(model, q0), -Minv @ np.diag(model.friction_coefficients())]])
        B = np.vstack((np.zeros((nv, nv)), Minv))
    else:
        A = np.block([[np.zeros((nv, nv)), np.eye(nv)], [np.zeros((nv, nv)), np.zeros((nv, nv))]])
        B = np.vstack((np.zeros((nv, nv)), np.eye(nv)))
    n = 2 * nv
    big = np.zeros((n + nv, n + nv))
    big[:n, :n] = A * dt
    big[:n, n:] = B * dt
    E = expm(big)
    Ad, Bd = E[:n, :n], E[:n, n:]
    Kp, Kd = np.diag(kp), np.diag(kd)
    if not encoder:
        K = np.hstack((Kp, Kd))
        Acl = Ad - Bd @ K
    else:
        # state [q_k, v_k, q_{k-1}], command -Kp q_k - Kd (q_k - q_{k-1}) / dt
        Acl = np.zeros((n + nv, n + nv))
        Acl[:n, :n] = Ad
        Acl[:n, :nv] -= Bd @ (Kp + Kd / dt)
        Acl[:n, n:] += Bd @ (Kd / dt)
        Acl[n:, :nv] = np.eye(nv)
    radius = float(np.max(np.abs(np.linalg.eigvals(Acl))))
    return StabilityReport(radius, radius < 1.0)

"""The arm's joint-torque regressor: tau = Y(q, qd, qdd) theta.

Standard parameters, per link (pinocchio's order, in the joint frame):
``m, m*cx, m*cy, m*cz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz``; then per joint the
armature (rotor inertia, kg*m^2), viscous friction (N*m*s/rad) and, when
asked, Coulomb friction (N*m, times sign(qd)). ``Y`` comes from pinocchio's
``computeJointTorqueRegressor``.

Physical parameters: each link of the thesis's model is a thin uniform rod of
known length, so its ten standard parameters are its mass times a fixed
geometric vector (COM at mid-length, m*l^2/12 across). In these parameters a
mass >= 0 gives a physically consistent link (positive-definite inertia, COM
inside the link) by construction: the LMI-free way to physical consistency
used here. ``physical_map`` gives that matrix from the model itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robot.model import DynamicsModel

LINK_FIELDS = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
JOINTS = ("waist", "shoulder", "elbow")


def standard_names(coulomb: bool = False) -> list[str]:
    """Names of the standard-parameter columns."""
    names = [f"{f}_{j}" for j in JOINTS for f in LINK_FIELDS]
    names += [f"armature_{j}" for j in JOINTS] + [f"viscous_{j}" for j in JOINTS]
    if coulomb:
        names += [f"coulomb_{j}" for j in JOINTS]
    return names


def standard_regressor(model: DynamicsModel, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                       coulomb: bool = False) -> np.ndarray:
    """Regressor (N, 3, p) of the standard parameters over N samples (q, qd, qdd: (N, 3))."""
    pm = model.pin_model
    data = pm.createData()
    n = q.shape[0]
    p = 36 + (3 if coulomb else 0)
    Y = np.zeros((n, 3, p))
    eye = np.eye(3)
    for k in range(n):
        Y[k, :, :30] = pin.computeJointTorqueRegressor(pm, data, q[k], qd[k], qdd[k])
    Y[:, :, 30:33] = qdd[:, :, None] * eye
    Y[:, :, 33:36] = qd[:, :, None] * eye
    if coulomb:
        Y[:, :, 36:39] = np.sign(qd)[:, :, None] * eye
    return Y


def standard_parameters(model: DynamicsModel, coulomb: bool = False) -> np.ndarray:
    """The model's own standard-parameter vector (the truth for a simulated log)."""
    pm = model.pin_model
    inertial = np.concatenate([pm.inertias[j].toDynamicParameters() for j in range(1, pm.njoints)])
    extra = [np.asarray(pm.armature, dtype=float), np.asarray(model.friction_coefficients(), dtype=float)[-3:]]
    if coulomb:
        extra.append(np.zeros(3))
    return np.concatenate([inertial, *extra])


def physical_names(coulomb: bool = False) -> list[str]:
    """Names of the physical parameters (link masses, armatures, friction)."""
    names = ["arm.m1", "arm.m2", "arm.m3"] + [f"armature_{j}" for j in JOINTS] + [f"friction_{j}" for j in JOINTS]
    if coulomb:
        names += [f"coulomb_{j}" for j in JOINTS]
    return names


def physical_map(model: DynamicsModel, coulomb: bool = False) -> np.ndarray:
    """Matrix G (p_std, p_phys): standard parameters = G @ physical parameters (rods of known geometry)."""
    pm = model.pin_model
    p = 36 + (3 if coulomb else 0)
    G = np.zeros((p, p - 27))
    for j in range(3):
        dyn = pm.inertias[j + 1].toDynamicParameters()
        G[10 * j : 10 * j + 10, j] = dyn / dyn[0]
    G[30:, 3:] = np.eye(p - 30)
    return G


@dataclass
class BaseParameters:
    """Identifiable combinations of the standard parameters (QR with column pivoting).

    beta = theta[independent] + K @ theta[dependent]; columns of zero effect
    (``unidentifiable``) appear in no combination.
    """

    independent: np.ndarray
    dependent: np.ndarray
    K: np.ndarray
    unidentifiable: list[str]
    names: list[str]

    def map(self, theta: np.ndarray) -> np.ndarray:
        """Base parameters of a standard vector."""
        return theta[self.independent] + self.K @ theta[self.dependent]

    def expressions(self, tol: float = 1e-9) -> list[str]:
        """A readable formula of each base parameter."""
        out = []
        for i, col in enumerate(self.independent):
            terms = [self.names[col]]
            for k, dep in enumerate(self.dependent):
                c = self.K[i, k]
                if abs(c) > tol:
                    terms.append(f"{c:+.4g}*{self.names[dep]}")
            out.append(" ".join(terms))
        return out


def base_parameters(Y: np.ndarray, names: list[str], rel_tol: float = 1e-6) -> BaseParameters:
    """Base parameters of a stacked regressor (rows, p) by QR with column pivoting."""
    from scipy.linalg import qr

    norms = np.linalg.norm(Y, axis=0)
    scale = np.where(norms > 0, norms, 1.0)
    _, R, piv = qr(Y / scale, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    rank = int(np.sum(diag > rel_tol * diag[0]))
    indep = np.sort(piv[:rank])
    dep = np.array([c for c in range(Y.shape[1]) if c not in set(indep)], dtype=int)
    # Express the dependent columns through the independent ones: Y_d = Y_i @ X, so beta_i = theta_i + X theta_d.
    X, *_ = np.linalg.lstsq(Y[:, indep], Y[:, dep], rcond=None) if dep.size else (np.zeros((rank, 0)),)
    unident = [names[c] for c in dep if norms[c] <= rel_tol * norms.max()]
    return BaseParameters(indep, dep, np.asarray(X), unident, names)

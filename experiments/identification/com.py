"""Where the shoulder's and the elbow's COM lie along their links, identified with the masses.

With the COM free, a rod link's standard parameters are ``m * [1, c e, I_c/m + c^2 (1 - e e')]`` (``e`` the
rod's direction, ``c`` the COM's distance from the joint, ``I_c`` the rod's inertia about its COM): linear in
the mass for a given ``c``, not in ``c``. The data tell the first moments ``m c`` through gravity (the elbow's
``m3 c3``; the shoulder's ``m2 c2 + m3 a2``) and the masses through the inertias; the COM fractions are found by
variable projection: for each candidate ``(c2, c3)`` the masses, armatures and friction are the linear least-squares
solution, and the fractions minimise its weighted residual (bounded, ``scipy.optimize.minimize``). The waist's COM
lies on the waist axis, where it changes no torque: it stays the prior's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear, minimize

from experiments.identification.regressor import physical_map
from robot.model import DynamicsModel, load_arm

SEPARATE_SE = 0.05
"""Largest standard error of a COM fraction for it (and the link's mass) to count as identified apart; beyond,
only the link's first moment m*c is (its inertia about the joint mixes with the rotor's armature)."""
BOUNDS = (0.02, 0.98)
"""Search range of a COM fraction (of the link's length from its joint)."""
FREE = (1, 2)
"""Links whose COM is identified: shoulder and elbow."""


@dataclass
class ComFit:
    """Identified COM fractions (shoulder, elbow), their standard errors and the model built with them."""

    fractions: tuple[float, float]
    std_errors: tuple[float | None, float | None]
    model: DynamicsModel
    first_moments: tuple[float, float] = (0.0, 0.0)
    """m * c of the shoulder and the elbow (kg*m, c the COM's distance from the joint)."""
    first_moment_errors: tuple[float | None, float | None] = (None, None)


def with_coms(prior: DynamicsModel, fractions: tuple[float, float]) -> DynamicsModel:
    """The prior's arm with the shoulder's and the elbow's COM at ``fractions`` of their links."""
    arm = prior.params.arm
    coms = list(arm.com_fraction)
    for link, f in zip(FREE, fractions, strict=True):
        coms[link] = float(f)
    params = prior.params.model_copy(update={"arm": arm.model_copy(update={"com_fraction": coms})})
    return load_arm(params)


def fit_coms(Y: np.ndarray, b: np.ndarray, w: np.ndarray, prior: DynamicsModel, ok: np.ndarray,
             coulomb: bool = False) -> ComFit:
    """Variable projection over the COM fractions. ``Y`` (rows, 3, p) the standard regressor, ``b`` the torques
    (flattened), ``w`` fixed row weights, ``ok`` the physical columns the data tell apart (solved with >= 0)."""
    rows = Y.reshape(-1, Y.shape[2])

    def design(fr: np.ndarray) -> np.ndarray:
        return (rows @ physical_map(with_coms(prior, (float(fr[0]), float(fr[1]))), coulomb))[:, ok] * w[:, None]

    bw = b * w

    def cost(fr: np.ndarray) -> float:
        sol = lsq_linear(design(fr), bw, bounds=(0.0, np.inf), method="bvls", tol=1e-12)
        return float(sol.cost)

    start = np.array([prior.params.arm.com_fraction[k] for k in FREE])
    res = minimize(cost, start, method="Nelder-Mead", bounds=[BOUNDS, BOUNDS],
                   options={"xatol": 1e-6, "fatol": 1e-14, "maxiter": 400})
    fr = np.clip(res.x, *BOUNDS)
    # standard errors from the Gauss-Newton curvature of the whole problem (fractions and linear parameters)
    A = design(fr)
    theta = lsq_linear(A, bw, bounds=(0.0, np.inf), method="bvls", tol=1e-12).x
    r = bw - A @ theta
    step = 1e-5
    cols = []
    for k in range(2):
        d = np.zeros(2)
        d[k] = step
        cols.append((design(fr + d) @ theta - design(fr - d) @ theta) / (2 * step))
    J = np.column_stack([*cols, A])
    sigma2 = float(r @ r) / max(J.shape[0] - J.shape[1], 1)
    lengths = (prior.params.arm.a2, prior.params.arm.a3)
    mass_col = {link: int(np.sum(ok[:link])) if ok[link] else None for link in FREE}  # mass of link j: column j
    moments = tuple(float(theta[mass_col[link]] * fr[k] * lengths[k]) if mass_col[link] is not None else 0.0
                    for k, link in enumerate(FREE))
    try:
        cov = sigma2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return ComFit((float(fr[0]), float(fr[1])), (None, None), with_coms(prior, (float(fr[0]), float(fr[1]))),
                      moments)  # type: ignore[arg-type]
    se: tuple[float | None, float | None] = (float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1])))
    moment_se: list[float | None] = []
    for k, link in enumerate(FREE):
        col = mass_col[link]
        if col is None:
            moment_se.append(None)
            continue
        g = np.zeros(J.shape[1])  # gradient of m c l in (fractions, linear parameters)
        g[k], g[2 + col] = theta[col] * lengths[k], fr[k] * lengths[k]
        moment_se.append(float(np.sqrt(max(g @ cov @ g, 0.0))))
    return ComFit((float(fr[0]), float(fr[1])), se, with_coms(prior, (float(fr[0]), float(fr[1]))),
                  moments, tuple(moment_se))  # type: ignore[arg-type]

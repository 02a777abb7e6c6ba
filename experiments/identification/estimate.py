"""Weighted, bounded least squares with standard errors and identifiability."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import qr
from scipy.optimize import lsq_linear

from experiments.identification.diagnostics import correlation_time

IDENT_TOL = 1e-6
"""A column is unidentifiable when its pivoted-QR diagonal, relative to the largest, is below this
(on column-normalised regressors): the data do not tell it apart from the others."""


@dataclass
class Estimate:
    """One parameter: value and standard error, or ``None`` for both when unidentifiable."""

    name: str
    value: float | None
    std_error: float | None
    identifiable: bool
    truth: float | None = None
    note: str = ""

    def as_dict(self) -> dict:
        rel = None
        if self.value is not None and self.truth not in (None, 0.0):
            rel = (self.value - self.truth) / abs(self.truth)  # type: ignore[operator]
        return {"name": self.name, "value": self.value, "std_error": self.std_error, "identifiable": self.identifiable,
                "truth": self.truth, "relative_error": rel, "note": self.note}


def identifiable_columns(A: np.ndarray, tol: float = IDENT_TOL) -> np.ndarray:
    """Boolean mask of the columns of ``A`` that the data can tell apart (pivoted QR, normalised columns)."""
    norms = np.linalg.norm(A, axis=0)
    ok = norms > tol * max(norms.max(), 1e-300)
    mask = np.zeros(A.shape[1], dtype=bool)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return mask
    _, R, piv = qr(A[:, idx] / norms[idx], mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    mask[idx[piv[d > tol * d[0]]]] = True
    return mask


def condition_number(A: np.ndarray) -> float:
    """2-norm condition number of ``A`` with its columns scaled to unit norm (scale-free)."""
    norms = np.linalg.norm(A, axis=0)
    return float(np.linalg.cond(A / np.where(norms > 0, norms, 1.0)))


def bounded_wls(A: np.ndarray, b: np.ndarray, groups: np.ndarray, lower: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least squares with lower bounds.

    Rows fall in ``groups`` (e.g. one per joint); a first ordinary solve gives
    each group's residual standard deviation, whose inverse weights the rows.
    Returns (theta, standard errors, weights per row). Standard errors come
    from the weighted normal matrix, sigma^2 (A_w' A_w)^-1, as for the
    unconstrained solution (a bound that is active is reported by the caller), scaled by the residuals'
    integrated autocorrelation time (:func:`~experiments.identification.diagnostics.correlation_time`).
    """
    theta0, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = b - A @ theta0
    w = np.ones_like(b)
    for g in np.unique(groups):
        sel = groups == g
        sd = float(np.sqrt(np.mean(r[sel] ** 2)))
        w[sel] = 1.0 / max(sd, 1e-12)
    Aw, bw = A * w[:, None], b * w
    sol = lsq_linear(Aw, bw, bounds=(lower, np.full_like(lower, np.inf)), method="bvls", tol=1e-12)
    theta = sol.x
    rw = bw - Aw @ theta
    dof = max(Aw.shape[0] - Aw.shape[1], 1)
    sigma2 = float(rw @ rw) / dof
    # correlated residuals count as fewer samples: the longest group's integrated autocorrelation time
    tau = max(correlation_time(rw[groups == g]) for g in np.unique(groups))
    cov = sigma2 * np.linalg.inv(Aw.T @ Aw) * tau
    return theta, np.sqrt(np.diag(cov)), w

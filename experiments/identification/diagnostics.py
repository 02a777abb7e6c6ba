"""Checks that an identified parameter is what the log says, not an artefact of the fit.

A least-squares standard error ``sqrt(sigma^2 (A'A)^-1)`` assumes independent residuals. Logs sampled at
1 kHz and low-passed at a few hertz have residuals correlated over tens of samples, and a model that
misses an effect (the arm's reaction, a filter's lag) leaves residuals correlated over the whole
manoeuvre: the textbook error then understates the real one many times. Three checks:

* :func:`honest_fit`: the standard errors scaled by the residuals' integrated autocorrelation time
  (the number of samples per independent one), so correlated residuals do not count as many;
* :func:`held_out`: fit on alternate time blocks, predict the others. The prediction error must stay
  within what the fit's residual and its parameters' standard errors imply (``PREDICTION_FACTOR``; or
  under ``PREDICTION_FLOOR`` of the signal),
  and the two halves' estimates within ``Z_LIMIT`` standard errors of each other;
* a second fit with the filter's cut-off doubled (in the caller): an estimate that moves more than
  ``Z_LIMIT`` standard errors depends on the filter, not on the robot.

A parameter that fails its comparison, or whose standard error exceeds ``PRECISION`` of its value, is
reported ``not identifiable``; the reported standard error is never below half the halves' difference or
the cut-off's shift.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Z_LIMIT = 3.0
"""two estimates of one parameter disagree when they differ by more than this many combined standard errors"""
PREDICTION_FACTOR = 2.0
"""the held-out rms prediction error may exceed the one the fit implies by at most this factor"""
PREDICTION_FLOOR = 0.01
"""... or stay below this fraction of the held-out signal's rms (a noise-free log's fit implies almost no
error; predicting the force to 1 % is far inside the 5 % a usable parameter needs)"""
AGREE_RELATIVE = 0.01
"""... unless they lie within this fraction of each other (a shift far inside the 5 % a model needs, however
many standard errors a very precise fit makes of it)"""
PRECISION = 0.05
"""an estimate whose standard error exceeds this fraction of its value is reported not identifiable"""
BLOCK_S = 1.0
"""s: length of the alternate blocks of :func:`held_out`"""


def agree(a: float, b: float, se_a: float, se_b: float) -> tuple[bool, float]:
    """(whether two estimates of one parameter agree, their difference in combined standard errors)."""
    z = abs(a - b) / max(float(np.hypot(se_a, se_b)), 1e-300)
    return z <= Z_LIMIT or abs(a - b) <= AGREE_RELATIVE * max(abs(a), abs(b)), z


@dataclass(frozen=True)
class Diagnostic:
    """One check of an identification: its name, whether it passed, and the numbers behind it."""

    name: str
    passed: bool
    detail: str

    def as_dict(self) -> dict:
        return {"name": self.name, "passed": bool(self.passed), "detail": self.detail}


def correlation_time(r: np.ndarray) -> float:
    """Integrated autocorrelation time of the residuals ``r`` (samples, >= 1): 1 + 2 sum of the
    autocorrelations up to the first one below 0.05 (the count of samples per independent one)."""
    r = np.asarray(r, dtype=float) - float(np.mean(r))
    n = r.size
    var = float(r @ r)
    if n < 4 or var <= 0.0:
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[: n // 4] / var
    below = np.flatnonzero(acf < 0.05)
    stop = int(below[0]) if below.size else acf.size
    return max(1.0, 1.0 + 2.0 * float(np.sum(acf[1:stop])))


def honest_fit(A: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least squares ``y = A theta``: (theta, standard errors scaled for correlated residuals, residual rms)."""
    theta, *_ = np.linalg.lstsq(A, y, rcond=None)
    r = y - A @ theta
    sigma2 = float(r @ r) / max(A.shape[0] - A.shape[1], 1)
    cov = sigma2 * np.linalg.pinv(A.T @ A) * correlation_time(r)
    return theta, np.sqrt(np.abs(np.diag(cov))), float(np.sqrt(np.mean(r**2)))


@dataclass(frozen=True)
class HeldOut:
    """Alternate-block fits: the halves' estimates and standard errors, and the prediction check."""

    theta: tuple[np.ndarray, np.ndarray]
    se: tuple[np.ndarray, np.ndarray]
    prediction_rms: float
    expected_rms: float
    signal_rms: float

    @property
    def prediction_ok(self) -> bool:
        return self.prediction_rms <= max(PREDICTION_FACTOR * self.expected_rms, PREDICTION_FLOOR * self.signal_rms)

    def z(self) -> np.ndarray:
        """Per parameter, the halves' difference in combined standard errors."""
        return np.abs(self.theta[0] - self.theta[1]) / np.maximum(np.hypot(self.se[0], self.se[1]), 1e-300)


def held_out(A: np.ndarray, y: np.ndarray, block: np.ndarray) -> HeldOut | None:
    """Fit on the even blocks (``block``: a block number per row), predict the odd ones, and the reverse.

    ``expected_rms``: the rms error the even fit implies on the odd rows (its residual variance plus
    the prediction's variance from its parameters' covariance). None when a half cannot be fitted."""
    halves = [block % 2 == 0, block % 2 == 1]
    if any(h.sum() <= 4 * A.shape[1] for h in halves):
        return None
    fits = []
    for h in halves:
        if np.linalg.matrix_rank(A[h]) < A.shape[1]:
            return None
        fits.append(honest_fit(A[h], y[h]))
    (t0, s0, rms0), (t1, s1, _) = fits
    odd = halves[1]
    cov0 = np.diag(s0**2)
    pred_var = float(np.mean(np.einsum("ij,jk,ik->i", A[odd], cov0, A[odd])))
    err = y[odd] - A[odd] @ t0
    return HeldOut((t0, t1), (s0, s1), float(np.sqrt(np.mean(err**2))), float(np.sqrt(rms0**2 + pred_var)),
                   float(np.sqrt(np.mean(y[odd] ** 2))))

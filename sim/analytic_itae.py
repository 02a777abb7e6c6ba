"""ITAE of the error equation e'' + Kd e' + Kp e = 0, in closed form (continuous, no limits).

With a perfect model, computed-torque control makes every axis's tracking
error obey e'' + Kd e' + Kp e = 0 from the reference's start t0 on. Before
t0 the error is zero; at t0 the reference sets the initial conditions:

* a step of size A: e(t0) = A, e'(t0) = 0 (the position cannot jump);
* the exponential A (1 - exp(-(t - t0)/tau)): e(t0) = 0, e'(t0) = A / tau
  (the reference's velocity jumps, the axis's does not; from then on its
  acceleration is fed forward).

ITAE = int_{t0}^{inf} (t - c) |e(t)| dt, with ``c`` the clock's origin
(0: the run's start, as the thesis's tables; t0: the clock started at the
switch). With s = t - t0 the error is a sum of terms s^m exp(lambda s); each
has the antiderivative exp(lambda s) sum_k (-1)^k m!/(m-k)! s^(m-k) /
lambda^(k+1). The error's zeros are known in closed form (at most one when
the roots are real, a periodic train when they are complex), so ITAE is the
sum over the sign-constant segments of the antiderivative's differences:
exact up to round-off (the under-damped train stops when the tail's bound
falls below 1e-16 of the sum).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Term = tuple[complex, int, complex]
"""(coefficient c, power m, rate lambda) of a term c s^m exp(lambda s) (the error is the sum's real part)."""


@dataclass(frozen=True)
class ErrorResponse:
    """The error e(s) = Re sum c s^m exp(lambda s) of e'' + kd e' + kp e = 0, s = t - t0 >= 0."""

    terms: tuple[Term, ...]
    zeros: tuple[float, ...]
    """Zeros s > 0 where e changes sign, ascending (under-damped: the first ones, then ``period``)."""
    period: float | None
    """s between sign changes of an under-damped error (None: at most one change)."""
    decay: float
    """The slowest decay rate (1/s); under-damped, |e(s)| <= ``envelope`` exp(-decay s)."""
    envelope: float

    def __call__(self, s: float) -> float:
        return sum((c * s**m * _exp(lam * s)).real for c, m, lam in self.terms)


def _exp(z: complex) -> complex:
    return complex(math.exp(z.real) * math.cos(z.imag), math.exp(z.real) * math.sin(z.imag))


def error_response(kp: float, kd: float, e0: float, de0: float) -> ErrorResponse:
    """e(s) with e(0) = ``e0``, e'(0) = ``de0`` (rad or m, and per s); ``kp`` > 0 (1/s^2), ``kd`` > 0 (1/s)."""
    if not (kp > 0.0 and kd > 0.0 and math.isfinite(kp) and math.isfinite(kd)):
        raise ValueError(f"kp and kd must be positive and finite (got kp={kp}, kd={kd})")
    sigma = kd / 2.0
    disc = sigma * sigma - kp
    scale = max(sigma * sigma, kp)
    if abs(disc) <= 1e-12 * scale:  # critically damped: (e0 + (de0 + sigma e0) s) exp(-sigma s)
        b = de0 + sigma * e0
        zeros = (-e0 / b,) if b != 0.0 and -e0 / b > 0.0 else ()
        terms: tuple[Term, ...] = ((complex(e0), 0, complex(-sigma)), (complex(b), 1, complex(-sigma)))
        return ErrorResponse(terms, zeros, None, sigma, abs(e0) + abs(b))
    if disc > 0.0:  # over-damped: two real rates
        root = math.sqrt(disc)
        l1, l2 = -sigma + root, -sigma - root  # l1 the slow one
        c1 = (de0 - l2 * e0) / (l1 - l2)
        c2 = e0 - c1
        zeros = ()
        if c1 != 0.0 and -c2 / c1 > 0.0:
            s = math.log(-c2 / c1) / (l1 - l2)
            zeros = (s,) if s > 0.0 else ()
        terms = ((complex(c1), 0, complex(l1)), (complex(c2), 0, complex(l2)))
        return ErrorResponse(terms, zeros, None, -l1, abs(c1) + abs(c2))
    omega = math.sqrt(-disc)  # under-damped: exp(-sigma s) (a cos ws + b sin ws) = Re((a - ib) exp((-sigma + iw) s))
    a, b = e0, (de0 + sigma * e0) / omega
    phase = math.atan2(b, a)  # e = R exp(-sigma s) cos(w s - phase)
    first = (phase + math.pi / 2.0) / omega
    while first <= 0.0:
        first += math.pi / omega
    terms = ((complex(a, -b), 0, complex(-sigma, omega)),)
    return ErrorResponse(terms, (first,), math.pi / omega, sigma, math.hypot(a, b))


def _antiderivative(terms: tuple[Term, ...], n: int, s: float) -> float:
    """Re of an antiderivative of s^n e(s) at ``s``."""
    total = 0j
    for c, m, lam in terms:
        p = m + n
        acc = 0j
        fact = 1.0
        for k in range(p + 1):
            if k > 0:
                fact *= p - k + 1  # p! / (p - k)!
            acc += (-1) ** k * fact * s ** (p - k) / lam ** (k + 1)
        total += c * _exp(lam * s) * acc
    return total.real


def itae_of_response(resp: ErrorResponse, offset: float) -> float:
    """int_0^inf (s + offset) |e(s)| ds, ``offset`` >= 0 (s): the segments' closed forms summed."""
    if offset < 0.0:
        raise ValueError("offset must be >= 0 (the clock cannot start after the reference)")

    def F(s: float) -> float:
        return _antiderivative(resp.terms, 1, s) + offset * _antiderivative(resp.terms, 0, s)

    def tail(s: float) -> float:  # under-damped: int_s^inf (u + offset) R exp(-sigma u) du bounds the rest
        d = resp.decay
        return resp.envelope * math.exp(-d * s) * ((s + offset) / d + 1.0 / d**2)

    total, lo = 0.0, 0.0
    if resp.period is None:
        for z in (*resp.zeros, math.inf):
            hi = F(z) if math.isfinite(z) else 0.0  # every term decays: the antiderivative's limit is 0
            total += abs(hi - F(lo))
            lo = z
        return total
    z = resp.zeros[0]
    while True:
        total += abs(F(z) - F(lo))
        lo, z = z, z + resp.period
        if tail(lo) <= 1e-16 * total:
            return total


def ctp_itae(kp: float, kd: float, reference: str, t0: float = 1.0, change: float = 1.0, tau: float = 0.1,
             clock: float = 0.0) -> float:
    """ITAE (rad*s or m*s) of a perfect-model CTP on ``reference`` ('step' or 'exponential', of size
    ``change`` from ``t0`` s, time constant ``tau`` s) with the ITAE clock started at ``clock`` s <= t0."""
    if reference == "step":
        e0, de0 = change, 0.0
    elif reference == "exponential":
        e0, de0 = 0.0, change / tau
    else:
        raise ValueError(f"reference: 'step' or 'exponential', got {reference!r}")
    if clock > t0:
        raise ValueError(f"clock: must start at or before the reference ({clock} > t0 = {t0})")
    return itae_of_response(error_response(kp, kd, e0, de0), t0 - clock)

"""The thesis's annex A.2 closed forms for the 3-DOF arm, in plain numpy.

Transcribed term by term from the printed annex (same term order, same
grouping), with these corrections, each marked ``TYPO`` where it is applied:

* G(2), G(3): the printout writes ``a1`` (which does not exist in the DH
  table; the waist link length is d1) where the elbow link length a3 is meant.
* C(2,1): the third term's factor printed ``0 a1^2`` is ``th1_d^2`` (the same
  term appears in C(3,1) with ``th1_d^2``).
* F: printed ``[b3 th3_d, b2 th2_d, b1 th1_d]``; it is ``[b1 th1_d, b2 th2_d,
  b3 th3_d]``.

Everything else is as printed. It was checked by hand against Lagrange's
equations for thin uniform rods (COM at mid-length, m l^2 / 12 across, 0
along), with r(s) the distance of a rod point from the waist axis:

* M(1,1) = m2 a2^2 c2^2 / 3 + m3 (a2^2 c2^2 + a2 a3 c2 c23 + a3^2 c23^2 / 3);
  link 1 lies on the waist axis and adds nothing. The printed expression
  expands to exactly this (c23^2 = 2 c2^2 c3^2 - 2 s2 s3 c2 c3 + 1 - c2^2 - c3^2).
* M(2:3, 2:3) is the planar two-rod matrix, M(1,2) = M(1,3) = 0.
* M does not depend on th1, so (C qd)(1) = th1_d (dM11/dth2 th2_d + dM11/dth3 th3_d),
  (C qd)(2) = -1/2 dM11/dth2 th1_d^2 - m3 a2 a3 s3 (th2_d th3_d + th3_d^2 / 2),
  (C qd)(3) = -1/2 dM11/dth3 th1_d^2 + m3 a2 a3 s3 th2_d^2 / 2;
  the printed C(1,1), C(2,1) (after the fix above) and C(3,1) expand to these.
* G(2) = g (m2 a2 c2 / 2 + m3 (a2 c2 + a3 c23 / 2)), G(3) = g m3 a3 c23 / 2.

:func:`lagrange_reference` implements those compact forms; the tests check the
transcription against them, and the model against the transcription.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from robot.params import RobotParams

FloatArray = np.ndarray


@dataclass(frozen=True)
class ArmConstants:
    """Annex A.1 numbers (m, kg, N*m*s/rad, m/s^2)."""

    d1: float
    a2: float
    a3: float
    m1: float
    m2: float
    m3: float
    b1: float
    b2: float
    b3: float
    g: float

    @classmethod
    def from_params(cls, params: RobotParams) -> ArmConstants:
        """From a :class:`robot.params.RobotParams` (only reads its numbers)."""
        arm = params.arm
        b1, b2, b3 = arm.friction
        return cls(arm.d1, arm.a2, arm.a3, arm.m1, arm.m2, arm.m3, b1, b2, b3, params.gravity)


def mass_matrix(k: ArmConstants, q: FloatArray) -> FloatArray:
    """Annex A.2 M(q), M(1,1) as printed (no rotor inertia)."""
    _, th2, th3 = np.asarray(q, dtype=float)
    a2, a3, m2, m3 = k.a2, k.a3, k.m2, k.m3
    c2, s2, c3, s3 = np.cos(th2), np.sin(th2), np.cos(th3), np.sin(th3)
    m11 = (
        -1.0 / 3.0 * c2**2 * a3**2 * m3
        - 1.0 / 3.0 * c3**2 * a3**2 * m3
        + c3 * a3 * m3 * c2**2 * a2
        + a2**2 * m3 * c2**2
        + 1.0 / 3.0 * m3 * a3**2
        + 2.0 / 3.0 * a3**2 * m3 * c2**2 * c3**2
        + 1.0 / 3.0 * a2**2 * m2 * c2**2
        - 2.0 / 3.0 * s2 * s3 * a3**2 * m3 * c2 * c3
        - s2 * s3 * a3 * m3 * c2 * a2
    )
    m22 = 1.0 / 3.0 * m3 * a3**2 + a2**2 * m3 + a3 * m3 * c3 * a2 + 1.0 / 3.0 * m2 * a2**2
    m23 = 1.0 / 3.0 * m3 * a3**2 + 1.0 / 2.0 * a3 * m3 * c3 * a2
    m33 = 1.0 / 3.0 * m3 * a3**2
    return np.array([[m11, 0.0, 0.0], [0.0, m22, m23], [0.0, m23, m33]])


def coriolis_vector(k: ArmConstants, q: FloatArray, qd: FloatArray) -> FloatArray:
    """Annex A.2 C(q, qd) qd: the printed C(1,1), C(2,1), C(3,1)."""
    _, th2, th3 = np.asarray(q, dtype=float)
    th1d, th2d, th3d = np.asarray(qd, dtype=float)
    a2, a3, m2, m3 = k.a2, k.a3, k.m2, k.m3
    c2, s2, c3, s3 = np.cos(th2), np.sin(th2), np.cos(th3), np.sin(th3)
    # printed: C(1,1) = -1/3 th1_d (...)
    bracket = (
        6.0 * s3 * a2 * m3 * c2**2 * a3 * th2d
        + 3.0 * s3 * a2 * m3 * c2**2 * a3 * th3d
        - 2.0 * c3 * a3**2 * m3 * s3 * th2d
        - 2.0 * c3 * a3**2 * m3 * s3 * th3d
        + 6.0 * c2 * a2**2 * m3 * s2 * th2d
        - 2.0 * c2 * a3**2 * m3 * s2 * th2d
        - 2.0 * c2 * a3**2 * m3 * s2 * th3d
        - 3.0 * a2 * m3 * s3 * a3 * th2d
        + 2.0 * c2 * s2 * m2 * a2**2 * th2d
        + 3.0 * c2 * a2 * m3 * s2 * a3 * th3d * c3
        + 6.0 * c2 * c3 * a3 * m3 * s2 * th2d * a2
        + 4.0 * c2 * a3**2 * m3 * s2 * c3**2 * th2d
        + 4.0 * c2 * a3**2 * m3 * s2 * c3**2 * th3d
        + 4.0 * c3 * a3**2 * m3 * c2**2 * s3 * th2d
        + 4.0 * c3 * a3**2 * m3 * c2**2 * s3 * th3d
    )
    c11 = -1.0 / 3.0 * th1d * bracket
    c21 = (
        a3 * m3 * c2**2 * s3 * a2 * th1d**2
        - s3 * a2 * m3 * a3 * th2d * th3d
        # TYPO: printed "... sin(th3) 0 a1^2"; the factor is th1_d^2.
        + 2.0 / 3.0 * a3**2 * m3 * c2**2 * c3 * s3 * th1d**2
        + 2.0 / 3.0 * a3**2 * m3 * c2 * s2 * c3**2 * th1d**2
        - 1.0 / 3.0 * a3**2 * m3 * c2 * s2 * th1d**2
        - 1.0 / 3.0 * a3**2 * m3 * c3 * s3 * th1d**2
        + a2**2 * m3 * c2 * s2 * th1d**2
        - 1.0 / 2.0 * s3 * a2 * m3 * a3 * th3d**2
        - 1.0 / 2.0 * a3 * m3 * s3 * a2 * th1d**2
        + 1.0 / 3.0 * s2 * th1d**2 * m2 * a2**2 * c2
        + a3 * m3 * c2 * s2 * c3 * a2 * th1d**2
    )
    c31 = (
        2.0 / 3.0 * a3**2 * m3 * c2**2 * c3 * s3 * th1d**2
        + 2.0 / 3.0 * a3**2 * m3 * c2 * s2 * c3**2 * th1d**2
        - 1.0 / 3.0 * a3**2 * m3 * c2 * s2 * th1d**2
        - 1.0 / 3.0 * a3**2 * m3 * c3 * s3 * th1d**2
        + 1.0 / 2.0 * a3 * m3 * c2**2 * s3 * a2 * th1d**2
        + 1.0 / 2.0 * a3 * m3 * s3 * a2 * th2d**2
        + 1.0 / 2.0 * a3 * m3 * c2 * s2 * c3 * a2 * th1d**2
    )
    return np.array([c11, c21, c31])


def gravity_vector(k: ArmConstants, q: FloatArray) -> FloatArray:
    """Annex A.2 G(q)."""
    _, th2, th3 = np.asarray(q, dtype=float)
    a2, a3, m2, m3, g = k.a2, k.a3, k.m2, k.m3, k.g
    c2, s2, c3, s3 = np.cos(th2), np.sin(th2), np.cos(th3), np.sin(th3)
    # TYPO: G(2) and G(3) print "a1" for the elbow link length a3.
    g2 = -1.0 / 2.0 * g * (a3 * m3 * s2 * s3 - c2 * c3 * a3 * m3 - a2 * m2 * c2 - 2.0 * c2 * a2 * m3)
    g3 = -1.0 / 2.0 * a3 * m3 * g * (s2 * s3 - c2 * c3)
    return np.array([0.0, g2, g3])


def friction_vector(k: ArmConstants, qd: FloatArray) -> FloatArray:
    """Annex A.2 F."""
    th1d, th2d, th3d = np.asarray(qd, dtype=float)
    # TYPO: printed in reversed order [b3 th3_d, b2 th2_d, b1 th1_d].
    return np.array([k.b1 * th1d, k.b2 * th2d, k.b3 * th3d])


def inverse_dynamics(
    k: ArmConstants, q: FloatArray, qd: FloatArray, qdd: FloatArray, armature: FloatArray | None = None
) -> FloatArray:
    """tau = (M + diag(armature)) qdd + C qd + G + F."""
    M = mass_matrix(k, q)
    if armature is not None:
        M = M + np.diag(np.asarray(armature, dtype=float))
    return M @ np.asarray(qdd, dtype=float) + coriolis_vector(k, q, qd) + gravity_vector(k, q) + friction_vector(k, qd)


def forward_dynamics(
    k: ArmConstants, q: FloatArray, qd: FloatArray, tau: FloatArray, armature: FloatArray | None = None
) -> FloatArray:
    """qdd = (M + diag(armature))^-1 (tau - C qd - G - F)."""
    M = mass_matrix(k, q)
    if armature is not None:
        M = M + np.diag(np.asarray(armature, dtype=float))
    rhs = np.asarray(tau, dtype=float) - coriolis_vector(k, q, qd) - gravity_vector(k, q) - friction_vector(k, qd)
    return np.linalg.solve(M, rhs)


def lagrange_reference(k: ArmConstants, q: FloatArray, qd: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Compact hand-derived (M, C qd, G) from Lagrange's equations (see module docstring)."""
    _, th2, th3 = np.asarray(q, dtype=float)
    th1d, th2d, th3d = np.asarray(qd, dtype=float)
    a2, a3, m2, m3, g = k.a2, k.a3, k.m2, k.m3, k.g
    c2, s2, s3 = np.cos(th2), np.sin(th2), np.sin(th3)
    c23, s23 = np.cos(th2 + th3), np.sin(th2 + th3)
    m11 = m2 * a2**2 * c2**2 / 3.0 + m3 * (a2**2 * c2**2 + a2 * a3 * c2 * c23 + a3**2 * c23**2 / 3.0)
    dm11_d2 = -2.0 * (m2 / 3.0 + m3) * a2**2 * c2 * s2 - m3 * a2 * a3 * (s2 * c23 + c2 * s23) - 2.0 / 3.0 * m3 * a3**2 * c23 * s23
    dm11_d3 = -m3 * a2 * a3 * c2 * s23 - 2.0 / 3.0 * m3 * a3**2 * c23 * s23
    h = m3 * a2 * a3 * s3
    c3 = np.cos(th3)
    m22 = m2 * a2**2 / 3.0 + m3 * (a2**2 + a3**2 / 3.0 + a2 * a3 * c3)
    m23 = m3 * (a3**2 / 3.0 + a2 * a3 * c3 / 2.0)
    M = np.array([[m11, 0.0, 0.0], [0.0, m22, m23], [0.0, m23, m3 * a3**2 / 3.0]])
    cqd = np.array(
        [
            th1d * (dm11_d2 * th2d + dm11_d3 * th3d),
            -0.5 * dm11_d2 * th1d**2 - h * (th2d * th3d + 0.5 * th3d**2),
            -0.5 * dm11_d3 * th1d**2 + 0.5 * h * th2d**2,
        ]
    )
    G = np.array([0.0, g * (m2 * a2 * c2 / 2.0 + m3 * (a2 * c2 + a3 * c23 / 2.0)), g * m3 * a3 * c23 / 2.0])
    return M, cqd, G

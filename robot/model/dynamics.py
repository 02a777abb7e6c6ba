"""One dynamics interface over a pinocchio model, reduced onto quasi-velocities.

A model with a mobile base uses pinocchio's planar root joint, whose velocity
``[vx, vy, wz]`` is expressed in the base frame. The no-side-slip constraint
``vy = 0`` is imposed by a constant selection ``T`` (pinocchio velocity =
``T @ v``): because ``T`` is constant in base-frame coordinates, the reduced
equations are exactly ``(T' M T) v_dot + T' h(q, T v) = T' tau`` (the lateral
constraint force does no work on ``v``). See docs/models.md for how this
differs from the thesis's Newton-Euler derivation.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from robot.params import RobotParams

FloatArray = np.ndarray


@dataclass(frozen=True)
class BodyWrench:
    """A force (N) and torque (N*m) in world axes, the force acting at ``point``
    (m, in the body's own frame)."""

    force: Sequence[float] = (0.0, 0.0, 0.0)
    torque: Sequence[float] = (0.0, 0.0, 0.0)
    point: Sequence[float] = (0.0, 0.0, 0.0)


@dataclass
class DynamicsModel:
    """Rigid-body dynamics ``M(q) v_dot + h(q, v) + F v = B u + f_ext``.

    Attributes:
        name: ``"arm"``, ``"base"`` or ``"mobile_manipulator"``.
        params: the robot numbers the model was built from.
        pin_model: the pinocchio model (built from the generated URDF).
        q_names, v_names: the state layout (see :mod:`robot.model`).
        actuator_names: the order of ``u``.
        axis_names: one control axis per velocity coordinate.
        has_base: whether the first coordinates are the planar base.
    """

    name: str
    params: RobotParams
    pin_model: pin.Model
    q_names: tuple[str, ...]
    v_names: tuple[str, ...]
    actuator_names: tuple[str, ...]
    axis_names: tuple[str, ...]
    has_base: bool
    has_arm: bool
    _B: FloatArray
    _friction: FloatArray
    _T: FloatArray = field(init=False)
    _local: threading.local = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._local = threading.local()
        nv_pin = self.pin_model.nv
        T = np.zeros((nv_pin, self.nv))
        if self.has_base:
            T[0, 0] = 1.0  # vx <- v
            T[2, 1] = 1.0  # wz <- omega
            T[3:, 2:] = np.eye(nv_pin - 3)
        else:
            T[:, :] = np.eye(nv_pin)
        self._T = T

    @property
    def _data(self) -> pin.Data:
        """Pinocchio's work data, one per thread (models are shared between sessions)."""
        data = getattr(self._local, "data", None)
        if data is None:
            data = self._local.data = self.pin_model.createData()
        return data

    # ----- layout -------------------------------------------------------
    @property
    def nq(self) -> int:
        """Number of generalized positions."""
        return len(self.q_names)

    @property
    def nv(self) -> int:
        """Number of quasi-velocities (and of control axes)."""
        return len(self.v_names)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Arm joint names, in ``q`` order (empty for the base)."""
        return tuple(n for n in self.pin_model.names[1:] if n != "root_joint")

    @property
    def body_names(self) -> tuple[str, ...]:
        """Bodies that accept an external wrench."""
        return tuple(f.name for f in self.pin_model.frames if f.type == pin.FrameType.BODY)

    def arm_slice(self) -> slice:
        """Where the arm joints sit in ``v`` (and, shifted by one, in ``q``)."""
        return slice(2, 5) if self.has_base else slice(0, 3)

    # ----- conversions --------------------------------------------------
    def pin_configuration(self, q: FloatArray) -> FloatArray:
        """Pinocchio configuration vector for ``q`` (planar joint as cos/sin)."""
        q = np.asarray(q, dtype=float)
        if not self.has_base:
            return q.copy()
        x, y, phi = q[0], q[1], q[2]
        return np.concatenate(([x, y, np.cos(phi), np.sin(phi)], q[3:]))

    def pin_velocity(self, v: FloatArray) -> FloatArray:
        """Pinocchio velocity for quasi-velocities ``v`` (side slip zero)."""
        return self._T @ np.asarray(v, dtype=float)

    def configuration_rate(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """``dq/dt`` from ``v``: ``x_d = v cos(phi)``, ``y_d = v sin(phi)``, ``phi_d = omega``."""
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        if not self.has_base:
            return v.copy()
        phi = q[2]
        return np.concatenate(([v[0] * np.cos(phi), v[0] * np.sin(phi), v[1]], v[2:]))

    # ----- dynamics -----------------------------------------------------
    def mass_matrix(self, q: FloatArray) -> FloatArray:
        """Reduced mass matrix ``T' M T`` (nv x nv), armature included."""
        M = pin.crba(self.pin_model, self._data, self.pin_configuration(q))
        M = np.triu(M) + np.triu(M, 1).T
        return self._T.T @ M @ self._T

    def bias(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """``C(q, v) v + G(q)`` on the quasi-velocities, friction excluded."""
        h = pin.nonLinearEffects(self.pin_model, self._data, self.pin_configuration(q), self.pin_velocity(v))
        return self._T.T @ h

    def gravity(self, q: FloatArray) -> FloatArray:
        """``G(q)``: generalized gravity forces."""
        g = pin.computeGeneralizedGravity(self.pin_model, self._data, self.pin_configuration(q))
        return self._T.T @ g

    def friction(self, v: FloatArray) -> FloatArray:
        """Viscous friction forces ``F v`` (base Cv, Cw; joint b_i)."""
        return self._friction * np.asarray(v, dtype=float)

    def friction_coefficients(self) -> FloatArray:
        """Diagonal of ``F`` (N*s/m, N*m*s/rad)."""
        return self._friction.copy()

    def input_matrix(self) -> FloatArray:
        """``B``: actuator torques ``u`` -> generalized forces (thesis eq. 2.15 for the base)."""
        return self._B.copy()

    def forward_dynamics(
        self,
        q: FloatArray,
        v: FloatArray,
        u: FloatArray,
        f_ext: FloatArray | Mapping[str, BodyWrench] | None = None,
    ) -> FloatArray:
        """``v_dot`` for actuator torques ``u`` and external forces ``f_ext``.

        ``f_ext`` is either a generalized force vector (nv) or a mapping of body
        name to :class:`BodyWrench`.
        """
        tau = self._B @ np.asarray(u, dtype=float) + self._external(q, f_ext)
        rhs = tau - self.bias(q, v) - self.friction(v)
        return np.linalg.solve(self.mass_matrix(q), rhs)

    def inverse_dynamics(self, q: FloatArray, v: FloatArray, a: FloatArray) -> FloatArray:
        """Generalized forces ``M a + h + F v`` that produce ``v_dot = a``.

        Exact inverse of :meth:`forward_dynamics`: ``u = solve(B, tau)``.
        """
        pq, pv = self.pin_configuration(q), self.pin_velocity(v)
        tau = pin.rnea(self.pin_model, self._data, pq, pv, self.pin_velocity(a))  # armature included
        return self._T.T @ tau + self.friction(v)

    def generalized_force(self, q: FloatArray, body: str, wrench: BodyWrench) -> FloatArray:
        """Generalized force of a wrench on ``body`` (``J' w``, reduced)."""
        if not self.pin_model.existFrame(body):
            raise KeyError(f"unknown body {body!r}; bodies: {', '.join(self.body_names)}")
        fid = self.pin_model.getFrameId(body)
        pq = self.pin_configuration(q)
        pin.computeJointJacobians(self.pin_model, self._data, pq)
        pin.updateFramePlacements(self.pin_model, self._data)
        J = pin.getFrameJacobian(self.pin_model, self._data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        oMf = self._data.oMf[fid]
        point_world = oMf.act(np.asarray(wrench.point, dtype=float))
        r = point_world - oMf.translation
        force = np.asarray(wrench.force, dtype=float)
        torque = np.asarray(wrench.torque, dtype=float) + np.cross(r, force)
        return self._T.T @ (J.T @ np.concatenate((force, torque)))

    def _external(self, q: FloatArray, f_ext: FloatArray | Mapping[str, BodyWrench] | None) -> FloatArray:
        if f_ext is None:
            return np.zeros(self.nv)
        if isinstance(f_ext, Mapping):
            total = np.zeros(self.nv)
            for body, wrench in f_ext.items():
                total += self.generalized_force(q, body, wrench)
            return total
        f = np.asarray(f_ext, dtype=float)
        if f.shape != (self.nv,):
            raise ValueError(f"f_ext must have shape ({self.nv},), got {f.shape}")
        return f

    # ----- kinematics ---------------------------------------------------
    def body_placements(self, q: FloatArray) -> dict[str, tuple[FloatArray, FloatArray]]:
        """World pose of every body: name -> (position (3,), rotation (3, 3))."""
        pq = self.pin_configuration(q)
        pin.framesForwardKinematics(self.pin_model, self._data, pq)
        out: dict[str, tuple[FloatArray, FloatArray]] = {}
        for i, frame in enumerate(self.pin_model.frames):
            if frame.type == pin.FrameType.BODY:
                M = self._data.oMf[i]
                out[frame.name] = (M.translation.copy(), M.rotation.copy())
        return out

    def kinetic_energy(self, q: FloatArray, v: FloatArray) -> float:
        """``v' M v / 2`` (J)."""
        v = np.asarray(v, dtype=float)
        return 0.5 * float(v @ self.mass_matrix(q) @ v)

    def potential_energy(self, q: FloatArray) -> float:
        """Gravitational potential energy (J), zero at z = 0."""
        return float(pin.computePotentialEnergy(self.pin_model, self._data, self.pin_configuration(q)))

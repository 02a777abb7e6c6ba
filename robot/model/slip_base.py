"""Skid-steer base with lateral wheel slip (thesis future work 2), beside the no-side-slip model.

The base is pinocchio's planar joint with all three body velocities free:
``[vx, vy, wz]`` in the base frame. The layout keeps the no-slip model's
quasi-velocities first and appends the lateral velocity::

    v = [v, omega, th1_d, th2_d, th3_d, v_lat]     (v = vx, omega = wz, v_lat = vy)

so every control axis means what it means on the no-slip model. Forces
(Kozlowski and Pazderski 2004, "Modeling and control of a 4-wheel skid-steering
mobile robot", with their negligible-longitudinal-slip assumption):

* **traction**: the thesis's B matrix (eq. 2.15) on ``(v, omega)`` as in the
  no-slip model (so straight driving is identical), none on ``v_lat``;
* **drive-train and rolling losses**: the no-slip model's viscous Cv, Cw;
* **lateral tyre friction** at the four contact points ``(+-wheelbase/2,
  +-track/2, 0)``: ``F_i = -mu N_i tanh(v_lat_i / v_eps)`` across the wheel,
  with ``v_lat_i = vy + wz x_i`` the sliding speed of contact i and ``N_i``
  the static loads of the whole robot at a reference pose.

Wheel rotation: each side's wheels roll without longitudinal slip, so their
speeds are ``(vx -+ wz track/2) / R`` (no wheel states; wheel inertia is
neglected, as in the thesis). The friction power ``sum F_i v_lat_i`` is never
positive: the tyres only dissipate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robot.model.dynamics import DynamicsModel

FloatArray = np.ndarray


def contact_points(model: DynamicsModel) -> FloatArray:
    """(4, 2) wheel contact points (x, y) in the base frame (m): front-left, front-right, rear-left, rear-right."""
    b = model.params.base
    a, c = 0.5 * b.wheelbase, 0.5 * b.track
    return np.array([[a, c], [a, -c], [-a, c], [-a, -c]])


def static_loads(model: DynamicsModel, q: FloatArray, contacts: FloatArray) -> FloatArray:
    """Normal load of each contact (N) holding the whole robot's weight at pose ``q``.

    The centre of mass (arm included) sets the loads of four equal vertical
    springs under a rigid chassis: ``N_i = m g (1/n + xc x_i / sum x^2 + yc y_i / sum y^2)``,
    which satisfies force and both moment balances exactly. Raises if the
    centre of mass lies so far out that a wheel would lift.
    """
    pm = model.pin_model
    data = pm.createData()
    pq = model.pin_configuration(np.concatenate(([0.0, 0.0, 0.0], np.asarray(q, dtype=float)[3:])))
    com = pin.centerOfMass(pm, data, pq)
    mass = float(sum(inertia.mass for inertia in pm.inertias))
    x, y = contacts[:, 0], contacts[:, 1]
    loads = mass * model.params.gravity * (1.0 / len(x) + com[0] * x / np.sum(x * x) + com[1] * y / np.sum(y * y))
    if np.any(loads < 0.0):
        raise ValueError(f"the centre of mass ({com[0]:.3f}, {com[1]:.3f}) m lifts a wheel: no static load distribution")
    return loads


def lateral_forces(v: float, omega: float, v_lat: float, contacts: FloatArray, loads: FloatArray, mu: float,
                   v_eps: float) -> tuple[FloatArray, FloatArray]:
    """(sliding speed (m/s), lateral force (N)) of each contact for body velocities (vx, wz, vy)."""
    del v  # no longitudinal slip: the forward speed does not slide a wheel
    slide = v_lat + omega * contacts[:, 0]
    return slide, -mu * loads * np.tanh(slide / v_eps)


@dataclass
class SlipBaseModel:
    """Mobile manipulator (or base alone) on a slipping skid-steer base.

    Built on the no-slip :class:`DynamicsModel` of the same robot (its
    pinocchio model, B and friction); ``q`` is the same ``[x, y, phi, arm...]``,
    ``v`` the no-slip layout plus ``v_lat`` (module docstring).
    """

    rigid: DynamicsModel
    contacts: FloatArray
    loads: FloatArray
    mu: float
    v_eps: float

    @property
    def nv(self) -> int:
        """Velocities: the no-slip ones plus the lateral velocity."""
        return self.rigid.nv + 1

    def pin_velocity(self, v: FloatArray) -> FloatArray:
        """Pinocchio's ``[vx, vy, wz, arm...]`` from this layout."""
        v = np.asarray(v, dtype=float)
        return np.concatenate(([v[0], v[-1], v[1]], v[2:-1]))

    def from_pin(self, x: FloatArray) -> FloatArray:
        """A vector in pinocchio's velocity order -> this layout (inverse of :meth:`pin_velocity`)."""
        x = np.asarray(x, dtype=float)
        return np.concatenate(([x[0], x[2]], x[3:], [x[1]]))

    def mass_matrix(self, q: FloatArray) -> FloatArray:
        """Full mass matrix (nv x nv) in this layout, armature included."""
        pm = self.rigid.pin_model
        M = pin.crba(pm, pm.createData(), self.rigid.pin_configuration(q))
        M = np.triu(M) + np.triu(M, 1).T
        order = [0, 2, *range(3, pm.nv), 1]
        return M[np.ix_(order, order)]

    def bias(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """``C(q, v) v + G(q)`` (no friction, no tyre forces)."""
        pm = self.rigid.pin_model
        h = pin.nonLinearEffects(pm, pm.createData(), self.rigid.pin_configuration(q), self.pin_velocity(v))
        return self.from_pin(h)

    def input_matrix(self) -> FloatArray:
        """Actuator torques -> generalized forces: the no-slip B, and a zero row for ``v_lat``."""
        return np.vstack((self.rigid.input_matrix(), np.zeros((1, self.rigid.nv))))

    def viscous(self, v: FloatArray) -> FloatArray:
        """Viscous forces (Cv, Cw, joint friction; none on ``v_lat``)."""
        return np.concatenate((self.rigid.friction_coefficients(), [0.0])) * np.asarray(v, dtype=float)

    def tyre_forces(self, v: FloatArray) -> FloatArray:
        """Generalized forces of the lateral tyre friction (on omega and ``v_lat`` only)."""
        v = np.asarray(v, dtype=float)
        _, f = lateral_forces(v[0], v[1], v[-1], self.contacts, self.loads, self.mu, self.v_eps)
        out = np.zeros(self.nv)
        out[1] = float(np.sum(self.contacts[:, 0] * f))  # moment about the base origin: x_i F_i
        out[-1] = float(np.sum(f))
        return out

    def friction_power(self, v: FloatArray) -> float:
        """Power of the tyre forces (W): ``sum F_i v_lat_i <= 0``."""
        v = np.asarray(v, dtype=float)
        slide, f = lateral_forces(v[0], v[1], v[-1], self.contacts, self.loads, self.mu, self.v_eps)
        return float(np.sum(f * slide))

    def forward_dynamics(self, q: FloatArray, v: FloatArray, u: FloatArray) -> FloatArray:
        """``v_dot`` for actuator torques ``u``."""
        rhs = self.input_matrix() @ np.asarray(u, dtype=float) + self.tyre_forces(v) - self.bias(q, v) - self.viscous(v)
        return np.linalg.solve(self.mass_matrix(q), rhs)

    def configuration_rate(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """``dq/dt``: ``x_d = v cos(phi) - v_lat sin(phi)``, ``y_d = v sin(phi) + v_lat cos(phi)``."""
        phi = float(np.asarray(q)[2])
        v = np.asarray(v, dtype=float)
        c, s = np.cos(phi), np.sin(phi)
        return np.concatenate(([v[0] * c - v[-1] * s, v[0] * s + v[-1] * c, v[1]], v[2:-1]))

    def energy(self, q: FloatArray, v: FloatArray) -> float:
        """Kinetic plus gravitational potential energy (J)."""
        v = np.asarray(v, dtype=float)
        pm = self.rigid.pin_model
        return 0.5 * float(v @ self.mass_matrix(q) @ v) + float(
            pin.computePotentialEnergy(pm, pm.createData(), self.rigid.pin_configuration(q)))

    def turn_in_place_torque(self) -> float:
        """Opposite wheel torque (N*m, tau_r = -tau_l) at which turning in place breaks away.

        Turning in place about the base origin slides contact i sideways at
        ``wz x_i``; the Coulomb limit of the lateral moment is ``mu sum N_i |x_i|``,
        and the B matrix turns opposite torques +-tau into the yaw moment
        ``tau (L/2Rr + L/2Rl)``. Exact for equal front and rear loads (the arm
        on the base axis); with unequal loads the base breaks away earlier,
        turning about a point shifted toward the heavier axle.
        """
        b = self.rigid.params.base
        yaw_per_torque = b.track / (2.0 * b.wheel_radius_right) + b.track / (2.0 * b.wheel_radius_left)
        return self.mu * float(np.sum(self.loads * np.abs(self.contacts[:, 0]))) / yaw_per_torque


def slip_model(rigid: DynamicsModel, q_ref: FloatArray | None = None) -> SlipBaseModel:
    """The slip model of a no-slip model with a base; loads at pose ``q_ref`` (default: all zero)."""
    if not rigid.has_base:
        raise ValueError("base_model: the slip model needs a model with a base (base or mobile_manipulator)")
    q = np.zeros(rigid.nq) if q_ref is None else np.asarray(q_ref, dtype=float)
    contacts = contact_points(rigid)
    b = rigid.params.base
    return SlipBaseModel(rigid, contacts, static_loads(rigid, q, contacts), b.tyre_friction, b.slip_speed)

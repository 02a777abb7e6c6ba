"""Skid-steer base with longitudinal and lateral wheel slip (``base.slip_longitudinal``).

The slip model of :mod:`robot.model.slip_base` with one more degree of
freedom per side: the spin ``w_r``, ``w_l`` (rad/s, positive rolling forward)
of that side's wheels and drive, inertia ``J`` (kg*m^2 at the axle, the
parameter file's ``base.wheel_inertia``). The motor torque drives the wheel,
the ground drives the chassis:

* slip velocity of contact i (base frame, m/s):
  ``s_i = (vx - wz y_i - R w_side, vy + wz x_i)``;
* contact force, Coulomb friction regularised as in the lateral model and
  isotropic (friction circle): ``F_i = -mu N_i tanh(|s_i|/v_eps) s_i/|s_i|``,
  so ``|F_i| <= mu N_i`` and the power ``F_i . s_i <= 0``;
* wheel: ``J w_dot_side = tau_side - R sum_side F_x,i``;
* chassis: the contact forces (``sum F_x``, ``sum F_y`` and the moment
  ``sum x_i F_y,i - y_i F_x,i``), the arm's joint torques and the
  viscous Cv, Cw of the other models; no ``B u`` on the base rows.

Traction is therefore physical: rolling straight ahead the contacts carry
``(tau_r + tau_l)/R``, twice the thesis's B row (eq. 2.8 halves it); its yaw
row, ``L (tau_r - tau_l)/(2R)``, is the same. With the wheels held to
rolling (``v_eps -> 0``) and ``J -> 0`` the model becomes the rolling slip
model driven by ``2 tau`` straight ahead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot.model.dynamics import DynamicsModel
from robot.model.slip_base import SlipBaseModel, slip_model

FloatArray = np.ndarray


def circle_forces(slip: FloatArray, loads: FloatArray, mu: float, v_eps: float) -> FloatArray:
    """(n, 2) contact forces (N) of the regularised friction circle for (n, 2) slip velocities (m/s)."""
    speed = np.hypot(slip[:, 0], slip[:, 1])
    small = speed <= 1e-9 * v_eps
    gain = np.where(small, 1.0 / v_eps, np.tanh(speed / v_eps) / np.where(small, 1.0, speed))
    return -(mu * loads * gain)[:, None] * slip


@dataclass
class WheelSlipModel:
    """Slip base with spinning wheels. ``v`` in :class:`SlipBaseModel`'s layout, ``w = [w_r, w_l]`` (rad/s)."""

    body: SlipBaseModel
    wheel_inertia: float
    radii: FloatArray
    """(2,) wheel radius of the right and the left side (m)."""

    @property
    def right(self) -> FloatArray:
        """(n,) True for the contacts of right wheels (y < 0)."""
        return self.body.contacts[:, 1] < 0.0

    def contact_radius(self) -> FloatArray:
        """(n,) wheel radius of each contact (m)."""
        return np.where(self.right, self.radii[0], self.radii[1])

    def slip_velocities(self, v: FloatArray, w: FloatArray) -> FloatArray:
        """(n, 2) slip velocity (along, across) of each contact (m/s)."""
        v = np.asarray(v, dtype=float)
        x, y = self.body.contacts[:, 0], self.body.contacts[:, 1]
        spin = np.where(self.right, w[0], w[1]) * self.contact_radius()
        return np.column_stack((v[0] - v[1] * y - spin, v[-1] + v[1] * x))

    def contact_forces(self, v: FloatArray, w: FloatArray) -> FloatArray:
        """(n, 2) contact forces on the robot (N), base frame."""
        return circle_forces(self.slip_velocities(v, w), self.body.loads, self.body.mu, self.body.v_eps)

    def chassis_forces(self, v: FloatArray, w: FloatArray) -> FloatArray:
        """Generalized forces of the contacts on the chassis (on v, omega and ``v_lat``)."""
        f = self.contact_forces(v, w)
        x, y = self.body.contacts[:, 0], self.body.contacts[:, 1]
        out = np.zeros(self.body.nv)
        out[0] = float(np.sum(f[:, 0]))
        out[1] = float(np.sum(x * f[:, 1] - y * f[:, 0]))
        out[-1] = float(np.sum(f[:, 1]))
        return out

    def side_pull(self, v: FloatArray, w: FloatArray) -> FloatArray:
        """(2,) longitudinal force of the right and the left contacts together (N)."""
        fx = self.contact_forces(v, w)[:, 0]
        return np.array([np.sum(fx[self.right]), np.sum(fx[~self.right])])

    def forward_dynamics(self, q: FloatArray, v: FloatArray, w: FloatArray,
                         u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(``v_dot``, ``w_dot``) for actuator torques ``u`` ([tau_r, tau_l, arm...], N*m)."""
        u = np.asarray(u, dtype=float)
        applied = self.body.input_matrix() @ u
        applied[:2] = 0.0  # the motors drive the wheels, the ground the chassis
        rhs = applied + self.chassis_forces(v, w) - self.body.bias(q, v) - self.body.viscous(v)
        v_dot = np.linalg.solve(self.body.mass_matrix(q), rhs)
        w_dot = (u[:2] - self.radii * self.side_pull(v, w)) / self.wheel_inertia
        return v_dot, w_dot

    def contact_power(self, v: FloatArray, w: FloatArray) -> float:
        """Power of the contact forces on the robot and its wheels (W): ``sum F_i . s_i <= 0``."""
        return float(np.sum(self.contact_forces(v, w) * self.slip_velocities(v, w)))

    def energy(self, q: FloatArray, v: FloatArray, w: FloatArray) -> float:
        """Kinetic (chassis, arm and wheel spin) plus gravitational potential energy (J)."""
        return self.body.energy(q, v) + 0.5 * self.wheel_inertia * float(np.dot(w, w))

    def kinetic_energy(self, q: FloatArray, v: FloatArray, w: FloatArray) -> float:
        """Kinetic energy alone (J)."""
        v = np.asarray(v, dtype=float)
        return 0.5 * float(v @ self.body.mass_matrix(q) @ v) + 0.5 * self.wheel_inertia * float(np.dot(w, w))

    def turn_in_place_torque(self) -> float:
        """Opposite wheel torque (N*m, tau_r = -tau_l) at which turning in place breaks away.

        Turning in place each side's contacts carry ``tau/R`` along (the
        wheel's balance), split equally front and rear, and the yaw moment
        ``L tau/R``; the friction circle leaves ``sqrt((mu N)^2 - (tau/2R)^2)``
        across. With four equal loads ``N = m g/4`` the lateral moment limit
        ``4 a sqrt(...)`` meets ``L tau/R`` at
        ``tau* = mu m g R / sqrt((L/a)^2 + 4)``: lower than the rolling model's
        ``mu m g R a/L``, because the traction uses part of each circle.
        """
        b = self.body.rigid.params.base
        a = float(np.max(np.abs(self.body.contacts[:, 0])))
        weight = float(np.sum(self.body.loads))
        radius = 0.5 * float(self.radii[0] + self.radii[1])
        return self.body.mu * weight * radius / float(np.sqrt((b.track / a) ** 2 + 4.0))


def wheel_slip_model(rigid: DynamicsModel, q_ref: FloatArray | None = None) -> WheelSlipModel:
    """The wheel-spin slip model of a no-slip model with a base; loads at pose ``q_ref`` (default: all zero)."""
    b = rigid.params.base
    return WheelSlipModel(slip_model(rigid, q_ref), b.wheel_inertia, np.array([b.wheel_radius_right, b.wheel_radius_left]))

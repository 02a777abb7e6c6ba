"""Pinocchio-backed dynamics models of the arm, the base and the mobile manipulator.

All three share one interface (:class:`robot.model.dynamics.DynamicsModel`)::

    model = load_mobile_manipulator()
    M = model.mass_matrix(q)
    vdot = model.forward_dynamics(q, v, u)

State layout of the mobile manipulator (the arm-only and base-only models use
slices of it):

* generalized positions ``q = [x, y, phi, th1, th2, th3]`` (m, m, rad, rad...)
* quasi-velocities ``v = [v, omega, th1_d, th2_d, th3_d]`` (m/s, rad/s, rad/s...)
* actuator inputs ``u = [tau_r, tau_l, tau1, tau2, tau3]`` (N*m)

The skid-steer base with wheel slip (:mod:`robot.model.slip_base`) appends the
lateral velocity ``v_lat`` to ``v``; with ``base.slip_longitudinal``
(:mod:`robot.model.slip_wheels`) the wheels' spin ``w = [w_r, w_l]`` is a state of its own.
"""

from robot.model.dynamics import DynamicsModel
from robot.model.loaders import load_arm, load_base, load_mobile_manipulator, load_model
from robot.model.slip_base import SlipBaseModel, slip_model
from robot.model.slip_wheels import WheelSlipModel, wheel_slip_model

__all__ = ["DynamicsModel", "SlipBaseModel", "WheelSlipModel", "load_arm", "load_base", "load_mobile_manipulator",
           "load_model", "slip_model", "wheel_slip_model"]

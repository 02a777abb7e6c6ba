"""Loaders: one signature each, ``load_X(params=None, overrides=None) -> DynamicsModel``."""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from robot.description import build_urdf
from robot.model.axes import ARM_AXES, BASE_AXES
from robot.model.dynamics import DynamicsModel
from robot.params import RobotParams, load_params


def _params(params: RobotParams | None, overrides: dict[str, Any] | None) -> RobotParams:
    if params is not None and overrides:
        raise ValueError("give either params or overrides, not both")
    return params if params is not None else load_params(overrides)


def _pin_model(p: RobotParams, variant: str) -> pin.Model:
    urdf = build_urdf(p, variant)  # type: ignore[arg-type]
    if variant == "arm":
        model = pin.buildModelFromXML(urdf)
    else:
        model = pin.buildModelFromXML(urdf, pin.JointModelPlanar())
    model.gravity.linear = np.array([0.0, 0.0, -p.gravity])
    armature = np.zeros(model.nv)
    if variant != "base":
        armature[-3:] = p.arm.armature
    model.armature = armature
    return model


def _base_input(p: RobotParams) -> np.ndarray:
    """Thesis eq. 2.15 rows reordered to (v, omega): [F_b; tau_b] = B [tau_r; tau_l]."""
    b = p.base
    rr, rl, L = b.wheel_radius_right, b.wheel_radius_left, b.track
    return np.array([[1.0 / (2.0 * rr), 1.0 / (2.0 * rl)], [L / (2.0 * rr), -L / (2.0 * rl)]])


def load_arm(params: RobotParams | None = None, overrides: dict[str, Any] | None = None) -> DynamicsModel:
    """The 3-DOF arm on a fixed mount: q = [th1, th2, th3], u = joint torques."""
    p = _params(params, overrides)
    return DynamicsModel(
        name="arm",
        params=p,
        pin_model=_pin_model(p, "arm"),
        q_names=("th1", "th2", "th3"),
        v_names=("th1_d", "th2_d", "th3_d"),
        actuator_names=("tau1", "tau2", "tau3"),
        axis_names=ARM_AXES,
        has_base=False,
        has_arm=True,
        _B=np.eye(3),
        _friction=np.array(p.arm.friction, dtype=float),
    )


def load_base(params: RobotParams | None = None, overrides: dict[str, Any] | None = None) -> DynamicsModel:
    """The base alone (thesis eqs. 2.13-2.14): q = [x, y, phi], v = [v, omega], u = [tau_r, tau_l]."""
    p = _params(params, overrides)
    return DynamicsModel(
        name="base",
        params=p,
        pin_model=_pin_model(p, "base"),
        q_names=("x", "y", "phi"),
        v_names=("v", "omega"),
        actuator_names=("tau_r", "tau_l"),
        axis_names=BASE_AXES,
        has_base=True,
        has_arm=False,
        _B=_base_input(p),
        _friction=np.array([p.base.linear_friction, p.base.angular_friction]),
    )


def load_mobile_manipulator(params: RobotParams | None = None, overrides: dict[str, Any] | None = None) -> DynamicsModel:
    """Base and arm as one system, no side slip: see :mod:`robot.model` for the layout."""
    p = _params(params, overrides)
    B = np.zeros((5, 5))
    B[:2, :2] = _base_input(p)
    B[2:, 2:] = np.eye(3)
    return DynamicsModel(
        name="mobile_manipulator",
        params=p,
        pin_model=_pin_model(p, "mobile_manipulator"),
        q_names=("x", "y", "phi", "th1", "th2", "th3"),
        v_names=("v", "omega", "th1_d", "th2_d", "th3_d"),
        actuator_names=("tau_r", "tau_l", "tau1", "tau2", "tau3"),
        axis_names=BASE_AXES + ARM_AXES,
        has_base=True,
        has_arm=True,
        _B=B,
        _friction=np.array([p.base.linear_friction, p.base.angular_friction, *p.arm.friction]),
    )


_LOADERS = {"arm": load_arm, "base": load_base, "mobile_manipulator": load_mobile_manipulator}


def load_model(name: str, params: RobotParams | None = None, overrides: dict[str, Any] | None = None) -> DynamicsModel:
    """Load a model by name: ``"arm"``, ``"base"`` or ``"mobile_manipulator"``.

    Parameters
    ----------
    name : str
        ``"arm"`` (the three Katana joints on a fixed mount), ``"base"`` (the Pioneer alone) or
        ``"mobile_manipulator"`` (both).
    params : RobotParams or None
        The robot's numbers; None: :func:`robot.params.load_params` with ``overrides``.
    overrides : dict or None
        Dotted parameter keys and values (SI) applied to the params file when ``params`` is None.

    Returns
    -------
    DynamicsModel
        The pinocchio-backed model (positions in m and rad, torques in N*m).

    Raises
    ------
    ValueError
        An unknown ``name``.
    """
    try:
        loader = _LOADERS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; choose one of {', '.join(_LOADERS)}") from None
    return loader(params, overrides)

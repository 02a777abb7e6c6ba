"""Robot parameters: one YAML file, loaded into validated, immutable models.

Every number the rest of the project uses about the robot comes from
``mobile_manipulator.yaml`` beside this module. Overrides (for studies of
model uncertainty, or a scenario's ``params`` block) are dotted keys, e.g.
``{"arm.m3": 1.5, "base.linear_friction": 10.0}``.
"""

from __future__ import annotations

import copy
import math
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

PARAMS_FILE = Path(__file__).with_name("mobile_manipulator.yaml")

MAX_LENGTH = 100.0
"""m: longest link, track, wheel or chassis size an override may give (beyond it the model's numbers overflow)."""
MAX_MASS = 1.0e6
"""kg, and kg*m^2 for inertias; also the largest friction coefficient."""
MAX_GRAVITY = 100.0
MAX_COUNTS = 1_000_000_000

_Length = Field(gt=0.0, le=MAX_LENGTH, allow_inf_nan=False)
_Mass = Field(gt=0.0, le=MAX_MASS, allow_inf_nan=False)
_Friction = Field(ge=0.0, le=MAX_MASS, allow_inf_nan=False)


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


def _check_triplet(values: list[float], name: str, minimum: float = 0.0, maximum: float = MAX_MASS) -> list[float]:
    if len(values) != 3:
        raise ValueError(f"{name} needs 3 values (waist, shoulder, elbow), got {len(values)}")
    for v in values:
        if not math.isfinite(v) or not minimum <= v <= maximum:
            raise ValueError(f"{name} values must be finite, from {minimum:g} to {maximum:g}; got {v}")
    return values


class ArmParams(_Frozen):
    """Katana 6M-180, three joints; thin uniform rods (m, kg, N*m*s/rad, kg*m^2)."""

    d1: float = _Length
    a2: float = _Length
    a3: float = _Length
    m1: float = _Mass
    m2: float = _Mass
    m3: float = _Mass
    friction: list[float]
    armature: list[float]
    encoder_counts: list[int]
    joint_limits: list[tuple[float, float]]
    """(min, max) angle of waist, shoulder, elbow (rad, project angles)."""
    mount: list[float]
    visual_radius: float = _Length
    rod_radius: float = Field(ge=0.0, le=MAX_LENGTH, allow_inf_nan=False)
    """m: radius of the links' rods for their inertia about their own axis (m r^2/2); 0 = the thesis's thin rods."""
    interop_rod_radius: float = _Length
    """m: the rod radius of the exports for other engines, which refuse a zero principal inertia."""
    com_fraction: list[float] = Field(default_factory=lambda: [0.5, 0.5, 0.5])
    """Where each link's centre of mass lies along it, as a fraction of its length from its joint (waist,
    shoulder, elbow; 0.5 = mid-length, the thesis's uniform rods). The inertia about the COM stays the rod's."""

    @model_validator(mode="after")
    def _rods_physical(self) -> ArmParams:
        shortest = min(self.d1, self.a2, self.a3)
        if self.rod_radius > shortest / math.sqrt(3.0):  # m r^2/2 along the rod <= 2 m l^2/12 across it
            raise ValueError(f"rod_radius: {self.rod_radius:g} m breaks the triangle inequality of the shortest link's "
                             f"inertia (at most l/sqrt(3) = {shortest / math.sqrt(3.0):.4g} m)")
        return self
    torque_limits: list[float]
    """Peak joint torque of waist, shoulder, elbow (N*m); where the simulator saturates when asked."""
    sensor_rate_hz: float = Field(gt=0.0, le=100_000.0, allow_inf_nan=False)
    """Rate at which the arm's joint positions are read (Hz)."""
    velocity_limits: list[float]
    """Joint speed limits of waist, shoulder, elbow (rad/s); for the exports, not enforced by the simulator."""
    motor_encoder_counts: int = Field(gt=0, le=MAX_COUNTS)
    """Motor encoder counts per motor revolution; ``encoder_counts / motor_encoder_counts`` is each joint's reduction."""

    @property
    def gear_ratios(self) -> tuple[float, float, float]:
        """Each joint's gear reduction (motor turns per joint turn)."""
        return tuple(c / self.motor_encoder_counts for c in self.encoder_counts)  # type: ignore[return-value]

    @field_validator("friction", "armature")
    @classmethod
    def _triplet(cls, v: list[float], info: Any) -> list[float]:
        return _check_triplet(v, info.field_name)

    @field_validator("com_fraction")
    @classmethod
    def _com_fraction(cls, v: list[float]) -> list[float]:
        return _check_triplet(v, "com_fraction", 0.0, 1.0)

    @field_validator("torque_limits", "velocity_limits")
    @classmethod
    def _positive_limits(cls, v: list[float], info: Any) -> list[float]:
        _check_triplet(v, info.field_name, 0.0, MAX_MASS)
        if min(v) <= 0.0:
            unit = {"torque_limits": "N*m", "velocity_limits": "rad/s"}[info.field_name]
            raise ValueError(f"{info.field_name} must be positive ({unit}); got {v}")
        return v

    @field_validator("encoder_counts")
    @classmethod
    def _counts(cls, v: list[int]) -> list[int]:
        return [int(c) for c in _check_triplet([float(c) for c in v], "encoder_counts", 1.0, MAX_COUNTS)]

    @field_validator("joint_limits")
    @classmethod
    def _limits(cls, v: list[tuple[float, float]]) -> list[tuple[float, float]]:
        if len(v) != 3:
            raise ValueError(f"joint_limits needs 3 (min, max) pairs (waist, shoulder, elbow), got {len(v)}")
        for lo, hi in v:
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"joint_limits: each pair is (min, max) with min < max, both finite; got ({lo}, {hi})")
        return v

    @field_validator("mount")
    @classmethod
    def _mount(cls, v: list[float]) -> list[float]:
        if len(v) != 3 or not all(math.isfinite(x) and abs(x) <= MAX_LENGTH for x in v):
            raise ValueError(f"mount needs 3 finite coordinates (x, y, z) in m, each within +-{MAX_LENGTH:g}")
        return v


class BaseParams(_Frozen):
    """Pioneer 3-AT skid-steer base (kg, m, kg*m^2, N*s/m, N*m*s/rad)."""

    mass: float = _Mass
    track: float = _Length
    wheel_radius_right: float = _Length
    wheel_radius_left: float = _Length
    length: float = _Length
    width: float = _Length
    yaw_inertia: float = _Mass
    linear_friction: float = _Friction
    angular_friction: float = _Friction
    encoder_counts: int = Field(gt=0, le=MAX_COUNTS)
    chassis_height: float = _Length
    chassis_bottom: float = Field(ge=0.0, le=MAX_LENGTH, allow_inf_nan=False)
    wheelbase: float = _Length
    wheel_width: float = _Length
    model: Literal["no_slip", "slip"] = "no_slip"
    """Base dynamics: ``no_slip`` (unicycle, exact constraint) or ``slip`` (skid-steer, lateral tyre sliding)."""
    tyre_friction: float = Field(ge=0.0, le=10.0, allow_inf_nan=False)
    """Tyre-ground Coulomb coefficient mu of the slip model (dimensionless)."""
    slip_speed: float = Field(gt=0.0, le=10.0, allow_inf_nan=False)
    """Regularisation speed v_eps of the slip model's friction law (m/s)."""
    slip_longitudinal: bool = False
    """Slip model only: wheels spin (one state per side) and slide along as well as across (friction circle)."""
    wheel_inertia: float = _Mass
    """Spin inertia of one side's wheels and drive at the axle (kg*m^2), for ``slip_longitudinal``."""
    torque_limit: float = Field(gt=0.0, le=MAX_MASS, allow_inf_nan=False)
    """Peak torque of one side's wheels, tau_r or tau_l (N*m)."""
    wheel_mass: float = _Mass
    """Mass of one wheel (kg), for the exports' wheel links (the dynamics' base mass includes it)."""
    wheel_velocity_limit: float = Field(gt=0.0, le=MAX_MASS, allow_inf_nan=False)
    """Wheel speed limit (rad/s), for the exports."""
    report_rate_hz: float = Field(gt=0.0, le=100_000.0, allow_inf_nan=False)
    """Rate of the robot's state reports (Hz)."""
    velocity_resolution: float = Field(gt=0.0, le=MAX_LENGTH, allow_inf_nan=False)
    """Resolution of each wheel's reported speed (m/s)."""


class RobotParams(_Frozen):
    """All robot numbers (SI), as read from ``robot/params/mobile_manipulator.yaml`` by :func:`load_params`.

    Parameters
    ----------
    gravity : float
        Gravitational acceleration (m/s^2), 0 to 100.
    arm : ArmParams
        The Katana arm's three joints: link lengths (m), masses (kg), inertias (kg*m^2), friction, limits.
    base : BaseParams
        The Pioneer 3-AT base: mass (kg), yaw inertia (kg*m^2), wheel geometry (m), friction, torque limit (N*m).
    """

    gravity: float = Field(ge=0.0, le=MAX_GRAVITY, allow_inf_nan=False)
    arm: ArmParams
    base: BaseParams


def _apply_override(tree: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node: Any = tree
    for i, part in enumerate(parts[:-1]):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(f"unknown parameter '{'.'.join(parts[: i + 1])}'")
        node = node[part]
    leaf = parts[-1]
    if isinstance(node, list):
        index = int(leaf)
        if not 0 <= index < len(node):
            raise KeyError(f"unknown parameter '{key}' (index out of range)")
        node[index] = value
        return
    if not isinstance(node, dict) or leaf not in node:
        raise KeyError(f"unknown parameter '{key}'")
    node[leaf] = value


@lru_cache(maxsize=4)
def _parsed(path: Path, mtime_ns: int) -> dict[str, Any]:
    with path.open() as fh:
        return yaml.safe_load(fh)


def raw_params() -> dict[str, Any]:
    """The parameter file as plain nested dicts and lists (a fresh copy; parsed again when the file changes)."""
    return copy.deepcopy(_parsed(PARAMS_FILE, PARAMS_FILE.stat().st_mtime_ns))


EXPORT_ONLY: tuple[str, ...] = ("arm.velocity_limits", "arm.motor_encoder_counts", "base.wheel_mass",
                                 "base.wheel_velocity_limit")
"""Dotted keys that only the exports for other tools read (``robot.description.urdf_export``); no simulation uses them."""


def simulation_params() -> dict[str, Any]:
    """:func:`raw_params` without :data:`EXPORT_ONLY`: every number a simulation can depend on (for fingerprints)."""
    tree = raw_params()
    for key in EXPORT_ONLY:
        section, leaf = key.split(".")
        tree[section].pop(leaf, None)
    return tree


def load_params(overrides: dict[str, Any] | None = None) -> RobotParams:
    """Load the robot parameters, optionally overriding dotted keys.

    Parameters
    ----------
    overrides : dict or None
        Dotted keys into the params file and their values, in its units (SI, radians), e.g.
        ``{"arm.m3": 1.5, "arm.friction.0": 0.3}`` (kg, N*m*s/rad); None or empty: the file as is.

    Returns
    -------
    RobotParams
        Every robot number, validated.

    Raises
    ------
    KeyError
        An unknown key, naming it.
    pydantic.ValidationError
        A value out of its range.
    """
    tree = raw_params()
    for key, value in (overrides or {}).items():
        _apply_override(tree, key, value)
    return RobotParams.model_validate(tree)


def scaled_params(params: RobotParams, factor: float) -> RobotParams:
    """Copy with every mass, inertia and friction value scaled by ``factor``.

    Used to give a controller a wrong model (e.g. +/-20 %) while the plant
    keeps the nominal one.
    """
    arm = params.arm.model_copy(
        update={
            "m1": params.arm.m1 * factor,
            "m2": params.arm.m2 * factor,
            "m3": params.arm.m3 * factor,
            "friction": [f * factor for f in params.arm.friction],
            "armature": [a * factor for a in params.arm.armature],
        }
    )
    base = params.base.model_copy(
        update={
            "mass": params.base.mass * factor,
            "yaw_inertia": params.base.yaw_inertia * factor,
            "linear_friction": params.base.linear_friction * factor,
            "angular_friction": params.base.angular_friction * factor,
        }
    )
    return params.model_copy(update={"arm": arm, "base": base})


__all__ = [
    "EXPORT_ONLY",
    "PARAMS_FILE",
    "ArmParams",
    "BaseParams",
    "RobotParams",
    "load_params",
    "raw_params",
    "scaled_params",
    "simulation_params",
]

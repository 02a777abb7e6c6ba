"""The model's axis, actuator and body names (defined in :mod:`robot.model.axes`), for the simulator's modules."""

from robot.model.axes import ACTUATORS, ARM_AXES, AXES, AXIS_UNITS, BASE_AXES, BODIES, MODELS

__all__ = ["ACTUATORS", "ARM_AXES", "AXES", "AXIS_UNITS", "BASE_AXES", "BODIES", "MODELS"]

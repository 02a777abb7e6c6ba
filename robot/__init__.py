"""Robot side of the lab: parameters, description (URDF), dynamics models, drivers.

The public surface (``from robot import load_model``) is :data:`__all__`; each name is imported from its
home module on first use (:mod:`robot.lazy_exports`). Everything else is internal to the project.
"""

from typing import TYPE_CHECKING

from robot.lazy_exports import lazy_exports

if TYPE_CHECKING:
    from robot.description.mjcf import build_mjcf
    from robot.description.urdf_export import export_urdf
    from robot.model.axes import ACTUATORS, AXES
    from robot.model.loaders import load_model
    from robot.params import RobotParams, load_params

__all__ = ["ACTUATORS", "AXES", "RobotParams", "build_mjcf", "export_urdf", "load_model", "load_params"]

__getattr__, __dir__ = lazy_exports(__name__, {
    "robot.params": ("RobotParams", "load_params"),
    "robot.model.loaders": ("load_model",),
    "robot.model.axes": ("ACTUATORS", "AXES"),
    "robot.description.urdf_export": ("export_urdf",),
    "robot.description.mjcf": ("build_mjcf",),
}, __all__)

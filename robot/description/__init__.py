"""Robot description: URDF and MJCF text generated from the parameter file."""

from robot.description.mjcf import BASE_JOINTS, build_mjcf
from robot.description.urdf import ARM_JOINTS, BODY_NAMES, VARIANTS, build_urdf, interop_params, rod_inertias
from robot.description.urdf_export import WHEELS, export_urdf

__all__ = [
    "ARM_JOINTS", "BASE_JOINTS", "BODY_NAMES", "VARIANTS", "WHEELS",
    "build_mjcf", "build_urdf", "export_urdf", "interop_params", "rod_inertias",
]

"""Robot description: URDF text generated from the parameter file."""

from robot.description.urdf import ARM_JOINTS, BODY_NAMES, build_urdf

__all__ = ["ARM_JOINTS", "BODY_NAMES", "build_urdf"]

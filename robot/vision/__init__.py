"""Camera reference for the base (thesis ch. 4): find the red object, turn it into a goal.

:class:`RedDetector` segments a frame into a :class:`Detection` (bearing,
distance) or :class:`TargetLost`; frames come from a :class:`CaptureSource`
(device, URL, video file) or a :class:`SyntheticCamera` (ray-cast red sphere
seen from the robot's pose); :func:`base_goal` and :func:`base_waypoints`
turn a detection into the base's references.
"""

from robot.vision.camera import CaptureSource, Frame, Intrinsics, RedSphere, SyntheticCamera
from robot.vision.detect import Detection, RedDetector, TargetLost
from robot.vision.reference import HEADING_OFFSET, STANDOFF, BaseGoal, Schedule, base_goal, base_waypoints, schedule

__all__ = [
    "HEADING_OFFSET",
    "STANDOFF",
    "BaseGoal",
    "CaptureSource",
    "Detection",
    "Frame",
    "Intrinsics",
    "RedDetector",
    "RedSphere",
    "Schedule",
    "SyntheticCamera",
    "TargetLost",
    "base_goal",
    "base_waypoints",
    "schedule",
]

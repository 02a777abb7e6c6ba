"""The base's reference from a detection (thesis ch. 4: 2 m from the object, at -40 degrees).

Frames: the *run frame* is the base frame at the start of the run (x forward,
y left; its origin the base centre, heading 0 there). A detection (camera on
the base at ``mount``) puts the object at ``o`` in the run frame.

Goal (:func:`base_goal`): with ``theta = atan2(o_y, o_x)`` the object's
azimuth from the start and ``d = |o|``, the base ends on the line of sight
``standoff`` (2 m) short of the object, ``G = o - standoff (cos theta, sin theta)``,
with heading ``psi = theta + offset`` (offset -40 deg: turned 40 deg clockwise
from facing the object, which then appears 40 deg to the left).

References (:func:`base_waypoints`), min-jerk waypoints so CTP sees a
finite acceleration: heading ``phi`` turns 0 -> theta over ``T1``; then the
path length ``s`` runs 0 -> ``L = d - standoff`` over ``T2`` (a straight
drive along the line of sight, so the position reference is exact); then
``phi`` turns theta -> psi over ``T3``. Phase lengths come from nominal
speeds (with a floor), times ``time_scale``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from robot.vision.detect import Detection

STANDOFF = 2.0
"""m, thesis 4.2"""
HEADING_OFFSET = math.radians(-40.0)
"""rad, thesis 4.2"""


@dataclass(frozen=True)
class BaseGoal:
    """Goal of the base in the run frame."""

    object_xy: tuple[float, float]
    """m"""
    line_of_sight: float
    """theta, rad"""
    distance: float
    """d, base centre to object at the start, m"""
    position: tuple[float, float]
    """G, m"""
    heading: float
    """psi, rad"""
    path_length: float
    """L = d - standoff, m"""


def object_in_base(det: Detection, mount: Sequence[float]) -> tuple[float, float]:
    """Object centre (x, y) in the base frame, m."""
    return mount[0] + det.position[0], mount[1] + det.position[1]


def base_goal(det: Detection, mount: Sequence[float] = (0.15, 0.0, 0.35), standoff: float = STANDOFF,
              offset: float = HEADING_OFFSET) -> BaseGoal:
    """Goal pose from a detection made at the start of the run."""
    ox, oy = object_in_base(det, mount)
    theta = math.atan2(oy, ox)
    d = math.hypot(ox, oy)
    g = (ox - standoff * math.cos(theta), oy - standoff * math.sin(theta))
    return BaseGoal((ox, oy), theta, d, g, theta + offset, d - standoff)


@dataclass(frozen=True)
class Schedule:
    """Phase times of the base references, s."""

    t0: float
    turn1: float
    drive: float
    turn2: float

    @property
    def end(self) -> float:
        return self.t0 + self.turn1 + self.drive + self.turn2


def schedule(goal: BaseGoal, t0: float = 1.0, speed: float = 0.25, turn_rate: float = 0.5, floor: float = 1.0,
             time_scale: float = 1.0) -> Schedule:
    """Phase lengths from average speeds (m/s, rad/s; min-jerk peaks at 1.875 x), at least ``floor`` s each."""
    t1 = max(floor, abs(goal.line_of_sight) / turn_rate) * time_scale
    t2 = max(floor, abs(goal.path_length) / speed) * time_scale
    t3 = max(floor, abs(goal.heading - goal.line_of_sight) / turn_rate) * time_scale
    return Schedule(t0, t1, t2, t3)


def base_waypoints(goal: BaseGoal, sched: Schedule) -> dict[str, list[tuple[float, float]]]:
    """(t, value) waypoints of ``base_linear`` (m) and ``base_angular`` (rad), run frame, start at s = 0, phi = 0
    (a scenario's ``waypoints`` references)."""
    a = sched.t0
    b = a + sched.turn1
    c = b + sched.drive
    d = c + sched.turn2
    th, psi = goal.line_of_sight, goal.heading
    return {
        "base_angular": [(0.0, 0.0), (a, 0.0), (b, th), (c, th), (d, psi)],
        "base_linear": [(0.0, 0.0), (b, 0.0), (c, goal.path_length)],
    }

"""Camera pipeline on synthetic scenes with known ground truth."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from robot.vision import (
    CaptureSource,
    Detection,
    RedDetector,
    RedSphere,
    SyntheticCamera,
    TargetLost,
    base_goal,
    base_waypoints,
    schedule,
)
from sim.build import encode_reference
from sim.kernel.signals import reference_axis
from sim.scenario import ReferenceSpec


def truth(center: tuple[float, float, float], mount: tuple[float, float, float], pose=(0.0, 0.0, 0.0)):
    """Bearing (rad, + left) and 3-D distance of the ball centre from the camera, by plain geometry."""
    x, y, phi = pose
    dx, dy = center[0] - x, center[1] - y
    fx, fy = math.cos(phi) * dx + math.sin(phi) * dy - mount[0], -math.sin(phi) * dx + math.cos(phi) * dy - mount[1]
    dz = center[2] - mount[2]
    return math.atan2(fy, fx), math.sqrt(fx * fx + fy * fy + dz * dz)


SCENES = [
    ((3.5, 0.6, 0.3), (0.0, 0.0, 0.0)),
    ((2.0, -0.7, 0.45), (0.0, 0.0, 0.0)),
    ((5.0, 1.5, 0.2), (0.0, 0.0, 0.0)),
    ((1.4, 0.05, 0.35), (0.0, 0.0, 0.0)),
    ((4.0, 3.0, 0.3), (1.0, 0.5, 0.6)),
    ((-2.0, 1.0, 0.3), (0.5, 0.0, math.pi - 0.2)),
]


@pytest.mark.parametrize("depth", [False, True])
@pytest.mark.parametrize(("center", "pose"), SCENES)
def test_bearing_within_1_degree_and_distance_within_3_percent(center, pose, depth: bool) -> None:
    cam = SyntheticCamera(target=RedSphere(center=center, radius=0.1), depth=depth, noise=8.0, seed=3)
    det = RedDetector(cam.intrinsics, object_radius=0.1).detect(cam.render(pose))
    assert isinstance(det, Detection)
    bearing, dist = truth(center, cam.mount, pose)
    assert abs(math.degrees(det.bearing - bearing)) < 1.0
    assert abs(det.distance - dist) / dist < 0.03
    assert det.method == ("depth" if depth else "size")


def test_no_object_is_target_lost() -> None:
    det = RedDetector().detect(SyntheticCamera(target=None, noise=10.0).render())
    assert isinstance(det, TargetLost) and "no red" in det.reason


def test_object_behind_the_camera_or_too_far_is_target_lost() -> None:
    behind = SyntheticCamera(target=RedSphere(center=(-3.0, 0.0, 0.3))).render()
    assert isinstance(RedDetector().detect(behind), TargetLost)
    far = SyntheticCamera(target=RedSphere(center=(60.0, 0.0, 0.35), radius=0.1)).render()
    assert isinstance(RedDetector().detect(far), TargetLost)
    assert isinstance(RedDetector().detect(np.zeros((0, 0, 3), np.uint8)), TargetLost)


def test_green_and_blue_objects_are_not_red() -> None:
    for colour in ((40, 180, 40), (200, 60, 30)):
        frame = SyntheticCamera(target=RedSphere(center=(2.0, 0.0, 0.3), color=colour)).render()
        assert isinstance(RedDetector().detect(frame), TargetLost)


def test_video_file_source(tmp_path) -> None:
    cam = SyntheticCamera(target=RedSphere(center=(2.5, -0.4, 0.3)), noise=4.0)
    path = str(tmp_path / "clip.avi")
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    for _ in range(3):
        writer.write(cam.render().image)
    writer.release()
    source = CaptureSource(path)
    frame = source.read()
    source.close()
    assert frame is not None
    det = RedDetector().detect(frame)
    bearing, dist = truth((2.5, -0.4, 0.3), cam.mount)
    assert isinstance(det, Detection)
    assert abs(math.degrees(det.bearing - bearing)) < 1.0 and abs(det.distance - dist) / dist < 0.03
    with pytest.raises(OSError):
        CaptureSource(str(tmp_path / "missing.avi"))


def test_goal_is_2_m_short_of_the_object_at_minus_40_degrees() -> None:
    center = (3.6, 1.1, 0.3)
    cam = SyntheticCamera(target=RedSphere(center=center))
    det = RedDetector().detect(cam.render())
    assert isinstance(det, Detection)
    goal = base_goal(det, cam.mount)
    gx, gy = goal.position
    assert math.isclose(math.hypot(center[0] - gx, center[1] - gy), 2.0, abs_tol=0.05)
    azimuth = math.atan2(center[1], center[0])
    assert math.isclose(math.atan2(gy, gx), azimuth, abs_tol=math.radians(1.0))  # on the line of sight
    seen = math.atan2(center[1] - gy, center[0] - gx) - goal.heading
    assert math.isclose(math.degrees(seen), 40.0, abs_tol=1.0)  # object 40 deg to the left: base at -40 deg
    refs = {a: ReferenceSpec(kind="waypoints", waypoints=w) for a, w in base_waypoints(goal, schedule(goal)).items()}
    sched = schedule(goal)
    end = sched.end + 1.0
    s_end = reference_axis(*encode_reference(refs["base_linear"], 0.0), end)[0]
    phi_end = reference_axis(*encode_reference(refs["base_angular"], 0.0), end)[0]
    assert math.isclose(s_end, math.hypot(center[0], center[1]) - 2.0, abs_tol=0.06)
    assert math.isclose(phi_end, azimuth - math.radians(40.0), abs_tol=math.radians(1.0))

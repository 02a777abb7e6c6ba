"""The drawn robot is where the dynamics say it is.

The scene only sets the joints' frame rotations and the base frame; the
browser composes them. Composing the handles' poses here, link by link,
must give the pinocchio model's body placements (forward kinematics of the
same URDF by an independent implementation), and the quaternion helpers
must agree with rotation matrices about the axes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import viser
import viser.transforms as vtf

from app.console.scene import RobotScene
from app.console.urdf_view import axis_angle_quat, quat_mul
from robot.model import load_model


def _pose(handle: object) -> tuple[np.ndarray, np.ndarray]:
    R = vtf.SO3(np.asarray(handle.wxyz, dtype=float)).as_matrix()  # type: ignore[attr-defined]
    return np.asarray(handle.position, dtype=float), R  # type: ignore[attr-defined]


def _compose(*poses: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    p, R = np.zeros(3), np.eye(3)
    for pi, Ri in poses:
        p, R = p + R @ pi, R @ Ri
    return p, R


def test_quaternion_helpers_match_rotation_matrices() -> None:
    z = np.array([0.0, 0.0, 1.0])
    q = axis_angle_quat(z, 0.7)
    Rz = np.array([[math.cos(0.7), -math.sin(0.7), 0.0], [math.sin(0.7), math.cos(0.7), 0.0], [0.0, 0.0, 1.0]])
    assert np.allclose(vtf.SO3(np.array(q)).as_matrix(), Rz, atol=1e-14)
    y = np.array([0.0, -1.0, 0.0])
    q2 = quat_mul(q, axis_angle_quat(y, -0.4))
    Ry = np.array([[math.cos(0.4), 0.0, math.sin(0.4)], [0.0, 1.0, 0.0], [-math.sin(0.4), 0.0, math.cos(0.4)]])
    assert np.allclose(vtf.SO3(np.array(q2)).as_matrix(), Rz @ Ry, atol=1e-14)


@pytest.mark.parametrize("config", [(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), (0.4, -0.3, 1.1, 0.8, -0.6, 1.9),
                                    (-1.0, 2.0, -2.5, -2.2, 1.3, -0.7)])
def test_drawn_links_sit_at_the_model_body_placements(config: tuple[float, ...]) -> None:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        scene = RobotScene(server, target_xy=None)
        x, y, phi, *arm = config
        scene.update({"axes": ["base_linear", "base_angular", "waist", "shoulder", "elbow"],
                      "position": [0.0, phi, *arm], "reference": [0.0, phi, *arm], "base_xy": [x, y],
                      "controller": "none", "trail": [], "active_disturbances": []})
        joints = {name: joint.frame for name, joint in scene.robot._joints.items()}
        base = _pose(scene.base)
        drawn = {"waist_link": _compose(base, _pose(joints["waist"]))}
        drawn["shoulder_link"] = _compose(drawn["waist_link"], _pose(joints["shoulder"]))
        drawn["elbow_link"] = _compose(drawn["shoulder_link"], _pose(joints["elbow"]))
        places = load_model("mobile_manipulator").body_placements(np.array(config))
        assert np.allclose(base[0], places["base_link"][0], atol=1e-12)
        assert np.allclose(base[1], places["base_link"][1], atol=1e-12)
        for body, (p, R) in drawn.items():
            assert np.allclose(p, places[body][0], atol=1e-9), body
            assert np.allclose(R, places[body][1], atol=1e-9), body
    finally:
        server.stop()


def test_changes_below_the_drawing_tolerance_send_nothing_and_never_accumulate() -> None:
    """The browser gets a joint or base update only when it moved by DRAW_TOL since the last one sent,
    so the drawn robot is never further than DRAW_TOL from the simulated one."""
    from app.console.scene import DRAW_TOL

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        scene = RobotScene(server, target_xy=None)

        def draw(x: float, q: np.ndarray) -> None:
            scene.update({"axes": ["base_linear", "base_angular", "waist", "shoulder", "elbow"],
                          "position": [0.0, 0.3, *q], "reference": [0.0, 0.3, *q], "base_xy": [x, 0.0],
                          "controller": "none", "trail": [], "active_disturbances": []})

        def drawn_angle(name: str) -> float:
            joint = scene.robot._joints[name]
            rel = vtf.SO3(np.asarray(quat_mul((joint.origin[0], *(-c for c in joint.origin[1:])),
                                              tuple(joint.frame.wxyz)))).log()
            return float(np.dot(rel, joint.axis))

        q = np.array([0.4, -0.3, 1.1])
        draw(1.0, q)
        sent = [tuple(scene.robot._joints[n].frame.wxyz) for n in ("waist", "shoulder", "elbow")]
        base_sent = tuple(scene.base.position)
        draw(1.0 + 0.5 * DRAW_TOL, q + 0.5 * DRAW_TOL)  # below the tolerance: nothing moves
        assert [tuple(scene.robot._joints[n].frame.wxyz) for n in ("waist", "shoulder", "elbow")] == sent
        assert tuple(scene.base.position) == base_sent
        for k in range(1, 40):  # a slow drift is sent as soon as it adds up to the tolerance
            true_q = q + 0.3 * DRAW_TOL * k
            draw(1.0, true_q)
            for name, angle in zip(("waist", "shoulder", "elbow"), true_q, strict=True):
                assert abs(drawn_angle(name) - angle) <= DRAW_TOL + 1e-12, (k, name)
        assert abs(drawn_angle("elbow") - q[2]) > 10 * DRAW_TOL  # it did move along
    finally:
        server.stop()


def test_the_arm_drawn_alone_hangs_clear_of_the_floor_with_the_base_hidden() -> None:
    """The arm-only checks (v1-v3) draw the arm on a stand, the chassis hidden: hanging straight down, the
    arm's lowest point (the tool's visual, placed by the pinocchio model's forward kinematics) is above the
    floor, where on the base it would be drawn through the chassis and the floor."""
    from app.console.scene import STAND_CLEARANCE

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        scene = RobotScene(server, target_xy=None)
        hanging = [0.0, -math.pi / 2, 0.0]
        snap = {"model": "arm", "axes": ["waist", "shoulder", "elbow"], "position": hanging, "reference": hanging,
                "base_xy": [0.0, 0.0], "controller": "none", "trail": [], "active_disturbances": []}
        scene.update(snap)
        assert all(not h.visible for h in scene.robot.root_visuals) and all(h.visible for h in scene.stand)
        lift = float(scene.base.position[2])
        places = load_model("mobile_manipulator").body_placements(np.array([0.0, 0.0, 0.0, *hanging]))
        p, R = places["elbow_link"]
        tip = p + R @ np.array([0.327 + 0.02, 0.0, 0.0])  # the tool's box: 0.327 m along the forearm, 4 cm long
        assert tip[2] < 0.0  # on the base it would be under the floor
        assert STAND_CLEARANCE <= lift + tip[2] <= STAND_CLEARANCE + 0.01  # clear, on a stand not needlessly tall
        scene.update({**snap, "model": "mobile_manipulator", "axes": ["base_linear", "base_angular", *ARM],
                      "position": [0.0, 0.0, *hanging], "reference": [0.0, 0.0, *hanging]})
        assert all(h.visible for h in scene.robot.root_visuals) and not any(h.visible for h in scene.stand)
        assert float(scene.base.position[2]) == 0.0
    finally:
        server.stop()


ARM = ["waist", "shoulder", "elbow"]

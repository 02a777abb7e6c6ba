"""The 3D view of one session: robot, reference ghost, disturbance arrows, trail, target.

The robot is the URDF the dynamics are built from (``build_urdf()``), drawn
by :class:`~app.console.urdf_view.UrdfView` under a frame moved for the base pose.
Handles are created once and only their properties change afterwards.
"""

from __future__ import annotations

import io
import math
import threading
from functools import lru_cache
from typing import Any

import numpy as np
import viser
import yourdfpy

from app.console.trail import TrailDrawing
from app.console.urdf_view import UrdfView
from robot.description.urdf import build_urdf
from robot.model import DynamicsModel, load_model
from sim.build import body_com

TARGET_XY: tuple[float, float] = (2.0 * math.cos(math.radians(-40.0)), 2.0 * math.sin(math.radians(-40.0)))
"""The red object of the thesis's chapter 4: 2 m away at -40 degrees."""

ROOT = "/mmlab"
ARM_JOINTS = ("waist", "shoulder", "elbow")
GHOST_RGBA = (0.30, 0.60, 1.00, 0.22)
ARROW_RGB = (230, 0, 170)
TRAIL_RGB = (30, 110, 230)
DRAW_TOL = 3e-4
"""Smallest change of a joint angle (rad) or base coordinate (m) that is sent to the browser:
0.3 mm, or 0.017 degrees (0.15 mm at the end of the 0.5 m arm), under a pixel at the
console's zoom. A settled PD loop reading noisy encoders then sends a pose about once a
second instead of every frame; the jitter CTP makes of the same noise (up to about 1 mrad per
frame) still shows."""


@lru_cache(maxsize=1)
def _urdf_text() -> str:
    return build_urdf()


_KINEMATICS_LOCK = threading.Lock()


@lru_cache(maxsize=1)
def _kinematics() -> DynamicsModel:
    """The scene's own model instance (its pinocchio data is used under _KINEMATICS_LOCK only)."""
    return load_model("mobile_manipulator")


@lru_cache(maxsize=1)
def _load_urdf() -> yourdfpy.URDF:
    """The parsed URDF (read only: the scene takes its tree and visuals)."""
    return yourdfpy.URDF.load(io.StringIO(_urdf_text()), build_scene_graph=False, load_meshes=False)


STAND_CLEARANCE = 0.05
"""Gap (m) between the floor and the arm hanging straight down when the arm is drawn alone."""
STAND_RGB = (134, 142, 150)


@lru_cache(maxsize=1)
def arm_stand() -> tuple[float, float]:
    """(lift, mount) in m for drawing the arm alone (the arm-only checks): how far its frame is raised so the
    arm hanging straight down clears the floor by :data:`STAND_CLEARANCE`, and the height of its mount (the
    waist joint) in that frame; from the URDF's joint origins and the tool's visual."""
    urdf = _load_urdf()
    joints = {j.name: j for j in urdf.robot.joints}
    mount = float(joints["waist"].origin[2, 3])
    shoulder = mount + float(joints["shoulder"].origin[2, 3])
    tool = next(j for j in urdf.robot.joints if j.parent == joints["elbow"].child)
    tip = max((0.5 * float(max(v.geometry.box.size)) for v in urdf.link_map[tool.child].visuals
               if v.geometry.box is not None), default=0.0)
    reach = float(np.linalg.norm(joints["elbow"].origin[:3, 3]) + np.linalg.norm(tool.origin[:3, 3])) + tip
    return max(0.0, reach - shoulder) + STAND_CLEARANCE, mount


def _yaw_wxyz(phi: float) -> tuple[float, float, float, float]:
    return (math.cos(phi / 2.0), 0.0, 0.0, math.sin(phi / 2.0))


def pose_from_snapshot(snap: dict[str, Any], key: str = "position") -> tuple[float, float, float, np.ndarray]:
    """(x, y, phi, arm angles) drawn for a snapshot's positions or reference.

    The arm-only model keeps the base at the origin; the base-only model
    holds the arm at zero angles. For the reference, the base is placed
    ahead of the actual one by the path-length error, at the reference heading."""
    axes = snap["axes"]
    values = dict(zip(axes, snap[key], strict=True))
    actual = dict(zip(axes, snap["position"], strict=True))
    x, y = (float(v) for v in snap["base_xy"]) if "base_linear" in axes else (0.0, 0.0)
    phi = float(values.get("base_angular", 0.0))
    if key != "position" and "base_linear" in axes:
        heading = float(actual["base_angular"])
        ds = float(values["base_linear"]) - float(actual["base_linear"])
        x, y = x + ds * math.cos(heading), y + ds * math.sin(heading)
    arm = np.array([float(values.get(j, 0.0)) for j in ("waist", "shoulder", "elbow")])
    return x, y, phi, arm


class RobotScene:
    """Scene nodes of one client (or of the shared scene when given the server).

    The ghost shows the reference pose while a controller tracks one (it is
    hidden in open loop, where there is nothing to track)."""

    def __init__(self, target: viser.ClientHandle | viser.ViserServer, *, target_xy: tuple[float, float] | None = TARGET_XY,
                 show_ghost: bool = True) -> None:
        scene = target.scene
        self.model = _kinematics()
        scene.add_grid(f"{ROOT}/ground", width=12.0, height=12.0, cell_size=0.25, section_size=1.0,
                       position=(1.0, -1.0, 0.0))
        self.base = scene.add_frame(f"{ROOT}/robot", show_axes=False)
        self.robot = UrdfView(scene, _load_urdf(), f"{ROOT}/robot")
        lift, mount = arm_stand()
        self._lift = lift
        side = 0.15  # the post stands beside the arm's plane of swing (waist at 0), a bracket holds the mount
        self.stand = [scene.add_box(f"{ROOT}/robot/stand_post", dimensions=(0.04, 0.04, lift + mount),
                                    color=STAND_RGB, position=(0.0, -side, 0.5 * (mount - lift)), visible=False),
                      scene.add_box(f"{ROOT}/robot/stand_bracket", dimensions=(0.08, side + 0.04, 0.01),
                                    color=STAND_RGB, position=(0.0, -0.5 * side, mount - 0.005), visible=False)]
        """A stand for the arm drawn alone (the base hidden): its hanging arm would go through the chassis."""
        self.show_ghost = show_ghost
        self.ghost_base = scene.add_frame(f"{ROOT}/ghost", show_axes=False, visible=show_ghost)
        self.ghost = UrdfView(scene, _load_urdf(), f"{ROOT}/ghost", color_override=GHOST_RGBA)
        if self.robot.joint_names != ARM_JOINTS:
            raise ValueError(f"the URDF's joints are {self.robot.joint_names}, the scene draws {ARM_JOINTS}")
        self.trail = scene.add_line_segments(f"{ROOT}/trail", np.zeros((1, 2, 3)), TRAIL_RGB, thickness=0.015,
                                             visible=False)
        self.trail_recent = scene.add_line_segments(f"{ROOT}/trail_recent", np.zeros((1, 2, 3)), TRAIL_RGB,
                                                    thickness=0.015, visible=False)
        self._trail = TrailDrawing(self.trail, self.trail_recent)
        self.arrows = scene.add_arrows(f"{ROOT}/disturbances", np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.1]]]), ARROW_RGB,
                                       shaft_radius=0.012, head_radius=0.03, head_length=0.06, visible=False)
        self.target_object = None
        if target_xy is not None:
            self.target_object = scene.add_icosphere(f"{ROOT}/target", radius=0.09, color=(220, 25, 25),
                                                     position=(float(target_xy[0]), float(target_xy[1]), 0.09))
        self._last: dict[str, Any] = {}

    def update(self, snap: dict[str, Any]) -> None:
        """Move everything to the snapshot; unchanged parts send nothing."""
        x, y, phi, arm = pose_from_snapshot(snap)
        alone = snap.get("model") == "arm"
        if alone != self._last.get("arm_alone"):
            self._last["arm_alone"] = alone
            for key in ("pose", "ghost", "base_at_xyz", "base_at_phi", "ghost_at_xyz", "ghost_at_phi"):
                self._last.pop(key, None)
            for handle in (*self.robot.root_visuals, *self.ghost.root_visuals):
                handle.visible = not alone
            for handle in self.stand:
                handle.visible = alone
        z = self._lift if alone else 0.0
        if self._changed("pose", (x, y, phi, *arm)):
            self._place(self.base, "base_at", (x, y, z), phi)
            self.robot.set_angles(arm, DRAW_TOL)
        tracking = self.show_ghost and snap["controller"] != "none"
        if tracking != self._last.get("ghost_on"):
            self.ghost_base.visible = tracking
            self._last["ghost_on"] = tracking
        gx, gy, gphi, garm = pose_from_snapshot(snap, "reference")
        if tracking and self._changed("ghost", (gx, gy, gphi, *garm)):
            self._place(self.ghost_base, "ghost_at", (gx, gy, z), gphi)
            self.ghost.set_angles(garm, DRAW_TOL)
        self._trail.update(snap["trail"])
        self._update_arrows(snap, (x, y, phi, arm))

    def _place(self, frame: Any, key: str, position: tuple[float, float, float], phi: float) -> None:
        """Move a base frame: its position and its heading, each only when it changed by :data:`DRAW_TOL`."""
        if self._changed(f"{key}_xyz", position):
            frame.position = position
        if self._changed(f"{key}_phi", (phi,)):
            frame.wxyz = _yaw_wxyz(phi)

    def _changed(self, key: str, value: tuple[float, ...], tol: float = DRAW_TOL) -> bool:
        old = self._last.get(key)
        if old is not None and len(old) == len(value) and max(abs(a - b) for a, b in zip(old, value, strict=True)) < tol:
            return False
        self._last[key] = value
        return True

    def _update_arrows(self, snap: dict[str, Any], pose: tuple[float, float, float, np.ndarray]) -> None:
        active = snap["active_disturbances"]
        key = (len(active), *pose[:3], *pose[3])
        if not active:
            if self._last.get("arrows_on"):
                self.arrows.visible = False
                self._last["arrows_on"] = False
            return
        if not self._changed("arrows", key):
            return
        lift = np.array([0.0, 0.0, self._lift if self._last.get("arm_alone") else 0.0])  # drawn on its stand
        segments = [s + lift for s in (self._arrow(d, pose) for d in active) if s is not None]
        if not segments:
            return
        self.arrows.points = np.array(segments)
        self.arrows.visible = True
        self._last["arrows_on"] = True

    def _arrow(self, spec: dict[str, Any], pose: tuple[float, float, float, np.ndarray]) -> np.ndarray | None:
        """[tail, head] of one disturbance, anchored at the body it acts on."""
        x, y, phi, arm = pose
        with _KINEMATICS_LOCK:
            places = self.model.body_placements(np.array([x, y, phi, *arm]))
        if spec["kind"] == "body":
            body = spec["body"]
            p, R = places[body]
            local = body_com(self.model, body) if spec["point"] == "com" else spec["point"]
            anchor = p + R @ np.asarray(local, dtype=float)
            f = np.asarray(spec["force"], dtype=float)
            size = float(np.linalg.norm(f))
            if size < 1e-12:
                return None
            direction = f / size
            return np.array([anchor - direction * _arrow_length(size), anchor])
        axis, mag = spec["axis"], float(spec["magnitude"])
        if mag == 0.0:
            return None
        sign = 1.0 if mag > 0 else -1.0
        p, R = places["base_link"]
        if axis == "base_linear":
            start = p + R @ np.array([0.0, 0.0, 0.35])
            return np.array([start, start + sign * R[:, 0] * _arrow_length(abs(mag))])
        if axis == "base_angular":
            start = p + R @ np.array([0.35, 0.0, 0.35])
            return np.array([start, start + sign * R[:, 1] * _arrow_length(abs(mag))])
        body = {"waist": "waist_link", "shoulder": "shoulder_link", "elbow": "elbow_link"}[axis]
        p, R = places[body]
        joint_axis = R[:, 2] if axis == "waist" else -R[:, 1]
        return np.array([p, p + sign * joint_axis * _arrow_length(abs(mag))])


class CameraFollower:
    """Keeps the base in view: the camera looks at the base (offset as framed when following began),
    with the user's view direction and distance.

    Targets are absolute, from the snapshot: the client's camera state may be a frame or two old
    (the browser echoes it back), so moving it by increments would lose part of the base's motion."""

    def __init__(self, client: viser.ClientHandle, look_offset: tuple[float, float, float] = (0.5, -0.2, 0.3)) -> None:
        self.client = client
        self.look_offset = np.asarray(look_offset, dtype=float)
        """Where the camera looks, relative to the base (m, world axes); the console frames the start pose so."""
        self._last: tuple[float, float] | None = None

    def update(self, snap: dict[str, Any], enabled: bool) -> None:
        x, y, _, _ = pose_from_snapshot(snap)
        if not enabled:
            self._last = None
            return
        if self._last is not None and math.hypot(x - self._last[0], y - self._last[1]) < 0.01:
            return
        camera = self.client.camera
        view = np.asarray(camera.position, dtype=float) - np.asarray(camera.look_at, dtype=float)
        target = np.array([x, y, 0.0]) + self.look_offset
        camera.position = target + view  # viser drags look_at along; set it exactly after
        camera.look_at = target
        self._last = (x, y)


def _arrow_length(size: float) -> float:
    """Arrow length (m) for a force (N) or torque (N*m): readable from 0.01 to 1000."""
    return float(np.clip(0.15 + 0.12 * math.log10(1.0 + 10.0 * size), 0.15, 0.7))

"""A URDF drawn in a viser scene with primitives, posed by joint angles.

One frame per joint, nested as in the URDF's tree, holds the joint's child
link; the link's visuals (boxes, cylinders, spheres) hang under it. The
frames' translations are the joints' fixed origins, so moving the robot
only rewrites the rotation (one quaternion) of each joint whose angle
changed: a frame costs one small message, and no forward kinematics runs
per update (the scene tree composes the transforms in the browser).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
import viser.transforms as vtf
import yourdfpy

Quat = tuple[float, float, float, float]


def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product a*b of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def axis_angle_quat(axis: np.ndarray, angle: float) -> Quat:
    """Rotation of ``angle`` (rad) about the unit vector ``axis``."""
    s = math.sin(0.5 * angle)
    return (math.cos(0.5 * angle), float(axis[0]) * s, float(axis[1]) * s, float(axis[2]) * s)


def _origin(matrix: np.ndarray | None) -> tuple[Quat, tuple[float, float, float]]:
    if matrix is None:
        return (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    wxyz = vtf.SO3.from_matrix(matrix[:3, :3]).wxyz
    return (float(wxyz[0]), float(wxyz[1]), float(wxyz[2]), float(wxyz[3])), tuple(float(v) for v in matrix[:3, 3])  # type: ignore[return-value]


def _rgb(visual: yourdfpy.Visual, override: tuple[float, float, float, float] | None) -> tuple[tuple[int, int, int], float | None]:
    rgba = override
    if rgba is None and visual.material is not None and visual.material.color is not None:
        rgba = tuple(float(c) for c in visual.material.color.rgba)  # type: ignore[assignment]
    if rgba is None:
        rgba = (0.7, 0.7, 0.7, 1.0)
    color = (int(round(255 * rgba[0])), int(round(255 * rgba[1])), int(round(255 * rgba[2])))
    return color, (None if rgba[3] >= 1.0 else float(rgba[3]))


@dataclass
class _Joint:
    frame: viser.FrameHandle
    origin: Quat
    axis: np.ndarray
    angle: float | None = None


class UrdfView:
    """Visuals of ``urdf`` under ``root``; :meth:`set_angles` poses its movable joints."""

    def __init__(self, scene: viser.SceneApi, urdf: yourdfpy.URDF, root: str,
                 color_override: tuple[float, float, float, float] | None = None) -> None:
        self._joints: dict[str, _Joint] = {}
        self.joint_names = tuple(urdf.actuated_joint_names)
        children: dict[str, list[yourdfpy.Joint]] = {}
        for joint in urdf.robot.joints:
            children.setdefault(joint.parent, []).append(joint)
        child_links = {joint.child for joint in urdf.robot.joints}
        roots = [link.name for link in urdf.robot.links if link.name not in child_links]
        if len(roots) != 1:
            raise ValueError(f"the URDF must have one root link, not {roots}")
        self.root_visuals = self._add_visuals(scene, urdf.link_map[roots[0]], root, color_override)
        """The root link's visuals (the base's chassis and wheels), hidden when the base is not drawn."""
        stack = [(roots[0], root)]
        while stack:
            link, path = stack.pop()
            for joint in children.get(link, []):
                wxyz, xyz = _origin(joint.origin)
                jpath = f"{path}/{joint.name}"
                frame = scene.add_frame(jpath, show_axes=False, wxyz=wxyz, position=xyz)
                if joint.type in ("revolute", "continuous"):
                    axis = np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), dtype=float)
                    self._joints[joint.name] = _Joint(frame, wxyz, axis / np.linalg.norm(axis))
                elif joint.type != "fixed":
                    raise ValueError(f"joint '{joint.name}': type '{joint.type}' is not drawn")
                self._add_visuals(scene, urdf.link_map[joint.child], jpath, color_override)
                stack.append((joint.child, jpath))

    @staticmethod
    def _add_visuals(scene: viser.SceneApi, link: yourdfpy.Link, path: str,
                     override: tuple[float, float, float, float] | None) -> list[Any]:
        handles: list[Any] = []
        for k, visual in enumerate(link.visuals):
            wxyz, xyz = _origin(visual.origin)
            color, opacity = _rgb(visual, override)
            name = f"{path}/{link.name}_visual_{k}"
            geometry = visual.geometry
            if geometry.box is not None:
                sx, sy, sz = (float(v) for v in geometry.box.size)
                handles.append(scene.add_box(name, color=color, dimensions=(sx, sy, sz), opacity=opacity, wxyz=wxyz,
                                             position=xyz))
            elif geometry.cylinder is not None:
                handles.append(scene.add_cylinder(name, radius=float(geometry.cylinder.radius),
                                                  height=float(geometry.cylinder.length), color=color, opacity=opacity,
                                                  wxyz=wxyz, position=xyz))
            elif geometry.sphere is not None:
                handles.append(scene.add_icosphere(name, radius=float(geometry.sphere.radius), color=color,
                                                   opacity=opacity, wxyz=wxyz, position=xyz))
            else:
                raise ValueError(f"link '{link.name}': only box, cylinder and sphere visuals are drawn")
        return handles

    def set_angles(self, angles: np.ndarray, tol: float = 1e-5) -> None:
        """Joint angles (rad) in the order of :attr:`joint_names`; unchanged joints send nothing."""
        for name, angle in zip(self.joint_names, angles, strict=True):
            joint = self._joints[name]
            a = float(angle)
            if joint.angle is not None and abs(a - joint.angle) < tol:
                continue
            joint.angle = a
            joint.frame.wxyz = quat_mul(joint.origin, axis_angle_quat(joint.axis, a))

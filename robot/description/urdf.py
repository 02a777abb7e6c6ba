"""URDF generated from :mod:`robot.params`: one geometry for dynamics and rendering.

Frames (all zero angles = arm stretched out horizontally along the base's +x):

* ``base_link``: on the ground under the centre of the wheel axles, x forward,
  z up. Mass and yaw inertia of the Pioneer 3-AT; wheels and chassis drawn as
  primitives.
* ``waist_link``: joint ``waist`` about +z at the arm mount (DH d1 along z).
* ``shoulder_link``: joint ``shoulder`` at height d1, axis -y, so a positive
  angle lifts the arm (th2 measured from the horizontal, DH table 2.1).
* ``elbow_link``: joint ``elbow`` at a2 along the shoulder link, axis -y
  (th3 relative to link 2).
* ``tool_link``: fixed at a3 along the elbow link.

Inertias are the thesis's thin rods: centre of mass at mid-length, m*l^2/12
across the rod and ``m*r^2/2`` along it, with ``r = arm.rod_radius`` (0 in the
parameter file: exactly the thesis). ``interop=True`` builds with
``arm.interop_rod_radius`` instead (see :func:`interop_params`), the URDF that
engines needing positive-definite inertias (MuJoCo, Gazebo) load.
"""

from __future__ import annotations

from typing import Literal
from xml.sax.saxutils import quoteattr

from robot.params import RobotParams, load_params

ARM_JOINTS = ("waist", "shoulder", "elbow")
BODY_NAMES = ("base_link", "waist_link", "shoulder_link", "elbow_link", "tool_link")

Variant = Literal["mobile_manipulator", "arm", "base"]
VARIANTS: tuple[str, ...] = ("mobile_manipulator", "arm", "base")

_GREY = "0.35 0.35 0.38 1"
_RED = "0.75 0.12 0.10 1"
_BLACK = "0.08 0.08 0.08 1"
_ORANGE = "0.95 0.55 0.10 1"
_SILVER = "0.75 0.75 0.78 1"


def interop_params(params: RobotParams | None = None) -> RobotParams:
    """``params`` with the rods' radius set to ``arm.interop_rod_radius`` (unless already positive).

    The only change: each link gains ``m r^2 / 2`` about its own axis, so its
    inertia is positive definite and obeys the triangle inequality.
    """
    p = params or load_params()
    if p.arm.rod_radius > 0.0:
        return p
    arm = type(p.arm).model_validate({**p.arm.model_dump(), "rod_radius": p.arm.interop_rod_radius})  # validated
    return p.model_copy(update={"arm": arm})


def rod_inertias(p: RobotParams) -> dict[str, tuple[float, float, float]]:
    """Principal inertias (kg*m^2) of the arm links about their COM in link axes (x, y, z)."""
    a = p.arm
    r2 = a.rod_radius**2

    def axial(m: float) -> float:
        return m * r2 / 2.0

    return {
        "waist_link": (a.m1 * a.d1**2 / 12.0, a.m1 * a.d1**2 / 12.0, axial(a.m1)),
        "shoulder_link": (axial(a.m2), a.m2 * a.a2**2 / 12.0, a.m2 * a.a2**2 / 12.0),
        "elbow_link": (axial(a.m3), a.m3 * a.a3**2 / 12.0, a.m3 * a.a3**2 / 12.0),
    }


def link_coms(p: RobotParams) -> dict[str, tuple[float, float, float]]:
    """Centre of mass of each arm link in its own frame (m): ``arm.com_fraction`` of the way along the rod
    (mid-length by default)."""
    a = p.arm
    c1, c2, c3 = a.com_fraction
    return {"waist_link": (0.0, 0.0, c1 * a.d1), "shoulder_link": (c2 * a.a2, 0.0, 0.0), "elbow_link": (c3 * a.a3, 0.0, 0.0)}


def base_inertia(p: RobotParams) -> tuple[float, tuple[float, float, float], tuple[float, float, float]]:
    """Mass (kg), COM (m, base frame) and principal inertias (kg*m^2) of the base: a uniform box, yaw inertia Jb."""
    b = p.base
    zc = b.chassis_bottom + b.chassis_height / 2.0
    ixx = b.mass * (b.width**2 + b.chassis_height**2) / 12.0
    iyy = b.mass * (b.length**2 + b.chassis_height**2) / 12.0
    return b.mass, (0.0, 0.0, zc), (ixx, iyy, b.yaw_inertia)


def _f(x: float) -> str:
    return repr(float(x))


def _vec(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def _inertial(mass: float, com: tuple[float, float, float], ixx: float, iyy: float, izz: float) -> str:
    return (
        "    <inertial>\n"
        f'      <origin xyz="{_vec(*com)}" rpy="0 0 0"/>\n'
        f'      <mass value="{_f(mass)}"/>\n'
        f'      <inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" izz="{_f(izz)}"/>\n'
        "    </inertial>\n"
    )


def _visual(name: str, geometry: str, xyz: tuple[float, float, float], rpy: tuple[float, float, float], rgba: str) -> str:
    return (
        f"    <visual name={quoteattr(name)}>\n"
        f'      <origin xyz="{_vec(*xyz)}" rpy="{_vec(*rpy)}"/>\n'
        f"      <geometry>{geometry}</geometry>\n"
        f'      <material name={quoteattr(name + "_mat")}><color rgba="{rgba}"/></material>\n'
        "    </visual>\n"
    )


def _collision(geometry: str, xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> str:
    return (
        "    <collision>\n"
        f'      <origin xyz="{_vec(*xyz)}" rpy="{_vec(*rpy)}"/>\n'
        f"      <geometry>{geometry}</geometry>\n"
        "    </collision>\n"
    )


def _shape(name: str, geometry: str, xyz: tuple[float, float, float], rpy: tuple[float, float, float], rgba: str) -> str:
    """A visual and the same primitive as collision."""
    return _visual(name, geometry, xyz, rpy, rgba) + _collision(geometry, xyz, rpy)


def _box(x: float, y: float, z: float) -> str:
    return f'<box size="{_vec(x, y, z)}"/>'


def _cylinder(radius: float, length: float) -> str:
    return f'<cylinder radius="{_f(radius)}" length="{_f(length)}"/>'


def _chassis(p: RobotParams, collisions: bool = False) -> str:
    """The chassis box and top plate drawn on ``base_link`` (the box also as collision if asked)."""
    b = p.base
    zc = b.chassis_bottom + b.chassis_height / 2.0
    chassis_w = b.track - b.wheel_width - 0.01
    part = _shape if collisions else _visual
    out = part("chassis", _box(b.length, chassis_w, b.chassis_height), (0.0, 0.0, zc), (0, 0, 0), _RED)
    top = b.chassis_bottom + b.chassis_height - 0.005
    return out + _visual("top_plate", _box(b.length * 0.9, b.width * 0.8, 0.01), (0.0, 0.0, top), (0, 0, 0), _BLACK)


def _base_link(p: RobotParams) -> str:
    b = p.base
    mass, com, (ixx, iyy, iz) = base_inertia(p)
    body = _inertial(mass, com, ixx, iyy, iz) + _chassis(p)
    for side, y in (("left", b.track / 2.0), ("right", -b.track / 2.0)):
        radius = b.wheel_radius_left if side == "left" else b.wheel_radius_right
        for end, x in (("front", b.wheelbase / 2.0), ("rear", -b.wheelbase / 2.0)):
            wheel = _cylinder(radius, b.wheel_width)
            body += _visual(f"wheel_{end}_{side}", wheel, (x, y, radius), (1.5707963267948966, 0, 0), _BLACK)
    return '  <link name="base_link">\n' + body + "  </link>\n"


def _arm_links(p: RobotParams, collisions: bool = False) -> str:
    """The arm's links; ``collisions``: each link with mass also gets its rod as a collision shape."""
    a = p.arm
    r = a.visual_radius
    half_pi = 1.5707963267948966
    inertia, com = rod_inertias(p), link_coms(p)
    part = _shape if collisions else _visual
    out = '  <link name="waist_link">\n'
    out += _inertial(a.m1, com["waist_link"], *inertia["waist_link"])
    out += part("waist", _cylinder(2.0 * r, a.d1), (0.0, 0.0, a.d1 / 2.0), (0, 0, 0), _SILVER)
    out += "  </link>\n"
    out += '  <link name="shoulder_link">\n'
    out += _inertial(a.m2, com["shoulder_link"], *inertia["shoulder_link"])
    out += part("upper_arm", _cylinder(r, a.a2), (a.a2 / 2.0, 0.0, 0.0), (0, half_pi, 0), _ORANGE)
    out += _visual("shoulder_hub", _cylinder(1.3 * r, 2.4 * r), (0.0, 0.0, 0.0), (half_pi, 0, 0), _GREY)
    out += "  </link>\n"
    out += '  <link name="elbow_link">\n'
    out += _inertial(a.m3, com["elbow_link"], *inertia["elbow_link"])
    out += part("forearm", _cylinder(0.8 * r, a.a3), (a.a3 / 2.0, 0.0, 0.0), (0, half_pi, 0), _ORANGE)
    out += _visual("elbow_hub", _cylinder(1.1 * r, 2.2 * r), (0.0, 0.0, 0.0), (half_pi, 0, 0), _GREY)
    out += "  </link>\n"
    out += '  <link name="tool_link">\n'  # massless: no collision (MuJoCo would infer a mass from one)
    out += _visual("gripper", _box(0.04, 0.05, 0.03), (0.0, 0.0, 0.0), (0, 0, 0), _GREY)
    out += "  </link>\n"
    return out


def _revolute(name: str, parent: str, child: str, xyz: tuple[float, float, float], axis: tuple[float, float, float]) -> str:
    return (
        f'  <joint name="{name}" type="revolute">\n'
        f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        f'    <origin xyz="{_vec(*xyz)}" rpy="0 0 0"/>\n'
        f'    <axis xyz="{_vec(*axis)}"/>\n'
        '    <limit lower="-12.566370614359172" upper="12.566370614359172" effort="1000" velocity="1000"/>\n'
        "  </joint>\n"
    )


def _fixed(name: str, parent: str, child: str, xyz: tuple[float, float, float]) -> str:
    return (
        f'  <joint name="{name}" type="fixed">\n'
        f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        f'    <origin xyz="{_vec(*xyz)}" rpy="0 0 0"/>\n'
        "  </joint>\n"
    )


def _arm_joints(p: RobotParams, root: str, mount: tuple[float, float, float]) -> str:
    a = p.arm
    return (
        _revolute("waist", root, "waist_link", mount, (0.0, 0.0, 1.0))
        + _revolute("shoulder", "waist_link", "shoulder_link", (0.0, 0.0, a.d1), (0.0, -1.0, 0.0))
        + _revolute("elbow", "shoulder_link", "elbow_link", (a.a2, 0.0, 0.0), (0.0, -1.0, 0.0))
        + _fixed("tool", "elbow_link", "tool_link", (a.a3, 0.0, 0.0))
    )


def build_urdf(params: RobotParams | None = None, variant: Variant = "mobile_manipulator", interop: bool = False) -> str:
    """URDF text for the whole robot, the arm on a fixed mount, or the base alone.

    The mobile manipulator's root is ``base_link``; its planar motion is not a
    URDF joint (pinocchio adds a planar root joint, the renderer moves a frame).
    ``interop``: rods of radius ``arm.interop_rod_radius`` (:func:`interop_params`).
    """
    p = interop_params(params) if interop else (params or load_params())
    parts = ['<?xml version="1.0"?>\n', f'<robot name="mmlab_{variant}">\n']
    if variant == "mobile_manipulator":
        parts += [_base_link(p), _arm_links(p), _arm_joints(p, "base_link", tuple(p.arm.mount))]
    elif variant == "arm":
        parts += ['  <link name="arm_mount"/>\n', _arm_links(p), _arm_joints(p, "arm_mount", (0.0, 0.0, 0.0))]
    elif variant == "base":
        parts += [_base_link(p)]
    else:
        raise ValueError(f"unknown URDF variant {variant!r}; choose one of {', '.join(VARIANTS)}")
    parts.append("</robot>\n")
    return "".join(parts)

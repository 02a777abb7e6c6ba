"""The URDF for other tools (ROS 2, MuJoCo, Drake, Gazebo): everything a plant needs, from :mod:`robot.params`.

The simulator's own URDF (:func:`robot.description.urdf.build_urdf`) is the
thesis's model: ideal thin rods, wide joint limits, the base a single link.
This export is the same robot, frames, masses and centres of mass, with what
other tools need and the simulator does not read:

* Inertias physically valid: the rods get ``arm.interop_rod_radius``
  (``m r^2/2`` about their own axis; :func:`interop_params`).
* ``<limit>``: lower/upper from ``arm.joint_limits``, effort from
  ``arm.torque_limits``, velocity from ``arm.velocity_limits``.
* ``<dynamics damping>``: the viscous friction ``arm.friction``.
* Armature: each arm joint's ``<transmission>`` (``SimpleTransmission``)
  carries the joint's reduction N (``arm.gear_ratios``) as
  ``<mechanicalReduction>``, and Drake's extension elements
  ``<drake:gear_ratio value="N"/>`` and ``<drake:rotor_inertia value="J"/>``
  with ``J = armature / N^2``, so ``J N^2`` (what Drake adds to the mass
  matrix) is the params file's ``arm.armature``.
* ``<collision>`` shapes: the visual primitives (boxes and cylinders) of
  every link with mass (the massless ``tool_link`` has none: MuJoCo would
  infer a mass from it).
* The four wheels: links ``wheel_{front,rear}_{left,right}_link`` on
  continuous joints ``wheel_{front,rear}_{left,right}`` about the base's +y,
  each a solid cylinder of ``base.wheel_mass``; ``base_link`` keeps the rest
  of the base, so the base with its wheels has the simulator's mass, centre
  of mass and inertia. Wheel effort limit: half a side's ``base.torque_limit``
  (two wheels per side); velocity limit ``base.wheel_velocity_limit``. The
  base's own losses (Cv, Cw) and its no-side-slip rolling are properties of
  the wheel-ground contact, which a URDF does not describe.
* A ``<ros2_control>`` block (``type="system"``, mock hardware by default):
  every arm and wheel joint with an ``effort`` command interface (its range
  the effort limit) and ``position``, ``velocity`` and ``effort`` state
  interfaces.

The base's planar motion is not a joint (a mobile robot's root floats; ROS
places it by odometry). Variants as :func:`build_urdf`'s.
"""

from __future__ import annotations

import math

from robot.description.urdf import (
    VARIANTS,
    Variant,
    _arm_links,
    _chassis,
    _cylinder,
    _f,
    _inertial,
    _shape,
    _vec,
    base_inertia,
    interop_params,
)
from robot.params import RobotParams, load_params

WHEELS = ("wheel_front_left", "wheel_front_right", "wheel_rear_left", "wheel_rear_right")
"""Wheel joint names (each on link ``<name>_link``)."""
HALF_PI = 0.5 * math.pi
ROS2_CONTROL_PLUGIN = "mock_components/GenericSystem"
"""The default hardware plugin of the ros2_control block (ros2_control's mock system); replace it for a real robot."""


def wheel_positions(p: RobotParams) -> dict[str, tuple[float, float, float]]:
    """Wheel centres in the base frame (m), by wheel joint name."""
    b = p.base
    out = {}
    for name in WHEELS:
        x = b.wheelbase / 2.0 if "front" in name else -b.wheelbase / 2.0
        left = name.endswith("left")
        out[name] = (x, b.track / 2.0 if left else -b.track / 2.0, b.wheel_radius_left if left else b.wheel_radius_right)
    return out


def wheel_inertia(p: RobotParams, name: str) -> tuple[float, float, float]:
    """Principal inertias (kg*m^2, base axes) of one wheel as a solid cylinder about the base's y axis."""
    b = p.base
    r = wheel_positions(p)[name][2]
    across = b.wheel_mass * (3.0 * r**2 + b.wheel_width**2) / 12.0
    return across, b.wheel_mass * r**2 / 2.0, across


def chassis_inertia(p: RobotParams) -> tuple[float, tuple[float, float, float], tuple[float, float, float]]:
    """Mass (kg), COM (m) and principal inertias (kg*m^2) of ``base_link`` without its wheels.

    The simulator's base (:func:`base_inertia`) minus the four wheels, about
    the remainder's own centre of mass (parallel-axis theorem; the wheels sit
    symmetrically, so the products of inertia stay zero).
    """
    mass, com, diag = base_inertia(p)
    wheels = wheel_positions(p)
    mw = p.base.wheel_mass
    rest = mass - mw * len(wheels)
    if rest <= 0.0:
        raise ValueError(f"base.wheel_mass: four wheels of {mw:g} kg weigh more than the base's {mass:g} kg")
    zc = (mass * com[2] - mw * sum(w[2] for w in wheels.values())) / rest
    # inertia about the point (0, 0, zc) of the whole base, minus each wheel's about the same point
    out = []
    for axis in range(3):
        others = [i for i in range(3) if i != axis]

        def arm2(pt: tuple[float, float, float], o: list[int] = others) -> float:
            shifted = (pt[0], pt[1], pt[2] - zc)
            return sum(shifted[i] ** 2 for i in o)

        whole = diag[axis] + mass * arm2(com)
        wheel_part = sum(wheel_inertia(p, n)[axis] + mw * arm2(pos) for n, pos in wheels.items())
        out.append(whole - wheel_part)
    ixx, iyy, izz = out
    if min(out) <= 0.0 or ixx + iyy < izz or iyy + izz < ixx or ixx + izz < iyy:
        raise ValueError(f"base.wheel_mass: {mw:g} kg wheels leave the chassis a non-physical inertia {out}")
    return rest, (0.0, 0.0, zc), (ixx, iyy, izz)


def _base_links(p: RobotParams) -> str:
    b = p.base
    mass, com, diag = chassis_inertia(p)
    out = '  <link name="base_link">\n' + _inertial(mass, com, *diag) + _chassis(p, collisions=True) + "  </link>\n"
    for name, (_, _, r) in wheel_positions(p).items():
        ixx, iyy, izz = wheel_inertia(p, name)
        out += f'  <link name="{name}_link">\n' + _inertial(b.wheel_mass, (0.0, 0.0, 0.0), ixx, iyy, izz)
        out += _shape(name, _cylinder(r, b.wheel_width), (0.0, 0.0, 0.0), (HALF_PI, 0, 0), "0.08 0.08 0.08 1")
        out += "  </link>\n"
    for name, pos in wheel_positions(p).items():
        out += (
            f'  <joint name="{name}" type="continuous">\n'
            f'    <parent link="base_link"/>\n    <child link="{name}_link"/>\n'
            f'    <origin xyz="{_vec(*pos)}" rpy="0 0 0"/>\n'
            '    <axis xyz="0 1 0"/>\n'
            f'    <limit effort="{_f(b.torque_limit / 2.0)}" velocity="{_f(b.wheel_velocity_limit)}"/>\n'
            '    <dynamics damping="0" friction="0"/>\n'
            "  </joint>\n"
        )
    return out


def _arm_joints(p: RobotParams, root: str, mount: tuple[float, float, float]) -> str:
    a = p.arm
    specs = (("waist", root, "waist_link", mount, (0.0, 0.0, 1.0)),
             ("shoulder", "waist_link", "shoulder_link", (0.0, 0.0, a.d1), (0.0, -1.0, 0.0)),
             ("elbow", "shoulder_link", "elbow_link", (a.a2, 0.0, 0.0), (0.0, -1.0, 0.0)))
    out = ""
    for i, (name, parent, child, xyz, axis) in enumerate(specs):
        lo, hi = a.joint_limits[i]
        out += (
            f'  <joint name="{name}" type="revolute">\n'
            f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
            f'    <origin xyz="{_vec(*xyz)}" rpy="0 0 0"/>\n'
            f'    <axis xyz="{_vec(*axis)}"/>\n'
            f'    <limit lower="{_f(lo)}" upper="{_f(hi)}" effort="{_f(a.torque_limits[i])}" '
            f'velocity="{_f(a.velocity_limits[i])}"/>\n'
            f'    <dynamics damping="{_f(a.friction[i])}" friction="0"/>\n'
            "  </joint>\n"
        )
    out += (
        '  <joint name="tool" type="fixed">\n'
        '    <parent link="elbow_link"/>\n    <child link="tool_link"/>\n'
        f'    <origin xyz="{_vec(a.a3, 0.0, 0.0)}" rpy="0 0 0"/>\n'
        "  </joint>\n"
    )
    return out


def _transmissions(p: RobotParams) -> str:
    a = p.arm
    out = ""
    for name, n, armature in zip(("waist", "shoulder", "elbow"), a.gear_ratios, a.armature, strict=True):
        out += (
            f'  <transmission name="{name}_transmission">\n'
            "    <type>transmission_interface/SimpleTransmission</type>\n"
            f'    <joint name="{name}">\n'
            "      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>\n"
            "    </joint>\n"
            f'    <actuator name="{name}_motor">\n'
            f"      <mechanicalReduction>{_f(n)}</mechanicalReduction>\n"
            f'      <drake:gear_ratio value="{_f(n)}"/>\n'
            f'      <drake:rotor_inertia value="{_f(armature / n**2)}"/>\n'
            "    </actuator>\n"
            "  </transmission>\n"
        )
    return out


def effort_limits(p: RobotParams, variant: Variant) -> dict[str, float]:
    """Effort limit (N*m) of every actuated joint of ``variant``, by joint name, in the export's order."""
    out: dict[str, float] = {}
    if variant != "base":
        out.update(zip(("waist", "shoulder", "elbow"), p.arm.torque_limits, strict=True))
    if variant != "arm":
        out.update({w: p.base.torque_limit / 2.0 for w in WHEELS})
    return out


def _ros2_control(p: RobotParams, variant: Variant) -> str:
    out = (f'  <ros2_control name="mmlab_{variant}" type="system">\n'
           f"    <hardware>\n      <plugin>{ROS2_CONTROL_PLUGIN}</plugin>\n    </hardware>\n")
    for name, limit in effort_limits(p, variant).items():
        out += (
            f'    <joint name="{name}">\n'
            '      <command_interface name="effort">\n'
            f'        <param name="min">{_f(-limit)}</param>\n'
            f'        <param name="max">{_f(limit)}</param>\n'
            "      </command_interface>\n"
            '      <state_interface name="position"/>\n'
            '      <state_interface name="velocity"/>\n'
            '      <state_interface name="effort"/>\n'
            "    </joint>\n"
        )
    return out + "  </ros2_control>\n"


def export_urdf(params: RobotParams | None = None, variant: Variant = "mobile_manipulator") -> str:
    """The URDF other tools load as is (see the module docstring for what it carries).

    Parameters
    ----------
    params : RobotParams or None
        The robot's numbers (SI); None: the params file. Made positive-definite by :func:`interop_params`.
    variant : {"mobile_manipulator", "arm", "base"}
        The whole robot, the arm on a fixed mount, or the base alone.

    Returns
    -------
    str
        The URDF text: links with inertias (kg, kg*m^2), joint limits (rad, N*m, rad/s), damping,
        transmissions, collisions, wheels and ros2_control.

    Raises
    ------
    ValueError
        An unknown ``variant``.
    """
    if variant not in VARIANTS:
        raise ValueError(f"unknown URDF variant {variant!r}; choose one of {', '.join(VARIANTS)}")
    p = interop_params(params or load_params())
    parts = ['<?xml version="1.0"?>\n',
             f'<robot name="mmlab_{variant}" xmlns:drake="http://drake.mit.edu">\n']
    if variant != "arm":
        parts.append(_base_links(p))
    if variant == "arm":
        parts += ['  <link name="arm_mount"/>\n', _arm_links(p, collisions=True), _arm_joints(p, "arm_mount", (0.0, 0.0, 0.0))]
    elif variant == "mobile_manipulator":
        parts += [_arm_links(p, collisions=True), _arm_joints(p, "base_link", tuple(p.arm.mount))]  # type: ignore[arg-type]
    if variant != "base":
        parts.append(_transmissions(p))
    parts += [_ros2_control(p, variant), "</robot>\n"]
    return "".join(parts)

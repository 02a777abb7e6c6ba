"""MJCF (MuJoCo's format) generated from :mod:`robot.params`, beside the URDF builder.

The same bodies, frames, masses, inertias (with the interop rod radius, see
:func:`robot.description.urdf.interop_params`: MuJoCo refuses a zero
principal inertia), joint axes, rotor inertias (``armature``) and viscous
friction (``damping``) as :func:`robot.description.urdf.build_urdf`.

The base (variants ``base`` and ``mobile_manipulator``) is the planar body of
the thesis expressed as three joints of ``base_link`` in this order: slides
``base_x`` and ``base_y`` along the world axes, then hinge ``base_yaw`` about
+z. What maps exactly and what does not:

* Wheel torques: two actuators ``tau_r``, ``tau_l`` with a site transmission
  at ``base_drive`` (the base origin), gear ``[1/(2R), 0, 0, 0, 0, +-L/(2R)]``:
  a force along the heading and a yaw torque in the base frame, i.e. the
  thesis's input matrix B (eq. 2.15, its half net traction included).
* Friction: damping Cv on both slides and Cw on the yaw hinge. Along the
  heading that is the thesis's ``-Cv v``; across it, it damps a side speed
  the thesis forbids.
* No side slip (``-x_d sin(phi) + y_d cos(phi) = 0``) is a non-holonomic
  constraint; MuJoCo's equality constraints are holonomic (connect, weld,
  joint, tendon), so it is not in the model. The base can therefore slip
  sideways when a lateral force acts on it; in motions without lateral force
  (straight driving, turning in place, an arm swinging in the heading's
  vertical plane) the constraint carries no force and both models agree.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from robot.description.urdf import VARIANTS, Variant, base_inertia, interop_params, link_coms, rod_inertias
from robot.params import RobotParams, load_params

BASE_JOINTS = ("base_x", "base_y", "base_yaw")
"""MJCF joints of the planar base, in qpos order."""
DRIVE_SITE = "base_drive"

_NO_CONTACT = {"contype": "0", "conaffinity": "0"}


def _f(x: float) -> str:
    return repr(float(x))


def _vec(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def _inertial(body: ET.Element, mass: float, com: tuple[float, float, float], diag: tuple[float, float, float]) -> None:
    ET.SubElement(body, "inertial", pos=_vec(*com), mass=_f(mass), diaginertia=_vec(*diag))


def _geom(body: ET.Element, name: str, rgba: str, **attrs: str) -> None:
    ET.SubElement(body, "geom", name=name, rgba=rgba, **attrs)


def _hinge(body: ET.Element, name: str, axis: tuple[float, float, float], damping: float, armature: float,
           limits: tuple[float, float] | None) -> None:
    extra = {"range": _vec(*limits)} if limits is not None else {}
    ET.SubElement(body, "joint", name=name, type="hinge", axis=_vec(*axis), damping=_f(damping), armature=_f(armature),
                  **extra)


def _base(parent: ET.Element, p: RobotParams) -> ET.Element:
    b = p.base
    body = ET.SubElement(parent, "body", name="base_link", pos="0 0 0")
    ET.SubElement(body, "joint", name="base_x", type="slide", axis="1 0 0", damping=_f(b.linear_friction))
    ET.SubElement(body, "joint", name="base_y", type="slide", axis="0 1 0", damping=_f(b.linear_friction))
    ET.SubElement(body, "joint", name="base_yaw", type="hinge", axis="0 0 1", damping=_f(b.angular_friction))
    mass, com, diag = base_inertia(p)
    _inertial(body, mass, com, diag)
    ET.SubElement(body, "site", name=DRIVE_SITE, pos="0 0 0", size="0.01")
    zc = com[2]
    chassis_w = b.track - b.wheel_width - 0.01
    _geom(body, "chassis", "0.75 0.12 0.10 1", type="box", pos=_vec(0, 0, zc),
          size=_vec(b.length / 2.0, chassis_w / 2.0, b.chassis_height / 2.0))
    for side, y, radius in (("left", b.track / 2.0, b.wheel_radius_left), ("right", -b.track / 2.0, b.wheel_radius_right)):
        for end, x in (("front", b.wheelbase / 2.0), ("rear", -b.wheelbase / 2.0)):
            half = b.wheel_width / 2.0
            _geom(body, f"wheel_{end}_{side}", "0.08 0.08 0.08 1", type="cylinder", size=_f(radius),
                  fromto=_vec(x, y - half, radius, x, y + half, radius))
    return body


def _arm(parent: ET.Element, p: RobotParams, mount: tuple[float, float, float], limits: bool) -> None:
    a = p.arm
    rng = [tuple(lim) if limits else None for lim in a.joint_limits]
    inertia, com = rod_inertias(p), link_coms(p)
    r = a.visual_radius
    waist = ET.SubElement(parent, "body", name="waist_link", pos=_vec(*mount))
    _hinge(waist, "waist", (0.0, 0.0, 1.0), a.friction[0], a.armature[0], rng[0])
    _inertial(waist, a.m1, com["waist_link"], inertia["waist_link"])
    _geom(waist, "waist", "0.75 0.75 0.78 1", type="cylinder", size=_f(2.0 * r), fromto=_vec(0, 0, 0, 0, 0, a.d1))
    shoulder = ET.SubElement(waist, "body", name="shoulder_link", pos=_vec(0.0, 0.0, a.d1))
    _hinge(shoulder, "shoulder", (0.0, -1.0, 0.0), a.friction[1], a.armature[1], rng[1])
    _inertial(shoulder, a.m2, com["shoulder_link"], inertia["shoulder_link"])
    _geom(shoulder, "upper_arm", "0.95 0.55 0.10 1", type="capsule", size=_f(r), fromto=_vec(0, 0, 0, a.a2, 0, 0))
    elbow = ET.SubElement(shoulder, "body", name="elbow_link", pos=_vec(a.a2, 0.0, 0.0))
    _hinge(elbow, "elbow", (0.0, -1.0, 0.0), a.friction[2], a.armature[2], rng[2])
    _inertial(elbow, a.m3, com["elbow_link"], inertia["elbow_link"])
    _geom(elbow, "forearm", "0.95 0.55 0.10 1", type="capsule", size=_f(0.8 * r), fromto=_vec(0, 0, 0, a.a3, 0, 0))
    ET.SubElement(elbow, "site", name="tool", pos=_vec(a.a3, 0.0, 0.0), size="0.02")


def _actuators(root: ET.Element, p: RobotParams, variant: str, limits: bool) -> None:
    act = ET.SubElement(root, "actuator")
    if variant != "arm":
        b = p.base
        L = b.track
        force = {"forcerange": _vec(-b.torque_limit, b.torque_limit)} if limits else {}
        for name, radius, sign in (("tau_r", b.wheel_radius_right, 1.0), ("tau_l", b.wheel_radius_left, -1.0)):
            gear = _vec(1.0 / (2.0 * radius), 0.0, 0.0, 0.0, 0.0, sign * L / (2.0 * radius))
            ET.SubElement(act, "general", name=name, site=DRIVE_SITE, gear=gear, **force)
    if variant != "base":
        for (name, joint), limit in zip((("tau1", "waist"), ("tau2", "shoulder"), ("tau3", "elbow")), p.arm.torque_limits,
                                        strict=True):
            force = {"forcerange": _vec(-limit, limit)} if limits else {}
            ET.SubElement(act, "motor", name=name, joint=joint, gear="1", **force)


def build_mjcf(params: RobotParams | None = None, variant: Variant = "mobile_manipulator", timestep: float = 1e-3,
               limits: bool = True) -> str:
    """MJCF text of the whole robot, the arm on a fixed mount, or the base alone.

    Always built with :func:`interop_params` (MuJoCo needs positive-definite
    inertias). ``timestep`` (s) and RK4 are the defaults of ``<option>``.
    Actuators in the order of the model's ``u``: ``tau_r, tau_l`` (base),
    ``tau1..tau3`` (arm joints).
    ``limits``: joint ``range`` from ``arm.joint_limits`` and actuator
    ``forcerange`` from ``arm.torque_limits`` and ``base.torque_limit`` (MuJoCo
    enforces both). ``False`` leaves them out, as the simulator does (the
    thesis's tests swing the arm beyond the joint limits; a scenario saturates
    torques only when it asks): the cross-check's model.

    Parameters
    ----------
    params : RobotParams or None
        The robot's numbers (SI); None: the params file.
    variant : {"mobile_manipulator", "arm", "base"}
        The whole robot, the arm on a fixed mount, or the base alone.
    timestep : float
        MuJoCo's integration step (s).
    limits : bool
        Joint ranges (rad) and actuator force ranges (N*m) from the params file; False leaves them out.

    Returns
    -------
    str
        The MJCF text.
    """
    if variant not in VARIANTS:
        raise ValueError(f"unknown MJCF variant {variant!r}; choose one of {', '.join(VARIANTS)}")
    p = interop_params(params or load_params())
    root = ET.Element("mujoco", model=f"mmlab_{variant}")
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    ET.SubElement(root, "option", timestep=_f(timestep), integrator="RK4", gravity=_vec(0.0, 0.0, -p.gravity))
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "geom", group="1", **_NO_CONTACT)
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", name="sun", pos="0 0 3", dir="0 0 -1", directional="true")
    floor_z = -(p.arm.d1 + p.arm.a2 + p.arm.a3) if variant == "arm" else 0.0  # below the hanging arm
    _geom(world, "floor", "0.85 0.85 0.85 1", type="plane", size="3 3 0.01", pos=_vec(0.0, 0.0, floor_z), group="0")
    if variant == "arm":
        _arm(world, p, (0.0, 0.0, 0.0), limits)
    else:
        base = _base(world, p)
        if variant == "mobile_manipulator":
            _arm(base, p, tuple(p.arm.mount), limits)  # type: ignore[arg-type]
    _actuators(root, p, variant, limits)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"

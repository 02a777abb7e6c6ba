"""Flatten a pinocchio-backed model into arrays the compiled kernel reads."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robot.model import DynamicsModel
from sim.kernel.dynamics import (
    B_AXIS,
    B_INERTIA,
    B_MASS,
    B_MOMENT,
    B_PARENT,
    B_ROT,
    B_TRANS,
    BODY,
    H_GRAVITY,
    H_HAS_BASE,
    H_NB,
    H_NV,
    HEADER,
    packed_size,
)


def _inertia_about_origin(inertia: pin.Inertia) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, first moment m*c, rotational inertia about the frame origin)."""
    m = float(inertia.mass)
    c = np.array(inertia.lever, dtype=float)
    I_com = np.array(inertia.inertia, dtype=float)
    I_origin = I_com + m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    return m, m * c, I_origin


@dataclass(frozen=True)
class CompiledTree:
    """Arrays of one model for the kernel.

    Bodies 0..nb-1 are the revolute links in order; ``parent[i] == -1`` means
    the root (the base body, or the fixed world for the arm alone).
    Transforms are the child joint frame in the parent's, at zero angle.
    ``packed`` is the same data in the one-vector layout the compiled kernel
    takes (see :mod:`sim.kernel.dynamics`).
    """

    parent: np.ndarray  # (nb,) int64
    rot: np.ndarray  # (nb, 3, 3)
    trans: np.ndarray  # (nb, 3)
    axis: np.ndarray  # (nb, 3) joint axis in the child frame
    mass: np.ndarray  # (nb + 1,) kg; last entry the base (0 without one)
    moment: np.ndarray  # (nb + 1, 3) first moment m*c in the body frame (kg*m)
    inertia: np.ndarray  # (nb + 1, 3, 3) rotational inertia about the body origin (kg*m^2)
    has_base: int  # 1 when v starts with [v, omega]
    armature: np.ndarray  # (nv,)
    friction: np.ndarray  # (nv,)
    gravity: float  # m/s^2
    input_matrix: np.ndarray  # (nv, nu)
    packed: np.ndarray  # kernel layout of all of the above but the input matrix

    @property
    def nb(self) -> int:
        return int(self.parent.shape[0])

    @property
    def nv(self) -> int:
        return int(self.armature.shape[0])



def pack_tree(parent: np.ndarray, rot: np.ndarray, trans: np.ndarray, axis: np.ndarray, mass: np.ndarray,
              moment: np.ndarray, inertia: np.ndarray, has_base: int, armature: np.ndarray, friction: np.ndarray,
              gravity: float) -> np.ndarray:
    """The kernel's one-vector layout of a tree (header, body blocks, armature, friction, locked-axis mask)."""
    nb, nv = parent.shape[0], armature.shape[0]
    out = np.zeros(packed_size(nb, nv))
    out[H_NB], out[H_NV], out[H_HAS_BASE], out[H_GRAVITY] = nb, nv, has_base, gravity
    for i in range(nb + 1):
        b = HEADER + BODY * i
        if i < nb:
            out[b + B_PARENT] = nb if parent[i] < 0 else parent[i]
            out[b + B_ROT : b + B_ROT + 9] = rot[i].reshape(9)
            out[b + B_TRANS : b + B_TRANS + 3] = trans[i]
            out[b + B_AXIS : b + B_AXIS + 3] = axis[i]
        else:
            out[b + B_PARENT] = -1
        out[b + B_MASS] = mass[i]
        out[b + B_MOMENT : b + B_MOMENT + 3] = moment[i]
        out[b + B_INERTIA : b + B_INERTIA + 9] = inertia[i].reshape(9)
    o = HEADER + BODY * (nb + 1)
    out[o : o + nv] = armature
    out[o + nv : o + 2 * nv] = friction
    return out


def with_locked_axes(packed: np.ndarray, locked: np.ndarray) -> np.ndarray:
    """Copy of a packed tree whose axes with ``locked[i]`` true are held still
    (their accelerations forced to zero: an ideal brake)."""
    nb, nv = int(packed[H_NB]), int(packed[H_NV])
    out = packed.copy()
    o = HEADER + BODY * (nb + 1) + 2 * nv
    out[o : o + nv] = np.asarray(locked, dtype=float)
    return out


def compile_tree(model: DynamicsModel) -> CompiledTree:
    """Read the tree of ``model`` from its pinocchio model."""
    pm = model.pin_model
    parents: list[int] = []
    rots: list[np.ndarray] = []
    trans: list[np.ndarray] = []
    axes: list[np.ndarray] = []
    inertias: list[tuple[float, np.ndarray, np.ndarray]] = []
    base_inertia: tuple[float, np.ndarray, np.ndarray] = (0.0, np.zeros(3), np.zeros((3, 3)))
    body_of_joint: dict[int, int] = {}
    q0 = pin.neutral(pm)
    for j in range(1, pm.njoints):
        joint = pm.joints[j]
        if pm.names[j] == "root_joint":
            base_inertia = _inertia_about_origin(pm.inertias[j])
            body_of_joint[j] = -1
            continue
        if joint.nv != 1:
            raise ValueError(f"joint {pm.names[j]!r}: only revolute joints are supported in the kernel")
        jd = joint.createData()
        joint.calc(jd, q0)
        S = np.array(jd.S).reshape(6)
        if np.linalg.norm(S[:3]) > 1e-12 or abs(np.linalg.norm(S[3:]) - 1.0) > 1e-12:
            raise ValueError(f"joint {pm.names[j]!r} is not revolute")
        placement = pm.jointPlacements[j]
        parent_joint = pm.parents[j]
        parents.append(-1 if parent_joint == 0 else body_of_joint[parent_joint])
        rots.append(np.array(placement.rotation))
        trans.append(np.array(placement.translation))
        axes.append(S[3:].copy())
        inertias.append(_inertia_about_origin(pm.inertias[j]))
        body_of_joint[j] = len(parents) - 1
    nb = len(parents)
    all_inertias = [*inertias, base_inertia]
    arm_armature = np.array(pm.armature[pm.nv - nb :], dtype=float) if nb else np.zeros(0)
    armature = np.concatenate((np.zeros(2), arm_armature)) if model.has_base else arm_armature
    fields = {
        "parent": np.array(parents, dtype=np.int64),
        "rot": np.array(rots).reshape(nb, 3, 3),
        "trans": np.array(trans).reshape(nb, 3),
        "axis": np.array(axes).reshape(nb, 3),
        "mass": np.array([m for m, _, _ in all_inertias]),
        "moment": np.array([h for _, h, _ in all_inertias]).reshape(nb + 1, 3),
        "inertia": np.array([i for _, _, i in all_inertias]).reshape(nb + 1, 3, 3),
        "has_base": 1 if model.has_base else 0,
        "armature": armature,
        "friction": model.friction_coefficients(),
        "gravity": float(model.params.gravity),
    }
    return CompiledTree(**fields, input_matrix=model.input_matrix(), packed=pack_tree(**fields))

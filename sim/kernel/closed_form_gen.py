"""Generate :mod:`sim.kernel.closed_form_generated`: the robot's dynamics in closed form, as compiled code.

Run ``python -m sim.kernel.closed_form_gen`` to rewrite ``sim/kernel/closed_form_generated.py`` (a test checks
that the committed file is what this prints). Needs sympy (the ``test`` extra); the simulator does not.

For each tree *structure* of this robot (the arm alone, the arm on the no-slip base) the joint frame
rotations at zero angle and the joint axes are taken as exact constants from the robot's packed tree
(they are geometry, 0 and +-1 here); every other number the kernel's tree holds stays a symbol read from
the tree at run time: masses, first moments, rotational inertias (all nine entries), joint placements,
armatures and gravity. So perturbed or identified models, other centres of mass and rod radii run the
same code; a tree whose structure differs runs the general algorithms (:func:`structure_of` says which).

The expressions are the kernel's own recursive Newton-Euler algorithm (:func:`sim.kernel.dynamics.rnea_n`)
carried out symbolically with cos/sin of each angle as symbols: the mass matrix is its response to unit
accelerations (no velocity, no gravity), the bias ``C v + G`` its response at zero acceleration. The
products with the structural zeros vanish, common subexpressions are shared (``sympy.cse``), and the
result is printed as straight-line numba code.

Each structure comes in two variants: the full one, and a *sparse* one that also takes as exact zeros the
entries that are zero in the nominal robot among the off-diagonal inertias, the first moments and the
in-arm joint offsets (a third of the operations). The sparse one runs when the tree has those zeros (masses,
lengths, centres of mass along the links, rod radii, mount, armatures and gravity may take any value); the
full one otherwise.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import sympy as sp

from sim.kernel.dynamics import B_AXIS, B_INERTIA, B_MASS, B_MOMENT, B_ROT, B_TRANS, BODY, H_GRAVITY, HEADER

TARGET = Path(__file__).with_name("closed_form_generated.py")


def _structures() -> list[tuple[str, np.ndarray]]:
    """(name, packed tree) of the nominal robot for each generated structure."""
    from robot.model import load_arm, load_mobile_manipulator
    from sim.kernel.tree import compile_tree

    return [("arm", compile_tree(load_arm()).packed), ("mm", compile_tree(load_mobile_manipulator()).packed)]


class _Tree:
    """Symbols and structural constants of one packed tree."""

    def __init__(self, packed: np.ndarray) -> None:
        self.nb, self.nv, self.has_base = int(packed[0]), int(packed[1]), int(packed[2])
        self.loads: list[tuple[sp.Symbol, int]] = []  # (symbol, index into the packed tree)
        self.rot, self.axis = [], []
        for i in range(self.nb):
            b = HEADER + BODY * i
            rot = np.round(packed[b + B_ROT : b + B_ROT + 9], 12)
            axis = np.round(packed[b + B_AXIS : b + B_AXIS + 3], 12)
            self.rot.append(sp.Matrix(3, 3, [sp.nsimplify(x) for x in rot]))
            self.axis.append(sp.Matrix([sp.nsimplify(x) for x in axis]))
        self.structure = [(HEADER + BODY * i + B_ROT + k, float(self.rot[i][k])) for i in range(self.nb) for k in range(9)]
        self.structure += [(HEADER + BODY * i + B_AXIS + k, float(self.axis[i][k])) for i in range(self.nb) for k in range(3)]
        self.trans = [self._vec(f"p{i}", HEADER + BODY * i + B_TRANS) for i in range(self.nb)]
        bodies = range(self.nb + 1) if self.has_base else range(self.nb)
        self.mass = {i: self._sym(f"m{i}", HEADER + BODY * i + B_MASS) for i in bodies}
        self.moment = {i: self._vec(f"h{i}", HEADER + BODY * i + B_MOMENT) for i in bodies}
        self.inertia = {i: sp.Matrix(3, 3, [self._sym(f"I{i}_{k}", HEADER + BODY * i + B_INERTIA + k) for k in range(9)])
                        for i in bodies}
        o_arm = HEADER + BODY * (self.nb + 1)
        self.off = 2 if self.has_base else 0
        self.armature = [self._sym(f"arm{i}", o_arm + self.off + i) for i in range(self.nb)]
        self.g = self._sym("g", H_GRAVITY)
        self.c = sp.symbols(f"c0:{self.nb}")
        self.s = sp.symbols(f"s0:{self.nb}")

    def _sym(self, name: str, index: int) -> sp.Symbol:
        s = sp.Symbol(name)
        self.loads.append((s, index))
        return s

    def _vec(self, name: str, index: int) -> sp.Matrix:
        return sp.Matrix([self._sym(f"{name}{a}", index + k) for k, a in enumerate("xyz")])

    def joint_rotation(self, i: int) -> sp.Matrix:
        """Child-in-parent rotation of body i (the kernel's kinematics: A Rot(u, q))."""
        ux, uy, uz = self.axis[i]
        c, s = self.c[i], self.s[i]
        t = 1 - c
        J = sp.Matrix([[c + ux * ux * t, ux * uy * t - uz * s, ux * uz * t + uy * s],
                       [uy * ux * t + uz * s, c + uy * uy * t, uy * uz * t - ux * s],
                       [uz * ux * t - uy * s, uz * uy * t + ux * s, c + uz * uz * t]])
        return (self.rot[i] * J).applyfunc(sp.expand)

    def inertia_force(self, i: int, a: sp.Matrix, v: sp.Matrix) -> sp.Matrix:
        """I a + v x* (I v) of body i, spatial vectors [linear; angular]."""
        m, h, Ib = self.mass[i], self.moment[i], self.inertia[i]

        def times(x: sp.Matrix) -> tuple[sp.Matrix, sp.Matrix]:
            lin, ang = x[:3, 0], x[3:, 0]
            return m * lin - h.cross(ang), Ib * ang + h.cross(lin)

        l, k = times(v)
        fa, na = times(a)
        vl, w = v[:3, 0], v[3:, 0]
        return sp.Matrix.vstack(fa + w.cross(l), na + w.cross(k) + vl.cross(l))

    def rnea(self, qd: list, qdd: list, gravity: sp.Expr) -> list[sp.Expr]:
        """Generalized forces M qdd + C qd + gravity * G (armature included, no friction)."""
        nb, off = self.nb, self.off
        R = [self.joint_rotation(i) for i in range(nb)]
        zero = sp.zeros(6, 1)
        vb, ab = zero.copy(), zero.copy()
        ab[2] = gravity
        if self.has_base:
            vb[0], vb[5], ab[0], ab[5] = qd[0], qd[1], qdd[0], qdd[1]
        vel, acc, frc = [], [], []
        for i in range(nb):
            vp, ap = (vel[i - 1], acc[i - 1]) if i > 0 else (vb, ab)
            u = self.axis[i]

            def to_child(x: sp.Matrix, i: int = i) -> sp.Matrix:
                w = x[3:, 0]
                return sp.Matrix.vstack(R[i].T * (x[:3, 0] + w.cross(self.trans[i])), R[i].T * w)

            sv = u * qd[off + i]
            vi = to_child(vp) + sp.Matrix.vstack(sp.zeros(3, 1), sv)
            ai = to_child(ap) + sp.Matrix.vstack(vi[:3, 0].cross(sv), u * qdd[off + i] + vi[3:, 0].cross(sv))
            vel.append(vi)
            acc.append(ai)
            frc.append(self.inertia_force(i, ai, vi))
        fb = self.inertia_force(nb, ab, vb) if self.has_base else zero.copy()
        tau = [sp.S.Zero] * self.nv
        for i in range(nb - 1, -1, -1):
            f = frc[i]
            tau[off + i] = (self.axis[i].T * f[3:, 0])[0] + self.armature[i] * qdd[off + i]
            fp = R[i] * f[:3, 0]
            np_ = R[i] * f[3:, 0] + self.trans[i].cross(fp)
            parent = sp.Matrix.vstack(fp, np_)
            if i > 0:
                frc[i - 1] = frc[i - 1] + parent
            else:
                fb = fb + parent
        if self.has_base:
            tau[0], tau[1] = fb[0], fb[5]
        return tau


def _emit_function(name: str, doc: str, args: str, tree: _Tree, inputs: list[str], outputs: list[tuple[str, sp.Expr]]) -> str:
    """Straight-line numba source computing ``outputs`` (target, expression) from the tree and the inputs."""
    used = set().union(*(e.free_symbols for _, e in outputs))
    replacements, reduced = sp.cse([e for _, e in outputs], symbols=sp.numbered_symbols("t"), optimizations=None)
    lines = ["", "", "@njit(**INLINE)", f"def {name}({args}) -> None:", f'    """{doc}"""']
    for s, index in tree.loads:
        if s in used:
            lines.append(f"    {s} = tree[{index}]")
    lines += [f"    {line}" for line in inputs if sp.Symbol(line.split(" = ")[0]) in used]
    for s, e in replacements:
        lines.append(f"    {s} = {sp.pycode(e)}")
    for (target, _), e in zip(outputs, reduced, strict=True):
        lines.append(f"    {target} = {sp.pycode(e)}")
    return "\n".join(lines)


def _angles(tree: _Tree) -> list[str]:
    out = []
    for i in range(tree.nb):
        out.append(f"c{i} = np.cos(ws[o_q + {i}])")
        out.append(f"s{i} = np.sin(ws[o_q + {i}])")
    return out


def _sparse_zeros(tree: _Tree, packed: np.ndarray) -> dict[sp.Symbol, int]:
    """The symbols taken as exact zeros by the sparse variant: those entries that are 0 in the nominal tree
    among the off-diagonal inertias, the first moments and the placements of the links after the first."""
    out = {}
    for s, index in tree.loads:
        name = str(s)
        off_diagonal = name.startswith("I") and name[-1] not in "048"
        link_offset = name.startswith("p") and name[1] != "0"
        if packed[index] == 0.0 and (off_diagonal or link_offset or name.startswith("h")):
            out[s] = index
    return out


def _generate_structure(name: str, packed: np.ndarray, sparse: bool) -> str:
    tree = _Tree(packed)
    nv = tree.nv
    zeros_at = _sparse_zeros(tree, packed) if sparse else {}
    fixed = {s: sp.S.Zero for s in zeros_at}
    base_name = name
    if sparse:
        name += "_sparse"
        tree.structure += [(index, 0.0) for index in zeros_at.values()]
    qd = sp.symbols(f"v0:{nv}")
    qdd = sp.symbols(f"a0:{nv}")
    zeros = [sp.S.Zero] * nv
    inputs_v = [f"v{i} = ws[o_v + {i}]" for i in range(nv)]
    inputs_a = [f"a{i} = ws[o_a + {i}]" for i in range(nv)]
    bias = tree.rnea(list(qd), zeros, tree.g)
    mass_cols = []
    for j in range(nv):
        unit = [sp.S.One if k == j else sp.S.Zero for k in range(nv)]
        mass_cols.append(tree.rnea(zeros, unit, sp.S.Zero))
    mass = [(f"ws[o_M + {i * nv + j}]", mass_cols[j][i]) for i in range(nv) for j in range(i, nv)]
    outputs = [(t, e.xreplace(fixed)) for t, e in [(f"ws[o_h + {i}]", e) for i, e in enumerate(bias)] + mass]
    body = _emit_function(
        f"{name}_bias_and_mass", f"Bias ``C v + G`` (row at o_h) and mass matrix (block at o_M) of the ``{name}`` "
        "structure at the angles at o_q and velocities at o_v.",
        "tree: np.ndarray, ws: np.ndarray, o_q: int, o_v: int, o_h: int, o_M: int", tree,
        _angles(tree) + inputs_v, outputs)
    copies = [  # the lower triangle copies the upper one
        f"    ws[o_M + {j * nv + i}] = ws[o_M + {i * nv + j}]" for i in range(nv) for j in range(i + 1, nv)]
    body += "\n" + "\n".join(copies)
    tau = tree.rnea(list(qd), list(qdd), tree.g)
    body += _emit_function(
        f"{name}_inverse_dynamics", f"``M a + C v + G`` (row at o_t) of the ``{name}`` structure at the angles at o_q, "
        "velocities at o_v and accelerations at o_a.",
        "tree: np.ndarray, ws: np.ndarray, o_q: int, o_v: int, o_a: int, o_t: int", tree,
        _angles(tree) + inputs_v + inputs_a, [(f"ws[o_t + {i}]", e.xreplace(fixed)) for i, e in enumerate(tau)])
    checks = [f"tree[{k}] == {v!r}" for k, v in tree.structure]
    what = "sizes, one chain, joint rotations and axes" + (", and the zeros of the sparse variant" if sparse else "")
    match = ["", "", "@njit(**INLINE)", f"def is_{name}(tree: np.ndarray) -> bool:",
             f'    """True when ``tree`` has the ``{base_name}`` structure ({what})."""',
             f"    if tree[0] != {float(tree.nb)!r} or tree[1] != {float(tree.nv)!r} or tree[2] != {float(tree.has_base)!r}:",
             "        return False"]
    for i in range(tree.nb):
        parent = i - 1 if i > 0 else tree.nb
        match.append(f"    if tree[{HEADER + BODY * i}] != {float(parent)!r}:")
        match.append("        return False")
    match.append("    return " + " and ".join(checks))
    return "\n".join(match) + body


def generate() -> str:
    """The text of :mod:`sim.kernel.closed_form_generated`."""
    parts = ['"""Closed-form dynamics of this robot\'s trees (generated by ``python -m sim.kernel.closed_form_gen``;',
             'do not edit: a test regenerates it and compares).',
             "",
             "Straight-line code for the structures of :mod:`sim.kernel.closed_form_gen`; every mass, moment, inertia,",
             "joint placement, armature and gravity is read from the packed tree at run time.",
             '"""',
             "",
             "from __future__ import annotations",
             "",
             "import numpy as np",
             "from numba import njit",
             "",
             "from sim.kernel.dynamics import INLINE"]
    for name, packed in _structures():
        for sparse in (False, True):
            parts.append(_generate_structure(name, packed, sparse))
    return "\n".join(parts) + "\n"


def main() -> int:
    """Rewrite the generated module (or, with ``--check``, exit 1 when it is out of date)."""
    text = generate()
    if "--check" in sys.argv[1:]:
        return 0 if TARGET.read_text() == text else 1
    TARGET.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

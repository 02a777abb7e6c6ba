"""Evaluate the compiled kernel's dynamics from Python (for tests and checks).

Slow (one call per evaluation); the simulations never go through here.
"""

from __future__ import annotations

import numpy as np

from robot.model import DynamicsModel
from sim.kernel.dynamics import forward_dynamics, inverse_dynamics, mass_matrix, workspace
from sim.kernel.tree import compile_tree


def kernel_dynamics(model: DynamicsModel, q: np.ndarray, v: np.ndarray, a: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
    """Kernel results at one state, in the model's layout.

    Returns ``rnea`` (M a + C v + G, no friction), ``mass_matrix`` and
    ``vdot`` (forward dynamics for actuator torques ``u``).
    """
    tree = compile_tree(model)
    ws = workspace(tree.nb, tree.nv)
    q = np.asarray(q, dtype=float)
    q_arm = q[-tree.nb :].copy() if tree.nb else np.zeros(1)
    fext = np.zeros((tree.nb + 1, 6))
    tau = np.zeros(tree.nv)
    inverse_dynamics(tree.packed, ws, q_arm, np.asarray(v, dtype=float), np.asarray(a, dtype=float), 1.0, fext, tau)
    M = np.zeros((tree.nv, tree.nv))
    mass_matrix(tree.packed, ws, q_arm, M)
    vdot = np.zeros(tree.nv)
    forward_dynamics(tree.packed, ws, q_arm, np.asarray(v, dtype=float), tree.input_matrix @ np.asarray(u, dtype=float), fext, vdot)
    return {"rnea": tau, "mass_matrix": M, "vdot": vdot}

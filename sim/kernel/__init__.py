"""Compiled (numba) simulation kernel.

The kernel mirrors a :class:`robot.model.DynamicsModel` — its kinematic tree,
inertias, armature and friction are read from the pinocchio model, never
typed in again — and runs whole closed-loop simulations without returning to
Python. Tests check it against pinocchio to round-off.
"""

from sim.kernel.tree import CompiledTree, compile_tree

__all__ = ["CompiledTree", "compile_tree"]

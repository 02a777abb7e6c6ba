"""The kernel's code compiled for the lab's tree sizes (``SHAPES``) computes what the general code does, bit for bit.

(The plant rate takes the closed form of :mod:`sim.kernel.closed_form_generated` first where one applies, equal to round-off:
``tests/sim/test_closed_form.py``; here the sized bodies are called as :func:`plant_rate` calls them otherwise.)"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from sim.build import model_and_tree
from sim.kernel.dynamics import G_U, SHAPES, shape_of, workspace, ws_layout
from sim.kernel.plant import plant_rate_n


@njit(cache=False)
def _general_rate(tree: np.ndarray, ws: np.ndarray, nb: int, nv: int, has_base: int) -> bool:
    """The plant rate through the general code: sizes known only at run time, parents read from the tree."""
    return plant_rate_n(tree, ws, nb, nv, has_base, False)


@njit(cache=False)
def _rate(tree: np.ndarray, ws: np.ndarray) -> bool:
    """The plant rate through the code compiled for the tree's sizes (literal sizes, known chain)."""
    shape = shape_of(tree)
    if shape == 2:
        return plant_rate_n(tree, ws, 3, 5, 1, True)
    if shape == 1:
        return plant_rate_n(tree, ws, 3, 3, 0, True)
    return plant_rate_n(tree, ws, 0, 2, 1, True)


@njit(cache=False)
def _shape(tree: np.ndarray) -> int:
    return shape_of(tree)


@pytest.mark.parametrize("name", ["arm", "mobile_manipulator", "base"])
def test_sized_plant_rate_equals_the_general_code(name: str) -> None:
    _, tree = model_and_tree(name)
    assert _shape(tree.packed) == 1 + SHAPES.index((tree.nb, tree.nv, tree.has_base))
    lay = ws_layout.py_func(tree.nb, tree.nv)
    o_gen, o_y, o_dy = lay[7], lay[9], lay[10]
    rng = np.random.default_rng(7)
    for _ in range(20):
        ws_sized, ws_general = workspace(tree.nb, tree.nv), workspace(tree.nb, tree.nv)
        ny = 2 * tree.nv + (2 if tree.has_base else 0)
        y = rng.uniform(-2.0, 2.0, ny)
        u = rng.uniform(-5.0, 5.0, tree.nv)
        for ws in (ws_sized, ws_general):
            ws[o_y : o_y + ny] = y
            ws[o_gen + G_U * tree.nv : o_gen + (G_U + 1) * tree.nv] = u
        assert _rate(tree.packed, ws_sized)
        assert _general_rate(tree.packed, ws_general, tree.nb, tree.nv, tree.has_base)
        assert np.array_equal(ws_sized[o_dy : o_dy + ny], ws_general[o_dy : o_dy + ny])
        assert np.all(np.isfinite(ws_sized[o_dy : o_dy + ny]))


def test_a_tree_that_is_not_one_chain_runs_the_general_code() -> None:
    _, tree = model_and_tree("arm")
    packed = tree.packed.copy()
    packed[4 + 32 * 2] = 0.0  # elbow body hung on the waist body instead of the shoulder (B_PARENT of body 2)
    assert _shape(packed) == 0

"""The closed-form dynamics (:mod:`sim.kernel.closed_form_generated`) against pinocchio and the general kernel.

* the plant rate (forward dynamics, friction included) and the CTP's inverse dynamics equal pinocchio's
  ABA / RNEA to 1e-10 relative at random states, for the shipped robot and for random other robots;
* with arbitrary tree numbers (full inertia tensors, off-axis centres of mass, other joint placements)
  the closed form equals the general kernel's algorithms to round-off;
* whole runs with the closed form equal the same runs on the general code within 1e-9;
* the committed generated module is what the generator prints.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from experiments.benchmark import arm_pd_scenario, wholebody_ctp_scenario
from robot.model import load_arm, load_mobile_manipulator
from sim.kernel.dynamics import B_INERTIA, B_MASS, B_MOMENT, B_ROT, B_TRANS, BODY, HEADER, workspace
from sim.kernel.plant import closed_form_inverse_dynamics, closed_form_rate
from sim.kernel.tree import compile_tree
from sim.simulation import Simulation

TOL = 1e-10
LOADERS = {"arm": load_arm, "mobile_manipulator": load_mobile_manipulator}
ROOT = Path(__file__).resolve().parents[2]


def _other_robot(rng: np.random.Generator) -> dict[str, Any]:
    return {
        "arm.m1": rng.uniform(1.0, 4.0), "arm.m2": rng.uniform(0.3, 2.0), "arm.m3": rng.uniform(0.2, 2.0),
        "arm.a2": rng.uniform(0.1, 0.3), "arm.armature": list(rng.uniform(1e-5, 3e-3, 3)),
        "arm.friction": list(rng.uniform(0.0, 1.0, 3)), "arm.mount": list(rng.uniform(-0.1, 0.3, 3)),
        "base.mass": rng.uniform(8.0, 25.0), "base.yaw_inertia": rng.uniform(0.3, 1.5),
        "base.linear_friction": rng.uniform(1.0, 15.0), "gravity": rng.uniform(9.0, 10.0),
    }


def _close(got: np.ndarray, want: np.ndarray, tol: float, what: str) -> None:
    scale = max(1.0, float(np.max(np.abs(want))))
    err = float(np.max(np.abs(got - want)))
    assert err <= tol * scale, f"{what}: closed form differs by {err:.3e} (scale {scale:.3g})"


def _rate(packed: np.ndarray, nb: int, nv: int, has_base: bool, q: np.ndarray, v: np.ndarray,
          u_gen: np.ndarray) -> tuple[int, np.ndarray]:
    y = np.concatenate((q, v, [0.2, -0.1] if has_base else []))
    dy = np.zeros_like(y)
    used = closed_form_rate(packed, workspace(nb, nv), y, u_gen, dy)
    return int(used), dy


@pytest.mark.parametrize("name", list(LOADERS))
@pytest.mark.parametrize("robot", range(4))
def test_closed_form_matches_pinocchio(name: str, robot: int) -> None:
    rng = np.random.default_rng([robot, len(name)])
    model = LOADERS[name](overrides=None if robot == 0 else _other_robot(rng))
    tree = compile_tree(model)
    nb, nv = tree.nb, tree.nv
    for _ in range(20):
        q_arm = rng.uniform(-np.pi, np.pi, nb)
        q_model = np.concatenate((rng.uniform([-5, -5, -np.pi], [5, 5, np.pi]), q_arm)) if model.has_base else q_arm
        q_kernel = np.concatenate(([0.0, q_model[2]], q_arm)) if model.has_base else q_arm
        v = rng.uniform(-3.0, 3.0, nv)
        a = rng.uniform(-10.0, 10.0, nv)
        u = rng.uniform(-5.0, 5.0, len(model.actuator_names))
        for packed, kinds in ((tree.packed, (3, 4)), (_full(tree.packed), (1, 2))):  # sparse and full variants
            used, dy = _rate(packed, nb, nv, model.has_base, q_kernel, v, tree.input_matrix @ u)
            assert used in kinds, f"closed form {used} ran on this robot's tree, not one of {kinds}"
            _close(dy[nv : 2 * nv], model.forward_dynamics(q_model, v, u), TOL, f"{name} forward dynamics ({used})")
            _close(dy[:nv], v, 0.0, "position rate")
            tau = np.zeros(nv)
            assert closed_form_inverse_dynamics(packed, workspace(nb, nv), q_arm, v, a, tau)
            _close(tau, model.inverse_dynamics(q_model, v, a) - model.friction(v), TOL,
                   f"{name} inverse dynamics ({used})")


def _full(packed: np.ndarray) -> np.ndarray:
    """The same tree with one zero off-diagonal inertia marked off by 1e-300: the full closed form runs."""
    out = packed.copy()
    assert out[HEADER + B_INERTIA + 1] == 0.0
    out[HEADER + B_INERTIA + 1] = 1e-300
    return out


def _general(packed: np.ndarray) -> np.ndarray:
    """The same tree with its structure marked off by 1e-300 in one rotation entry (no effect on any
    product at these magnitudes): it takes the general algorithms."""
    out = packed.copy()
    out[HEADER + B_ROT + 1] = 1e-300
    return out


@pytest.mark.parametrize("name", list(LOADERS))
def test_closed_form_matches_general_kernel_for_any_inertias(name: str) -> None:
    rng = np.random.default_rng(11 + len(name))
    tree = compile_tree(LOADERS[name]())
    nb, nv = tree.nb, tree.nv
    for k in range(20):
        packed = tree.packed.copy()
        sparse = k % 2 == 1  # keep the nominal zeros (the sparse variant) or fill every entry (the full one)
        for i in range(nb + (1 if tree.has_base else 0)):
            b = HEADER + BODY * i
            m = rng.uniform(0.2, 5.0)
            c = rng.uniform(-0.2, 0.2, 3)
            A = rng.normal(size=(3, 3))
            I_com = 0.01 * (A @ A.T + 0.1 * np.eye(3))
            if sparse:
                c = np.where(tree.packed[b + B_MOMENT : b + B_MOMENT + 3] != 0.0, c, 0.0)
                I_com = np.diag(np.diag(I_com))
            I_o = I_com + m * (c @ c * np.eye(3) - np.outer(c, c))
            packed[b + B_MASS] = m
            packed[b + B_MOMENT : b + B_MOMENT + 3] = m * c
            packed[b + B_INERTIA : b + B_INERTIA + 9] = I_o.ravel()
            if i < nb:
                p = rng.uniform(-0.3, 0.3, 3)
                if sparse and i > 0:
                    p = np.where(tree.packed[b + B_TRANS : b + B_TRANS + 3] != 0.0, p, 0.0)
                packed[b + B_TRANS : b + B_TRANS + 3] = p
        q = np.concatenate(([0.0, rng.uniform(-np.pi, np.pi)], rng.uniform(-np.pi, np.pi, nb)))[-nv:]
        v = rng.uniform(-3.0, 3.0, nv)
        a = rng.uniform(-10.0, 10.0, nv)
        u = rng.uniform(-5.0, 5.0, nv)
        used, dy = _rate(packed, nb, nv, tree.has_base, q, v, u)
        used_general, dy_general = _rate(_general(packed), nb, nv, tree.has_base, q, v, u)
        assert used_general == 0
        assert used in ((3, 4) if sparse else (1, 2)), f"closed form {used} ran"
        _close(dy, dy_general, 1e-12, f"{name} rate")
        tau = np.zeros(nv)
        assert closed_form_inverse_dynamics(packed, workspace(nb, nv), q[-nb:], v, a, tau)
        assert not closed_form_inverse_dynamics(_general(packed), workspace(nb, nv), q[-nb:], v, a, np.zeros(nv))


@pytest.mark.parametrize("scenario", [arm_pd_scenario(duration=4.0), wholebody_ctp_scenario(duration=4.0)],
                         ids=["arm_pd", "wholebody_ctp"])
def test_runs_equal_the_general_kernel(scenario) -> None:
    fast = Simulation(scenario)
    slow = Simulation(scenario)
    slow._plant = _general(slow._plant)
    ctrl = list(slow._ctrl_tuple)
    for k in (7, 10):  # the controller's model trees
        if ctrl[k].shape[0] > HEADER + B_ROT + 1:
            ctrl[k] = _general(ctrl[k])
    slow._ctrl_tuple = tuple(ctrl)
    a, b = fast.run(), slow.run()
    assert a.status == b.status == "finished"
    diff = float(np.max(np.abs(a.position - b.position)))
    assert diff <= 1e-9, f"closed form and general kernel differ by {diff:.3e} rad"
    assert float(np.max(np.abs(a.actuator - b.actuator))) <= 1e-6


def test_generated_module_is_current() -> None:
    pytest.importorskip("sympy")
    done = subprocess.run([sys.executable, "-m", "sim.kernel.closed_form_gen", "--check"], cwd=ROOT, timeout=600)
    assert done.returncode == 0, "sim/kernel/closed_form_generated.py differs from the generator's output: regenerate it"

"""Lab 4 run end to end on a live session, its targets against closed forms (not the code's output):

* step 1, whole-body CTP with a perfect model: each arm axis obeys e'' + Kd e' + Kp e = 0 (eq. 2.5), so a
  critically damped step of A from t0 has ITAE = A (3/w² + 2 t0/w);
* step 2, the controller's model 20 % heavy (masses, inertias, friction): at rest M̂ Kp e = G − Ĝ with
  M̂ = 1.2 M, Ĝ = 1.2 G, so e = −(0.2/1.2) Kp⁻¹ M(q)⁻¹ G(q) at q = r − e (solved here by fixed point with
  the pinocchio model), and the ITAE is that error's ∫ t dt plus step 1's transient.

Each step's check passes on the right run and fails on wrong ones (a perfect model in step 2, 10 % or
30 % off, 20 % too light, the step-1 run with the default elbow damping)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.lab.labs import apply_setup, evaluate, shipped_labs
from app.lab.session import LiveSession
from app.lab.session_manager import SessionManager
from robot.model import load_mobile_manipulator

LAB = shipped_labs()["model-error-and-wholebody"]


@pytest.fixture
def session() -> LiveSession:
    return SessionManager(None).create(owner="lab4")


def _run(session: LiveSession, scale: float = 1.0, **gains: dict[str, float]) -> dict[str, Any]:
    """Step 1's setup, the model scale and gains given, reset, run to the end; the session's result."""
    apply_setup(session, LAB.steps[0].setup)
    scenario = session.scenario.model_copy(deep=True)
    scenario.controller.model_scale = scale
    for axis, g in gains.items():
        scenario.controller.gains[axis] = scenario.controller.gains[axis].model_copy(update=g)
    session.load(scenario)
    session.advance_now(scenario.timing.duration)
    return session.results[-1]


def test_step_1_perfect_model_meets_the_closed_form(session: LiveSession) -> None:
    result = _run(session)
    sc = session.scenario
    ref = sc.reference["shoulder"]
    g = sc.controller.gains["shoulder"]
    w = np.sqrt(g.kp)
    assert g.kd == pytest.approx(2 * w)  # the step's premise: critically damped
    closed = abs(ref.target) * (3 / w**2 + 2 * ref.t0 / w)
    assert closed == pytest.approx(0.115)
    for axis in ("waist", "shoulder", "elbow"):
        assert result["metrics"][axis]["itae"] == pytest.approx(closed, rel=0.01), axis
    assert evaluate(LAB.steps[0].check, result)[0]
    assert not evaluate(LAB.steps[1].check, result)[0]  # a perfect model is a wrong result for step 2


def _steady_error(session: LiveSession, scale: float) -> np.ndarray:
    """e = -(1 - 1/scale) Kp^-1 M(q)^-1 G(q) at q = r - e, per axis [s, phi, th1, th2, th3]."""
    mm = load_mobile_manipulator()
    sc = session.scenario
    axes = list(session.axes)
    r = np.array([sc.reference[a].target for a in axes])
    kp = np.array([sc.controller.gains[a].kp for a in axes])
    e = np.zeros(len(axes))
    for _ in range(50):
        p = r - e
        q = np.array([0.0, 0.0, p[1], p[2], p[3], p[4]])
        e = -(1.0 - 1.0 / scale) * np.linalg.solve(mm.mass_matrix(q), mm.gravity(q)) / kp
    return e


def test_step_2_model_20_percent_heavy_against_the_steady_state_balance(session: LiveSession) -> None:
    result = _run(session, scale=1.2)
    e = _steady_error(session, 1.2)
    snap = session.snapshot()
    final = np.array(snap["reference"]) - np.array(snap["position"])
    i = list(session.axes).index("shoulder")
    assert e[i] == pytest.approx(-0.0605, abs=0.001)  # the lab text's "about 0.06 rad high"
    assert final[2:] == pytest.approx(e[2:], rel=0.01, abs=2e-5)
    t_end, t0 = session.scenario.timing.duration, session.scenario.reference["shoulder"].t0
    predicted = abs(e[i]) * (t_end**2 - t0**2) / 2 + 0.115  # the held error, plus step 1's transient
    itae = result["metrics"]["shoulder"]["itae"]
    assert itae == pytest.approx(predicted, rel=0.02)
    passed, why = evaluate(LAB.steps[1].check, result)
    assert passed, why


@pytest.mark.parametrize("scale", [1.1, 1.3, 0.8])
def test_step_2_fails_on_another_model_error(session: LiveSession, scale: float) -> None:
    result = _run(session, scale=scale)
    passed, why = evaluate(LAB.steps[1].check, result)
    assert not passed and "shoulder itae" in why


def test_step_2_with_the_default_elbow_damping_never_settles(session: LiveSession) -> None:
    """Over-estimated friction is positive velocity feedback: 0.2 F M^-1 beyond 1.2 Kd (elbow Kd = 2)."""
    mm = load_mobile_manipulator()
    friction = 0.2 * np.diag(mm.friction(np.ones(5)))  # viscous F (per unit velocity), 20 % of it uncancelled
    rate = np.max(np.linalg.eigvals(np.linalg.solve(mm.mass_matrix(np.zeros(6)), friction)).real)
    assert rate > 1.2 * 2.0
    result = _run(session, scale=1.2, elbow={"kd": 2.0})
    assert not evaluate(LAB.steps[1].check, result)[0]
    assert result["metrics"]["elbow"]["itae"] > 100 * 0.115

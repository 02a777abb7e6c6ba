"""Lab 5 run on a live session with laws a student writes, its targets against closed forms:

* step 1, PD written as a law settles where Kp e = G(q) (pinocchio's gravity at the settled pose), so it
  misses the ITAE target; with + G(q) the offset is gone and it meets it;
* step 2, CTP by hand makes every arm axis obey e'' + Kd e' + Kp e = 0: ITAE = A (3/w² + 2 t0/w); PD, a law
  without the bias h (only G), and one without any model bias miss it."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.lab.labs import apply_setup, evaluate, shipped_labs
from app.lab.session import LiveSession
from app.lab.session_manager import SessionManager
from robot.model import load_mobile_manipulator

LAB = shipped_labs()["write-the-control-law"]
CTP = "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + friction*qd"


@pytest.fixture
def session() -> LiveSession:
    return SessionManager(None).create(owner="lab5")


def _run(session: LiveSession, step: int, law: str) -> dict[str, Any]:
    """The step's setup, then the student's law (as the console's Use does), run to the end."""
    apply_setup(session, LAB.steps[step].setup)
    session.set_controller("custom", law)
    session.advance_now(session.scenario.timing.duration)
    return session.results[-1]


def test_step_1_gravity_compensation_removes_pds_offset(session: LiveSession) -> None:
    check = LAB.steps[0].check
    pd = _run(session, 0, LAB.steps[0].setup.law)
    snap = session.snapshot()
    q = np.array(snap["position"])
    e = np.array(snap["reference"]) - q
    kp = np.array([session.scenario.controller.gains[a].kp if a in session.scenario.controller.gains else 0.0
                   for a in session.axes])
    gravity = load_mobile_manipulator().gravity(np.array([0.0, 0.0, *q[1:]]))
    i = list(session.axes).index("shoulder")
    assert kp[i] * e[i] == pytest.approx(gravity[i], rel=1e-3)  # PD's static balance
    assert not evaluate(check, pd)[0]
    session.reset()
    compensated = _run(session, 0, "tau = kp*e + kd*de + G(q)")
    assert evaluate(check, compensated)[0]


def test_step_2_ctp_by_hand_meets_the_closed_form(session: LiveSession) -> None:
    check = LAB.steps[1].check
    result = _run(session, 1, CTP)
    sc = session.scenario
    ref, g = sc.reference["shoulder"], sc.controller.gains["shoulder"]
    w = np.sqrt(g.kp)
    assert g.kd == pytest.approx(2 * w)
    closed = abs(ref.target) * (3 / w**2 + 2 * ref.t0 / w)
    for axis in ("waist", "shoulder", "elbow"):
        assert result["metrics"][axis]["itae"] == pytest.approx(closed, rel=0.01), axis
    assert evaluate(check, result)[0]


@pytest.mark.parametrize("law", ["tau = kp*e + kd*de",
                                 "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + G(q) + friction*qd",
                                 "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + friction*qd"])
def test_step_2_wrong_laws_fail(session: LiveSession, law: str) -> None:
    assert not evaluate(LAB.steps[1].check, _run(session, 1, law))[0]

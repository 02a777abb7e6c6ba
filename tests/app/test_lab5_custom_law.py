"""Lab 5 run on a live session with laws a student writes, its targets against closed forms:

* step 1, PD written as a law settles where Kp e = G(q) (pinocchio's gravity at the settled pose), so it
  misses the ITAE target; with + G(q) the offset is gone and it meets it;
* step 2, CTP by hand makes every arm axis obey e'' + Kd e' + Kp e = 0: ITAE = A (3/w² + 2 t0/w); PD, a law
  without the bias h (only G), and one without any model bias miss it; its torque is the built-in whole-body
  CTP's on the run's states (pinocchio's inverse dynamics here, independent of the kernel), and a law with
  1 % less friction meets the ITAE band but not the torque;
* step 3, a gravity-compensated CTP and CTP by hand beat PD on the coupled manoeuvre under the robot's
  limits (PD run here on the same manoeuvre, with both gain sets); the step's starting law, PD written as a
  law (it ties PD at the same gains) and a law that clips the generalized forces fail."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.lab.labs import apply_setup, evaluate, judge, shipped_labs
from app.lab.session import LiveSession
from app.lab.session_manager import SessionManager
from experiments.coupling_manoeuvres import manoeuvres
from experiments.coupling_study import pd_gains
from experiments.law_manoeuvre import LAB_MANOEUVRE, manoeuvre_scenario, total_itae
from robot.model import load_mobile_manipulator
from robot.model.axes import AXES
from robot.params import load_params
from sim.build import robot_torque_limits
from sim.scenario import Scenario
from sim.simulation import run_scenario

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


def test_step_2_the_law_commands_the_builtin_ctps_torque_on_the_runs_states(session: LiveSession) -> None:
    result = _run(session, 1, CTP)
    assert result["law_agreement"]["ctp_wholebody"] <= 1e-12
    assert result["law_agreement"]["pd"] > 1e-2 and result["law_agreement"]["ctp_decoupled"] > 1e-6
    # independent numbers: pinocchio's inverse dynamics at the last state is the torque the law applied
    sc = session.scenario
    snap = session.snapshot()
    q, v = np.array(snap["position"]), np.array(snap["velocity"])
    gains = sc.controller.gains
    kp = np.array([gains[a].kp for a in session.axes])
    kd = np.array([gains[a].kd for a in session.axes])
    pm, r = np.array(snap["measured"]), np.array(snap["reference"])
    assert np.allclose(pm, q)  # ideal sensor; the reference is held (rd = rdd = 0) at the end
    tau = load_mobile_manipulator().inverse_dynamics(np.array([0.0, 0.0, *q[1:]]), v, kp * (r - q) - kd * v)
    assert np.allclose(snap["generalized_force"], tau, rtol=1e-9, atol=1e-9)


def test_step_2_a_law_with_one_percent_less_friction_meets_the_itae_but_not_the_torque(session: LiveSession) -> None:
    check = LAB.steps[1].check
    result = _run(session, 1, "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + 0.99*friction*qd")
    itae = result["metrics"]["shoulder"]["itae"]
    assert check.at_least - check.tolerance <= itae <= check.at_most + check.tolerance  # the ITAE alone would pass
    passed, why = evaluate(check, result)
    assert not passed and "off ctp_wholebody" in why


def _pd_total(scenario: Any) -> float:
    trace = run_scenario(scenario)
    assert trace.status == "finished"
    assert np.any(trace.commanded != trace.actuator)  # PD is judged under the limits too, and reaches them
    return total_itae(trace.metrics()["axes"])


@pytest.fixture(scope="module")
def pd_bar() -> float:
    """PD on the manoeuvre, run here: with the study's gains (Kp = 400 M_ii, Kd = 40 M_ii at the start pose,
    recomputed) and with the law's gains; the better of the two."""
    man = manoeuvres()[LAB_MANOEUVRE]
    law = manoeuvre_scenario(LAB_MANOEUVRE, "custom", "tau = kp*e")
    pd = {**law.controller.model_dump(), "kind": "pd", "law": None}
    study = Scenario.model_validate({**law.model_dump(), "controller": {**pd, "gains": pd_gains(man)}})
    same = Scenario.model_validate({**law.model_dump(), "controller": pd})
    assert {a: g.kp for a, g in law.controller.gains.items()} == dict.fromkeys(AXES["mobile_manipulator"], 400.0)
    return min(_pd_total(study), _pd_total(same))


def _run_step_3(session: LiveSession, law: str) -> tuple[bool, str, dict[str, Any]]:
    apply_setup(session, LAB.steps[2].setup, (LAB.name, 3))
    session.set_controller("custom", law)
    session.reset()
    session.advance_now(session.scenario.timing.duration + 0.01)
    result = session.results[-1]
    return (*judge(LAB, 3, result), result)


@pytest.mark.parametrize("law", [
    "tau = M(q) @ (qdd_ref + kd*de + kp*e) + G(q)",  # gravity-compensated CTP
    CTP,  # whole-body CTP by hand: the base's coupling too
])
def test_step_3_a_sensible_law_beats_pd(session: LiveSession, pd_bar: float, law: str) -> None:
    passed, why, result = _run_step_3(session, law)
    assert result["status"] == "finished" and session.scenario.controller.robot_torque_limits
    assert passed, why
    alone = run_scenario(manoeuvre_scenario(LAB_MANOEUVRE, "custom", law))
    assert total_itae(alone.metrics()["axes"]) == pytest.approx(total_itae(result["metrics"]), rel=1e-9)
    limits = np.array(list(robot_torque_limits("mobile_manipulator", load_params(alone.scenario.params)).values()))
    assert np.all(np.abs(alone.actuator) <= limits)  # judged under the robot's limits
    assert np.max(np.abs(alone.commanded[:, :2])) > 0.9 * limits[0]  # and the wheels use what they have
    assert total_itae(result["metrics"]) < 0.99 * pd_bar
    assert f"{pd_bar:.4g}" in why


@pytest.mark.parametrize("law", [
    "tau = M(q) @ (kp*e + kd*de)",  # the step's start: no gravity, no reference feed-forward
    "tau = kp*e + kd*de",  # PD written as a law: ties PD at these gains
    "a = qdd_ref + kd*de + kp*e\ntau = clip(M(q) @ a + h(q, qd) + friction*qd, -B @ u_max, B @ u_max)",
])
def test_step_3_wrong_laws_fail(session: LiveSession, pd_bar: float, law: str) -> None:
    passed, why, result = _run_step_3(session, law)
    assert not passed, why
    assert total_itae(result["metrics"]) >= 0.99 * pd_bar


def test_step_3_needs_its_own_run_and_the_manoeuvre(session: LiveSession) -> None:
    assert not judge(LAB, 3, None)[0]
    _run(session, 1, CTP)  # step 2's run, CTP by hand: not on the manoeuvre
    assert not judge(LAB, 3, session.results[-1])[0]
    apply_setup(session, LAB.steps[2].setup, (LAB.name, 3))
    sc = session.scenario
    session.load(sc.model_copy(update={"params": {}}))  # the payload taken off
    session.set_controller("custom", CTP)
    session.advance_now(sc.timing.duration + 0.01)
    passed, why = judge(LAB, 3, session.results[-1])
    assert not passed and "payload" in why


def test_a_lab_with_the_new_checks_is_validated(session: LiveSession) -> None:
    from app.lab.labs import LabError, parse_lab
    from app.lab.protocol import SessionError

    def lab(step: dict[str, Any]) -> Any:
        return parse_lab({"name": "x", "title": "X", "steps": [{"title": "S", "text": "T", **step}]})

    with pytest.raises(LabError, match=r"setup\.manoeuvre"):
        lab({"check": {"kind": "beats", "than": "pd"}})
    with pytest.raises(LabError, match="matches"):
        lab({"check": {"kind": "law_matches"}})
    with pytest.raises(LabError, match="than"):
        lab({"setup": {"manoeuvre": LAB_MANOEUVRE}, "check": {"kind": "beats"}})
    bogus = lab({"setup": {"manoeuvre": "loop_the_loop"}, "check": {"kind": "beats", "than": "pd"}})
    with pytest.raises(SessionError, match="manoeuvre: no coupling manoeuvre 'loop_the_loop'"):
        apply_setup(session, bogus.steps[0].setup)

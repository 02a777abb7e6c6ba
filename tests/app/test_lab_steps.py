"""A guided lab's step passes only on its own run: one started after the step was loaded, with the step's
setup still in force, whose numbers meet the step's check.

Per step of the shipped labs: the right run passes, a wrong answer fails, a run of another step fails, no
run fails, and every part of the setup changed after loading fails. The bands are pinned by the numbers the
steps' texts give (closed forms, the thesis's, the runs the texts describe), so widening a band is seen. Last,
every step of every lab is worked through on a live session with its wrong runs first.
"""

from __future__ import annotations

from typing import Any

import pytest

from app.lab.labs import LabBook, apply_setup, judge, run_config, shipped_labs
from app.lab.session import LiveSession
from app.lab.session_manager import SessionManager
from experiments.law_manoeuvre import pd_baseline
from experiments.validation import VALIDATION_TESTS

LABS = shipped_labs()
STEPS = [(name, i) for name, lab in LABS.items() for i in range(1, len(lab.steps) + 1)]

# (lab, step, the shoulder's ITAE in rad*s^2, passes): the numbers each metric step's text gives.
BANDS = [
    ("tune-pd-by-itae", 2, 0.963, True),  # the valley's Kp 1000, Kd 30 ("about 1 rad*s^2")
    ("tune-pd-by-itae", 2, 9.606, False),  # the starting point, Kp 100, Kd 5 ("about 9.6")
    ("tune-pd-by-itae", 2, 2.0, False),  # twice the valley's
    ("pd-vs-ctp", 1, 0.18, True),  # "0.18 against 9.6"
    ("pd-vs-ctp", 1, 0.96, False),  # ten times better than PD, not fifty
    ("pd-vs-ctp", 1, 9.6, False),  # PD's
    ("pd-vs-ctp", 3, 6.975, True),  # the elbow critically damped (Kd 14) under the limits
    ("pd-vs-ctp", 3, 9.7, False),  # PD's under the same limits: CTP must beat it
    ("pd-vs-ctp", 3, 122.9, False),  # the elbow's Kd 2: it swings away
    ("model-error-and-wholebody", 1, 0.115, True),  # the closed form A (3/w^2 + 2/w)
    ("model-error-and-wholebody", 1, 0.115 * 1.1, False),  # 10 % off the closed form
    ("model-error-and-wholebody", 1, 0.115 * 0.9, False),
    ("model-error-and-wholebody", 1, 12.2, False),  # the 20 %-heavy model's
    ("model-error-and-wholebody", 2, 12.2, True),  # 20 % heavy
    ("model-error-and-wholebody", 2, 6.9, False),  # 10 % heavy
    ("model-error-and-wholebody", 2, 16.4, False),  # 30 % heavy
    ("model-error-and-wholebody", 2, 23.6, False),  # 20 % light
    ("model-error-and-wholebody", 2, 0.115, False),  # the exact model
    ("write-the-control-law", 1, 0.19, True),  # "below 0.2 rad*s^2" once + G(q) is added
    ("write-the-control-law", 1, 9.606, False),  # plain PD's steady offset (the law the step starts from)
    ("write-the-control-law", 1, 0.25, False),
    ("write-the-control-law", 2, 0.115, True),  # the closed form A (3/w^2 + 2 t0/w)
    ("write-the-control-law", 2, 0.115 * 1.1, False),  # 10 % off the closed form
    ("write-the-control-law", 2, 0.115 * 0.9, False),
]
GRAVITY_PD = "tau = kp*e + kd*de + G(q)"
CTP_BY_HAND = "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + friction*qd"


@pytest.fixture
def session() -> LiveSession:
    return SessionManager(None).create(owner="steps")


def _load(session: LiveSession, name: str, index: int) -> None:
    apply_setup(session, LABS[name].steps[index - 1].setup, (name, index))


def _result(session: LiveSession, mark: tuple[str, int] | None, good: bool = True, itae: float | None = None
            ) -> dict[str, Any]:
    """A finished run's result as the session records it, of the session's configuration now, marked as the
    step ``mark``; its numbers meet the step's check when ``good`` (a check passed, an ITAE within the band)."""
    sc = session.scenario
    lab_step = None if mark is None else {"lab": mark[0], "step": mark[1]}
    check = None if mark is None else LABS[mark[0]].steps[mark[1] - 1].check
    extra: dict[str, Any] = {}
    if check is not None and check.kind == "law_matches":  # the law's torque against the built-in's
        extra["law_agreement"] = {check.matches: 4e-16 if good else 1e-6}
    if itae is None and check is not None and check.kind == "beats":  # half PD's bar, or PD's bar itself
        bar = pd_baseline(LABS[mark[0]].steps[mark[1] - 1].setup.manoeuvre)["best"]
        itae = bar * (0.5 if good else 1.0)
    if itae is None:
        itae = next((v for n, i, v, ok in BANDS if mark == (n, i) and ok == good), 1.0)
    return {**extra, "name": session.test_name or sc.name, "status": "finished", "controller": sc.controller.kind,
            "gains": {a: g.model_dump() for a, g in sc.controller.gains.items()},
            "metrics": {check.axis if check is not None and check.axis else "shoulder": {"itae": itae}},
            "test": {"passed": good, "checks": []} if session.test_name else None,
            "lab_step": lab_step, "setup": run_config(sc, session.test_name)}


@pytest.mark.parametrize(("name", "index", "itae", "passes"), BANDS)
def test_the_bands_hold_the_numbers_the_steps_give(session: LiveSession, name: str, index: int, itae: float,
                                                   passes: bool) -> None:
    _load(session, name, index)
    passed, why = judge(LABS[name], index, _result(session, (name, index), itae=itae))
    assert passed is passes, why
    assert f"{itae:.4g}" in why  # the measured number is in the verdict


@pytest.mark.parametrize(("name", "index"), STEPS)
def test_a_step_passes_on_its_own_run_only(session: LiveSession, name: str, index: int) -> None:
    lab = LABS[name]
    step = lab.steps[index - 1]
    no_run = judge(lab, index, None)
    assert not no_run[0] and "no finished run" in no_run[1] and "Load this step" in no_run[1]
    _load(session, name, index)
    right = judge(lab, index, _result(session, (name, index)))
    assert right[0], right[1]
    wrong = judge(lab, index, {**_result(session, (name, index), good=False),
                               **({"status": "diverged"} if step.check.kind == "finished" else {})})
    assert not wrong[0], wrong[1]
    others = [s for s in STEPS if s != (name, index)]
    for other in (None, *others):
        got = judge(lab, index, _result(session, other))
        assert not got[0] and "not this step's" in got[1], (other, got[1])
    if step.setup.test:
        title = next(t.title for t in VALIDATION_TESTS if t.name == step.setup.test)
        assert title in judge(lab, index, _result(session, others[0]))[1]  # it names the check to run


def _changes(name: str, index: int) -> list[str]:
    setup = LABS[name].steps[index - 1].setup
    return [f for f in ("test", "controller", "gains", "reference", "sensor", "robot_torque_limits", "model_scale",
                        "manoeuvre") if getattr(setup, f) not in (None, {})]


def _change(session: LiveSession, setup: Any, field: str) -> None:
    """Change one part of the step's setup through the session's ordinary actions."""
    sc = session.scenario
    if field == "test":
        session.start_test(next(t.name for t in VALIDATION_TESTS if t.name != setup.test))
    elif field == "controller":
        session.set_controller("ctp_decoupled" if setup.controller == "pd" else "pd")
    elif field == "gains":
        axis, g = next(iter(setup.gains.items()))
        session.set_gains({axis: {"kp": g.kp + 1.0, "kd": g.kd}})
    elif field == "reference":
        axis, spec = next(iter(setup.reference.items()))
        session.set_reference(axis, spec.model_copy(update={"target": spec.target + 0.1}))
    elif field == "manoeuvre":
        pose = {**sc.initial.positions, "shoulder": sc.initial.positions.get("shoulder", 0.0) + 0.1}
        session.load(sc.model_copy(update={"initial": sc.initial.model_copy(update={"positions": pose})}))
    elif field == "sensor":
        session.set_sensor(setup.sensor.model_copy(update={"kind": "ideal" if setup.sensor.kind == "encoder"
                                                           else "encoder", "noise_counts": 3}))
    else:
        value = not setup.robot_torque_limits if field == "robot_torque_limits" else 1.1
        session.load(sc.model_copy(update={"controller": sc.controller.model_copy(update={field: value})}))


@pytest.mark.parametrize(("name", "index", "field"), [(n, i, f) for n, i in STEPS for f in _changes(n, i)])
def test_a_changed_setup_fails(session: LiveSession, name: str, index: int, field: str) -> None:
    setup = LABS[name].steps[index - 1].setup
    _load(session, name, index)
    _change(session, setup, field)
    passed, why = judge(LABS[name], index, _result(session, (name, index)))
    assert not passed, why
    assert ("setup changed" in why and "Load this step" in why) or (field == "test" and "this step runs" in why), why


# ----- every step worked through on a live session, wrong runs first --------------------------------------------
def _run(session: LiveSession) -> dict[str, Any]:
    """Reset if the last run ended, run to the end (a loaded check runs at once); the run's result."""
    if session.status in ("finished", "diverged"):
        session.reset() if session.test_name is None else session.start_test(session.test_name)
    session.advance_now(session.scenario.timing.duration - session.t + 0.01)
    assert session.status in ("finished", "diverged")
    return session.results[-1]


def _student_change(session: LiveSession, name: str, index: int) -> None:
    """What the step's "change" asks of the student (nothing for the others)."""
    if (name, index) == ("tune-pd-by-itae", 2):
        session.set_gains({"shoulder": {"kp": 1000.0, "kd": 30.0}})
    elif (name, index) == ("pd-vs-ctp", 3):
        session.set_gains({"elbow": {"kp": 50.0, "kd": 14.0}})
    elif (name, index) == ("model-error-and-wholebody", 2):
        sc = session.scenario
        session.load(sc.model_copy(update={"controller": sc.controller.model_copy(update={"model_scale": 1.2})}))
    elif (name, index) == ("write-the-control-law", 1):
        session.set_controller("custom", law=GRAVITY_PD)
    elif (name, index) in (("write-the-control-law", 2), ("write-the-control-law", 3)):
        session.set_controller("custom", law=CTP_BY_HAND)
    else:
        return
    session.reset()


def test_every_step_of_every_lab_needs_its_own_run() -> None:
    book = LabBook(None)
    session = SessionManager(None).create(owner="walk")
    session.set_gains({"elbow": {"kp": 50.0, "kd": 2.0}})
    for name, lab in LABS.items():
        for index, step in enumerate(lab.steps, 1):
            before = judge(lab, index, _run(session))  # the previous step's setup, or none: not this step's run
            assert not before[0] and "not this step's" in before[1], (name, index, before[1])
            _load(session, name, index)
            fields = _changes(name, index)
            field = fields[(index + len(name)) % len(fields)]
            _change(session, step.setup, field)
            changed = judge(lab, index, _run(session))
            assert not changed[0], (name, index, field, changed[1])
            _load(session, name, index)
            if step.change and not step.change.startswith("nothing") and step.check.kind in ("metric", "law_matches",
                                                                                              "beats"):
                unchanged = judge(lab, index, _run(session))  # the student's change not made yet: a wrong answer
                assert not unchanged[0] and ("needs" in unchanged[1] or "diverged" in unchanged[1]), (name, index, unchanged[1])
            _student_change(session, name, index)
            result = _run(session)
            passed, why = judge(lab, index, result)
            assert passed, (name, index, why, result["metrics"].get("shoulder"))
            book.record_step(session.id, name, index, result["run_id"], why)
            if step.check.kind == "check_passed":
                assert " (" in why and "✓" in why  # the check's measured numbers beside its verdict
    assert [(s["lab"], s["step"]) for s in book.finished_steps()] == STEPS


def test_a_run_started_before_the_step_was_loaded_is_not_its_run(session: LiveSession) -> None:
    from app.lab.labs import parse_lab

    lab = parse_lab({"name": "gains-only", "title": "Gains only", "steps": [
        {"title": "Stiffer", "text": "Run it.", "setup": {"gains": {"shoulder": {"kp": 200, "kd": 10}}},
         "check": {"kind": "finished", "controller": "pd"}}]})
    session.advance_now(5.0)  # a run under way
    apply_setup(session, lab.steps[0].setup, (lab.name, 1))  # gains only: the run goes on
    assert session.status == "paused" and session.t > 4.0
    passed, why = judge(lab, 1, _run(session))
    assert not passed and "not this step's" in why, why
    passed, why = judge(lab, 1, _run(session))  # Reset and run again: now it is
    assert passed, why

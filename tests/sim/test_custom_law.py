"""Custom control laws in the discrete loop: equal to the built-in laws they restate, physics of a law
of one's own, and a non-finite torque ending the run."""

from __future__ import annotations

import numpy as np
import pytest

from sim.build import model_and_tree
from sim.scenario import Scenario
from sim.simulation import Simulation, run_scenario

PD = "tau = kp*e + kd*de"
CTP = "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + friction*qd"
AXES = {"arm": ["waist", "shoulder", "elbow"],
        "mobile_manipulator": ["base_linear", "base_angular", "waist", "shoulder", "elbow"]}


def scenario(model: str, kind: str, law: str | None = None, **controller: object) -> Scenario:
    axes = AXES[model]
    c = {"kind": kind, "gains": {a: {"kp": 100.0, "kd": 20.0} for a in axes}, **controller}
    if law is not None:
        c["law"] = law
    return Scenario.model_validate({
        "model": model, "controller": c, "timing": {"duration": 0.6},
        "reference": {a: {"kind": "min_jerk", "target": 0.3, "t0": 0.05, "duration": 0.4} for a in axes},
        "sensor": {"kind": "encoder", "noise_counts": 2}})


@pytest.mark.parametrize("model", ["arm", "mobile_manipulator"])
def test_custom_pd_is_the_builtin_pd_bit_for_bit(model: str) -> None:
    a = run_scenario(scenario(model, "pd"))
    b = run_scenario(scenario(model, "custom", PD))
    assert a.status == b.status == "finished"
    assert np.array_equal(a.position, b.position)
    assert np.array_equal(a.actuator, b.actuator)


@pytest.mark.parametrize("model", ["arm", "mobile_manipulator"])
def test_ctp_by_hand_matches_the_builtin_ctp(model: str) -> None:
    """M(q) a + h(q, qd) + F qd from the mass matrix and bias equals the built-in CTP's one inverse-dynamics
    pass to round-off (the two sum the same terms in another order)."""
    a = run_scenario(scenario(model, "ctp_wholebody"))
    b = run_scenario(scenario(model, "custom", CTP))
    assert a.status == b.status == "finished"
    assert np.max(np.abs(a.position - b.position)) < 1e-12
    scale = np.max(np.abs(a.generalized_force))
    assert np.max(np.abs(a.generalized_force - b.generalized_force)) < 1e-12 * max(1.0, scale)
    assert np.max(np.abs(a.position[-1] - 0.3)) < 1e-2  # and it does track the reference


def test_ctp_by_hand_with_a_wrong_model_differs() -> None:
    """The check can fail: dropping the bias h changes the trace."""
    a = run_scenario(scenario("arm", "ctp_wholebody"))
    b = run_scenario(scenario("arm", "custom", "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + friction*qd"))
    assert np.max(np.abs(a.position - b.position)) > 1e-3


def test_gravity_compensation_removes_the_pd_offset() -> None:
    """Holding the arm at rest under gravity: PD settles off target by G/kp (closed form of the static
    balance kp e = G at small error), PD + G(q) settles on target."""
    axes = AXES["arm"]
    hold = {"shoulder": 0.6, "elbow": 0.4}
    gains = {a: {"kp": 100.0, "kd": 5.0} for a in axes}

    def run(kind: str, law: str | None) -> np.ndarray:
        c = {"kind": kind, "gains": gains, **({"law": law} if law else {})}
        sc = Scenario.model_validate({"model": "arm", "controller": c, "initial": {"positions": hold},
                                      "timing": {"duration": 8.0}})
        tr = run_scenario(sc)
        assert tr.status == "finished"
        return tr.position[-1]

    q = np.array([0.0, 0.6, 0.4])
    model, _ = model_and_tree("arm")
    pd = run("custom", "tau = kp*e + kd*de")
    comp = run("custom", "tau = kp*e + kd*de + G(q)")
    target = q
    assert np.max(np.abs(comp - target)) < 1e-6
    offset = pd - target
    assert np.max(np.abs(offset)) > 1e-3  # PD alone sags
    gravity = np.asarray(model.gravity(pd))  # pinocchio, at the pose PD settled in
    np.testing.assert_allclose(offset, -gravity / 100.0, rtol=1e-3, atol=1e-7)


def test_nan_law_stops_the_run_with_a_reason() -> None:
    sc = scenario("arm", "custom", "x = sqrt(q - 10)\ntau = kp*e + x")
    sim = Simulation(sc)
    tr = sim.run()
    assert tr.status == "diverged"
    assert tr.t_fail == 0.0
    assert "non-finite torque" in tr.info["failure"]
    ok = Simulation(scenario("arm", "custom", PD)).run()  # the next run is unharmed
    assert ok.status == "finished"


def test_custom_law_needs_discrete_control() -> None:
    with pytest.raises(ValueError, match="discrete"):
        Scenario.model_validate({"model": "arm", "controller": {"kind": "custom", "law": PD},
                                 "timing": {"control": "continuous"}})


def test_every_documented_kind_of_law_compiles_and_runs() -> None:
    """The checker's accepted laws also compile (numba) and run a short arm scenario to the end."""
    from tests.sim.test_custom_law_escape import GOOD

    for text in GOOD:
        tr = run_scenario(scenario("arm", "custom", text))
        assert tr.status in ("finished", "diverged")
        assert tr.info.get("failure") is None or "non-finite" not in tr.info["failure"] or "e ** -2" in text

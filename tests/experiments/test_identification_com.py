"""Identification of the COMs along the links (``com=True``) on a simulated noisy log of a robot whose
shoulder and elbow COMs are off mid-length (0.4 and 0.6 of their links).

The truth is typed here from annex A.1 (m2 0.633 kg, m3 1.300 kg, a2 0.19 m, a3 0.327 m) and the moved
COMs: first moments m2 * 0.4 * a2 = 0.048108 kg*m and m3 * 0.6 * a3 = 0.25506 kg*m. Without ``com`` the
masses absorb the COM error; with it the elbow's COM and mass come out, and the shoulder's first moment
(its mass and COM apart are not told: the rotor's armature takes the inertia about the joint)."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.identification import identify_logs
from experiments.identification.logs import Log, log_from_trace
from experiments.shipped_scenarios import load_named
from robot.model import load_arm
from sim.simulation import run_scenario

MOVED = {"arm.com_fraction": [0.5, 0.4, 0.6]}
M3, A3 = 1.300, 0.327
MOMENT_SHOULDER, MOMENT_ELBOW = 0.633 * 0.4 * 0.19, 1.300 * 0.6 * 0.327


@pytest.fixture(scope="module")
def moved_log() -> Log:
    sc = load_named("identify_arm_excitation")
    trace = run_scenario(sc.model_copy(update={"params": MOVED}))
    assert trace.status == "finished"
    return log_from_trace(trace)


def test_coms_and_first_moments_are_identified(moved_log: Log) -> None:
    res = identify_logs([moved_log], truth_overrides=MOVED, com=True)
    est = {e.name: e for e in res.arm.physical}
    assert est["com_elbow"].identifiable and abs(est["com_elbow"].value - 0.6) < 0.02
    assert abs(est["arm.m3"].value - M3) / M3 < 0.05
    assert abs(est["first_moment_elbow"].value - MOMENT_ELBOW) / MOMENT_ELBOW < 0.02
    assert abs(est["first_moment_shoulder"].value - MOMENT_SHOULDER) / MOMENT_SHOULDER < 0.05
    for e in (est["first_moment_elbow"], est["first_moment_shoulder"]):
        assert e.std_error is not None and 0 < e.std_error < 0.1 * e.value
    # what the data do not tell is said so, never given a number
    for e in res.estimates():
        assert (e.value is None) == (not e.identifiable), e.name
    overlay = res.overlay()
    assert overlay["arm.com_fraction"][0] == 0.5  # the waist's COM lies on its axis: the prior's
    model = load_arm(overrides=overlay)
    true = load_arm(overrides=MOVED)
    # the identified model's gravity torques at a few poses equal the true robot's within 3 %
    for q in ([0.0, 0.0, 0.0], [0.3, 0.6, -0.9], [-1.0, 1.2, 0.5]):
        g, g_true = model.gravity(np.array(q)), true.gravity(np.array(q))
        assert np.allclose(g[1:], g_true[1:], rtol=0.03, atol=0.02), (q, g, g_true)


def test_without_com_the_masses_absorb_a_com_error(moved_log: Log) -> None:
    est = {e.name: e for e in identify_logs([moved_log], truth_overrides=MOVED).arm.physical}
    assert abs(est["arm.m3"].value - M3) / M3 > 0.10  # the elbow's mass is off by the COM's error
    assert "com_elbow" not in est

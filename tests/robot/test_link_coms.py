"""Link COM positions (``arm.com_fraction``): the URDF, the dynamics, the simulator and the CTP's model follow
them, checked against the closed form of the gravity torque of the stretched-out arm.

Closed form, arm horizontal (th2 = th3 = 0), COMs at c2 * a2 and c3 * a3 along the links:
  G(shoulder) = g (m2 c2 a2 + m3 (a2 + c3 a3)),  G(elbow) = g m3 c3 a3  (magnitudes).
Annex A.1 numbers typed here: a2 0.19 m, a3 0.327 m, m2 0.633 kg, m3 1.300 kg, g 9.81 m/s^2.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from robot.description.urdf import link_coms
from robot.model import load_arm
from robot.params import load_params
from sim.scenario import Scenario
from sim.simulation import run_scenario

A2, A3, M2, M3, G = 0.19, 0.327, 0.633, 1.300, 9.81
MOVED = [0.5, 0.3, 0.8]


def closed_form(c2: float, c3: float) -> tuple[float, float]:
    return G * (M2 * c2 * A2 + M3 * (A2 + c3 * A3)), G * M3 * c3 * A3


def test_default_is_mid_length() -> None:
    assert load_params().arm.com_fraction == [0.5, 0.5, 0.5]
    coms = link_coms(load_params())
    assert coms["shoulder_link"] == pytest.approx((A2 / 2, 0, 0)) and coms["elbow_link"] == pytest.approx((A3 / 2, 0, 0))


@pytest.mark.parametrize("fractions", [[0.5, 0.5, 0.5], MOVED, [0.2, 0.9, 0.1]])
def test_gravity_torque_follows_the_com(fractions: list[float]) -> None:
    g = load_arm(overrides={"arm.com_fraction": fractions}).gravity(np.zeros(3))
    shoulder, elbow = closed_form(fractions[1], fractions[2])
    assert abs(g[1]) == pytest.approx(shoulder, rel=1e-12) and abs(g[2]) == pytest.approx(elbow, rel=1e-12)
    assert g[0] == pytest.approx(0.0, abs=1e-12)  # gravity never turns the waist


def test_com_fraction_refused_outside_the_link() -> None:
    with pytest.raises(ValidationError, match="com_fraction"):
        load_params({"arm.com_fraction": [0.5, 1.2, 0.5]})


def _hold(plant_com: list[float], model_com: list[float] | None, duration: float = 2.0,
          torque_com: list[float] | None = None) -> float:
    """Largest shoulder/elbow excursion (rad) of the horizontal arm: open loop with the closed-form gravity
    torques of ``torque_com`` (default the plant's) when ``model_com`` is None, else CTP (Kp 400, Kd 40) with
    that COM as its model."""
    torque_com = torque_com or plant_com
    shoulder, elbow = closed_form(torque_com[1], torque_com[2])
    sign = np.sign(load_arm().gravity(np.zeros(3)))  # the torque that holds the arm up opposes gravity's sign
    if model_com is None:
        controller = {"kind": "none", "open_loop_torques": {"tau2": float(sign[1] * shoulder), "tau3": float(sign[2] * elbow)}}
    else:
        controller = {"kind": "ctp_decoupled", "gains": {a: {"kp": 400.0, "kd": 40.0} for a in ("waist", "shoulder", "elbow")},
                      "model_params": {"arm.com_fraction": model_com}}
    sc = Scenario.model_validate({
        "name": "hold", "model": "arm", "params": {"arm.com_fraction": plant_com}, "controller": controller,
        "reference": {a: {"kind": "step", "target": 0.0} for a in ("waist", "shoulder", "elbow")},
        "timing": {"duration": duration, "control": "continuous"}})
    trace = run_scenario(sc)
    assert trace.status == "finished"
    return float(np.max(np.abs(trace.position[:, 1:])))


def test_simulator_and_ctp_model_follow_the_com() -> None:
    # the plant: the closed-form torques hold the moved-COM arm still, and not the mid-length one
    assert _hold(MOVED, None) < 1e-9
    assert _hold([0.5, 0.5, 0.5], None, torque_com=MOVED) > 1e-2
    # the CTP's model: with the plant's COM it cancels gravity exactly; with mid-length it leaves an error
    assert _hold(MOVED, MOVED) < 1e-9
    assert _hold(MOVED, [0.5, 0.5, 0.5]) > 1e-4

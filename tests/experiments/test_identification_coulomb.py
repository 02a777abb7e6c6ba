"""Coulomb friction identified (``coulomb=True``, ``mmlab identify --coulomb``): its regressor columns are the
sign of the joint velocity, and a log whose torques carry a known Coulomb term gives that term back.

The known term is added to a simulated log's torques: the simulated arm has viscous friction only, so its log
plus Fc sign(qd) on each joint is the log of an arm with Coulomb friction Fc (the extra torque is spent on it).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from app.cli import main
from experiments.identification import identify_logs
from experiments.identification.logs import Log, log_from_trace
from experiments.identification.regressor import standard_parameters, standard_regressor
from experiments.shipped_scenarios import load_named
from robot.model import load_arm
from sim.simulation import run_scenario

JOINTS = ("waist", "shoulder", "elbow")
COULOMB = {"waist": 0.3, "shoulder": 0.5, "elbow": 0.4}
"""N*m: the Coulomb friction put into the log."""
ANNEX_FRICTION = 0.42
"""N*m*s/rad: the joints' viscous friction (annex A.1)."""


def test_coulomb_columns_are_the_sign_of_the_velocity() -> None:
    """Y theta with Coulomb terms Fc equals pinocchio's RNEA (armature included) + b qd + Fc sign(qd), sample
    by sample."""
    model = load_arm()
    rng = np.random.default_rng(5)
    q, qd, qdd = rng.normal(size=(3, 25, 3))
    Y = standard_regressor(model, q, qd, qdd, coulomb=True)
    theta = standard_parameters(model, coulomb=True)
    theta[-3:] = [COULOMB[j] for j in JOINTS]
    data = model.pin_model.createData()
    for k in range(q.shape[0]):
        rnea = pin.rnea(model.pin_model, data, q[k], qd[k], qdd[k])
        expected = rnea + ANNEX_FRICTION * qd[k] + np.array([COULOMB[j] for j in JOINTS]) * np.sign(qd[k])
        np.testing.assert_allclose(Y[k] @ theta, expected, rtol=1e-9, atol=1e-9)


@pytest.fixture(scope="module")
def coulomb_log() -> Log:
    trace = run_scenario(load_named("identify_arm_excitation"))
    assert trace.status == "finished" and trace.axes == JOINTS
    log = log_from_trace(trace, "excitation + Coulomb")
    for i, (joint, actuator) in enumerate(zip(JOINTS, ("tau1", "tau2", "tau3"), strict=True)):
        log.torques[actuator] = log.torques[actuator] + COULOMB[joint] * np.sign(trace.velocity[:, i])
    return log


def _estimates(parameters: list[dict]) -> dict[str, float]:
    """Each parameter's fitted value: the reported one, or the one a "not identifiable" note quotes (the
    diagnostics refuse an estimate whose honest standard error is over 5 %; the fit is still there to check)."""
    out = {}
    for p in parameters:
        if p["value"] is not None:
            out[p["name"]] = p["value"]
        elif (m := re.search(r"not identifiable from these logs: (-?[0-9.e+-]+) \+-", p.get("note") or "")):
            out[p["name"]] = float(m.group(1))
    return out


def test_a_known_coulomb_term_is_identified(coulomb_log: Log) -> None:
    found = _estimates(identify_logs([coulomb_log], coulomb=True).as_dict()["parameters"])
    for joint, fc in COULOMB.items():
        # the zero-phase filter smears sign(qd) at each reversal, so part of Fc shows up as viscous friction
        assert found[f"coulomb_{joint}"] == pytest.approx(fc, rel=0.25), (joint, found)
        assert found[f"friction_{joint}"] == pytest.approx(ANNEX_FRICTION, rel=0.5), (joint, found)
    assert found["arm.m2"] == pytest.approx(0.633, rel=0.02) and found["arm.m3"] == pytest.approx(1.300, rel=0.02)


def test_without_coulomb_terms_the_same_log_is_fitted_worse(coulomb_log: Log) -> None:
    """The answer that must fail: without the Coulomb columns the viscous friction takes the Coulomb torque
    and moves far from the annex's 0.42 on the joint with the largest Fc."""
    found = _estimates(identify_logs([coulomb_log], coulomb=False).as_dict()["parameters"])
    assert "coulomb_shoulder" not in found
    assert abs(found["friction_shoulder"] - ANNEX_FRICTION) > 0.5 * ANNEX_FRICTION, found


def test_the_cli_identifies_coulomb_friction(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    trace = run_scenario(load_named("identify_arm_excitation"))
    csv = tmp_path / "excitation.csv"
    trace.to_csv(csv)
    assert main(["identify", str(csv), "--coulomb", "--out", str(tmp_path / "out")]) == 0
    rows = {line.split()[0]: line.split()[1] for line in capsys.readouterr().out.splitlines()
            if line.startswith("coulomb_")}
    assert set(rows) == {f"coulomb_{j}" for j in JOINTS}
    # the simulated arm has none: a small estimate, or refused as not identifiable (never a confident large one)
    assert all(v == "not" or abs(float(v)) < 0.1 for v in rows.values()), rows

"""The bench's peers (MuJoCo's Python loop, Drake's C++ closed loop) run the same CTP arm as mmlab.

Not timed: the runs are 1 s, started off the reference (an initial error of a few hundredths of a radian),
so the state at the end depends on the law, the gains, the model and the hold; the three engines must agree
within the bench's stated tolerance, near the continuous closed loop's closed form, and a peer given other
gains must not agree.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments import peer_bench
from experiments.peer_bench import FINAL_STATE_ATOL, drake_ctp, mmlab_ctp, mujoco_ctp, peer_lines, peer_scenario, run_peers
from sim.scenario import Gains, Scenario

pytest.importorskip("mujoco")

INITIAL = {"waist": 0.05, "shoulder": -0.04, "elbow": 0.03}
"""Initial positions (rad); every reference starts at 0, so the initial error is minus these."""
SECONDS = 1.0
"""Run length (s): mid-move (the min-jerk moves run from 0.5 s to 2 s)."""


def off_reference(kp: float | None = None) -> Scenario:
    sc = peer_scenario(SECONDS)
    reference = {a: r.model_copy(update={"start": 0.0}) for a, r in sc.reference.items()}
    gains = sc.controller.gains if kp is None else {a: Gains(kp=kp, kd=g.kd) for a, g in sc.controller.gains.items()}
    data = sc.model_copy(update={"initial": sc.initial.model_copy(update={"positions": INITIAL}), "reference": reference,
                                 "controller": sc.controller.model_copy(update={"gains": gains})}).model_dump()
    return Scenario.model_validate(data)


def closed_form(sc: Scenario, t: float) -> np.ndarray:
    """[q, q_d] of the continuous CTP loop at ``t``: the min-jerk reference minus the error of
    e'' + kd e' + kp e = 0, critically damped (kp = w^2, kd = 2 w), e(0) = -q0, e_d(0) = 0."""
    q, v = [], []
    for axis in sc.axes():
        r, g = sc.reference[axis], sc.controller.gains[axis]
        w = math.sqrt(g.kp)
        assert g.kd == pytest.approx(2.0 * w)
        s = (t - r.t0) / r.duration
        e0 = -INITIAL[axis]
        q.append(r.target * (10 * s**3 - 15 * s**4 + 6 * s**5) - e0 * (1 + w * t) * math.exp(-w * t))
        v.append(r.target * (30 * s**2 - 60 * s**3 + 30 * s**4) / r.duration + e0 * w * w * t * math.exp(-w * t))
    return np.array(q + v)


def test_mujoco_and_drake_end_where_mmlab_ends() -> None:
    sc = off_reference()
    ours = mmlab_ctp(sc)().final_state
    expected = closed_form(sc, SECONDS)
    # the torque held over each 1 ms period lags the continuous loop: 5.5e-4 rad/s here, well below 1e-3
    assert np.max(np.abs(ours - expected)) < 1e-3
    assert np.max(np.abs(ours - expected)) > 10 * FINAL_STATE_ATOL  # the hold shows: the comparison below is not trivial
    theirs = {"mujoco": mujoco_ctp(sc)().final_state}
    try:
        import pydrake  # noqa: F401
    except ImportError:
        pass
    else:
        theirs["drake"] = drake_ctp(sc)().final_state
    for name, final in theirs.items():
        assert np.max(np.abs(final - ours)) <= FINAL_STATE_ATOL, name


def test_a_peer_with_other_gains_does_not_agree() -> None:
    ours = mmlab_ctp(off_reference())().final_state
    other = mujoco_ctp(off_reference(kp=100.0))().final_state
    assert np.max(np.abs(other - ours)) > 100 * FINAL_STATE_ATOL


def test_run_peers_reports_each_peer_and_names_one_not_installed(monkeypatch: pytest.MonkeyPatch) -> None:
    real = peer_bench.peer_version
    monkeypatch.setattr(peer_bench, "peer_version", lambda name: None if name == "drake" else real(name))
    result = run_peers(duration=0.5, rounds=1)
    assert result["mujoco"]["installed"] and result["mujoco"]["agree"]
    assert result["mujoco"]["max_final_state_difference"] <= FINAL_STATE_ATOL
    ratio = result["mmlab"]["cpu_realtime_factor"] / result["mujoco"]["cpu_realtime_factor"]
    assert result["mujoco"]["mmlab_ratio_cpu"] == pytest.approx(ratio)
    assert result["drake"] == {"installed": False, "note": result["drake"]["note"]}
    lines = "\n".join(peer_lines(result))
    assert "drake: not installed" in lines and "MuJoCo" in lines and "agree" in lines

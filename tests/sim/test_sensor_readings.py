"""The four readings of the thesis's sensor error (3.4), and the settling times."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from sim.metrics import axis_metrics
from sim.scenario import Scenario
from sim.simulation import run_scenario


def _damper(reading: str | None, counts: int = 0, duration: float = 1.0) -> object:
    """Base coasting from 1 m/s under a pure damper (Kp = 0): only the measured velocity matters."""
    sensor = {"kind": "ideal"} if reading is None else {"kind": "encoder", "noise_counts": counts, "seed": 3,
                                                        "reading": reading}
    return run_scenario(Scenario.model_validate({
        "model": "base", "controller": {"kind": "pd", "gains": {"base_linear": {"kp": 0.0, "kd": 20.0}}},
        "reference": {"base_linear": {"kind": "hold", "start": 0.0}}, "initial": {"velocities": {"base_linear": 1.0}},
        "locked": ["base_angular"], "sensor": sensor, "timing": {"duration": duration, "control": "discrete"},
    }))


def test_position_only_reading_leaves_the_velocity_exact() -> None:
    ideal, pos = _damper(None), _damper("position_only", counts=3)
    assert np.array_equal(ideal.position, pos.position)  # noise on the position, which Kp = 0 ignores
    dq = _damper("difference_quotient", counts=3)
    assert np.max(np.abs(dq.position[:, 0] - ideal.position[:, 0])) > 1e-4  # the quotient's noise acts


def test_sampled_reading_holds_each_sample_for_its_period() -> None:
    sc = Scenario.model_validate({
        "model": "arm", "reference": {"waist": {"kind": "exponential", "target": 0.5, "t0": 0.0}},
        "controller": {"kind": "pd", "gains": {"waist": {"kp": 50.0, "kd": 5.0}}},
        "sensor": {"kind": "encoder", "noise_counts": 2, "reading": "sampled", "sample_hz": 50.0},
        "timing": {"duration": 0.5, "control": "discrete", "rate_hz": 1000.0},
    })
    pm = run_scenario(sc).measured[:, 0]
    blocks = pm[:500].reshape(25, 20)  # 50 Hz on a 1 kHz loop: new sample every 20 periods
    assert np.all(blocks == blocks[:, :1])
    assert np.count_nonzero(np.diff(blocks[:, 0])) > 10


def test_robot_reading_refreshes_the_base_at_its_report_rate() -> None:
    tr = _damper("robot", counts=0, duration=0.5)
    pm = tr.measured[:500, 0].reshape(5, 100)  # ARCOS reports every 100 ms
    assert np.all(pm == pm[:, :1])


def test_sampled_readings_need_discrete_control() -> None:
    with pytest.raises(ValidationError, match=r"sensor\.reading"):
        Scenario.model_validate({"model": "arm", "sensor": {"kind": "encoder", "reading": "robot"},
                                 "timing": {"control": "continuous"}})
    with pytest.raises(ValidationError, match="reading"):
        Scenario.model_validate({"model": "arm", "sensor": {"kind": "encoder", "reading": "by_guess"}})


def test_tracking_and_final_value_settling_of_an_analytic_error() -> None:
    """r = 1 - exp(-(t-1)/0.1), e = 0.5 exp(-(t-1)/0.5) from t = 1 s (both 0 before)."""
    t = np.arange(0.0, 10.0 + 1e-9, 1e-4)
    tau = np.clip(t - 1.0, 0.0, None)
    r = np.where(t >= 1.0, 1.0 - np.exp(-tau / 0.1), 0.0)
    q = r - np.where(t >= 1.0, 0.5 * np.exp(-tau / 0.5), 0.0)
    m = axis_metrics(t, q, r)
    assert m["tracking_settling_time"] == pytest.approx(1.0 + 0.5 * np.log(25.0), abs=2e-4)
    assert m["reference_settling_time"] == pytest.approx(1.0 + 0.1 * np.log(50.0), abs=2e-4)
    # final value: exp(-x/0.1) + 0.5 exp(-x/0.5) = 0.02, solved by bisection here
    lo, hi = 0.0, 5.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.exp(-mid / 0.1) + 0.5 * np.exp(-mid / 0.5) > 0.02 else (lo, mid)
    assert m["settling_time"] == pytest.approx(1.0 + lo, abs=2e-4)

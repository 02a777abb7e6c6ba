"""The saturation-aware whole-body CTP (``ctp_wholebody_saturation``) and the velocity filter of the sensor."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from pydantic import ValidationError

from experiments.coupling_manoeuvres import Manoeuvre, duration_for_wheel_fraction
from robot.model import load_model
from robot.model.axes import AXES
from robot.params import load_params
from sim.build import encode_references, sensor_quantum
from sim.kernel.signals import reference_axis
from sim.readings import sensor_readings
from sim.scenario import Scenario
from sim.simulation import run_scenario
from sim.trace import Trace

KP, KD = 400.0, 40.0
GAINS = {a: {"kp": KP, "kd": KD} for a in AXES["mobile_manipulator"]}


def limits() -> np.ndarray:
    """Every actuator's limit (tau_r, tau_l, tau1..3, N*m), from the params file."""
    p = load_params()
    return np.array([p.base.torque_limit] * 2 + list(p.arm.torque_limits))


START = {"shoulder": 1.3}
"""rad: the arm's initial pose."""


def references(turn_time: float) -> dict:
    """The base turns 1.5 rad in ``turn_time`` (s) while the shoulder swings 1.3 -> 1.0 rad in 1 s (the arm
    raised, so that its joints stay within their limits when the wheels saturate)."""
    return {"base_angular": {"kind": "min_jerk", "target": 1.5, "t0": 0.2, "duration": turn_time},
            "shoulder": {"kind": "min_jerk", "target": 1.0, "t0": 0.2, "duration": 1.0}}


@cache
def saturating_turn_time() -> float:
    """The turn time (s) whose whole-body feed-forward asks the wheels twice the params file's limit (found
    through the model's inverse dynamics, so the wheels saturate whatever limit the file gives)."""
    return duration_for_wheel_fraction(
        lambda d: Manoeuvre("turn", "", references(d), START, 0.0, 2.0, "large"), 2.0)


def turning(kind: str, limits: bool, turn_time: float | None = None) -> Scenario:
    """The base turns 1.5 rad while the shoulder swings; limits: the params file's (the wheels saturate for
    the default turn time, :func:`saturating_turn_time`)."""
    return Scenario.model_validate({
        "model": "mobile_manipulator",
        "controller": {"kind": kind, "gains": GAINS, "robot_torque_limits": limits},
        "initial": {"positions": START},
        "reference": references(saturating_turn_time() if turn_time is None else turn_time),
        "timing": {"duration": 2.0, "control": "discrete", "rate_hz": 1000.0},
    })


def arm_itae(tr: Trace) -> float:
    m = tr.metrics()["axes"]
    return sum(m[a]["itae"] for a in ("waist", "shoulder", "elbow"))


def test_without_saturation_it_is_the_whole_body_law_bit_for_bit() -> None:
    """A slow turn within every limit: the reallocation never runs, the two laws give the same run."""
    plain, aware = (run_scenario(turning(k, True, turn_time=3.0)) for k in ("ctp_wholebody", "ctp_wholebody_saturation"))
    assert np.all(np.abs(plain.commanded) < limits())  # nothing saturated: the premise of the test
    assert np.array_equal(plain.position, aware.position) and np.array_equal(plain.actuator, aware.actuator)


def test_with_saturating_wheels_the_arm_keeps_its_task() -> None:
    """With the wheels clipped the plain law's arm torques assume a base acceleration the wheels do not give,
    and the arm is thrown off; the saturation-aware law computes them for the acceleration they give, so with
    a perfect model the arm tracks as well as when the wheels had no limit at all."""
    plain, aware = (run_scenario(turning(k, True)) for k in ("ctp_wholebody", "ctp_wholebody_saturation"))
    unlimited = run_scenario(turning("ctp_wholebody", False))
    assert np.max(np.abs(plain.commanded[:, :2])) > 1.5 * limits()[0]  # the wheels saturate
    assert np.all(np.abs(unlimited.commanded[:, 2:]) < limits()[2:])  # the arm alone would not
    assert arm_itae(aware) < 0.05 * arm_itae(plain)
    assert arm_itae(aware) < 1.5 * arm_itae(unlimited)


def test_its_torques_respect_the_limits_and_give_the_arm_its_desired_acceleration() -> None:
    """Applied torques within the params file's limits; at every saturated sample the robot's forward
    dynamics (pinocchio) under the applied torques gives the arm the CTP's desired acceleration
    rdd + Kd (rd - v) + Kp (r - q) — which the plain law's torques do not."""
    sc = turning("ctp_wholebody_saturation", True)
    aware, plain = run_scenario(sc), run_scenario(turning("ctp_wholebody", True))
    assert np.all(np.abs(aware.actuator) <= limits())
    model = load_model("mobile_manipulator", load_params())
    kinds, prm = encode_references(sc, aware.position[0])
    saturated = np.flatnonzero(np.abs(aware.commanded[:, 0]) > 1.01 * limits()[0])
    assert saturated.size > 50
    miss_aware, miss_plain = [], []
    for k in saturated[::10]:
        for tr, miss in ((aware, miss_aware), (plain, miss_plain)):
            q = np.array([*tr.base_xy[k], tr.position[k, 1], *tr.position[k, 2:]])
            rdd = np.array([reference_axis(int(kinds[i]), prm[i], float(tr.t[k]))[2] for i in range(5)])
            want = rdd + KD * (tr.reference_velocity[k] - tr.velocity[k]) + KP * (tr.reference[k] - tr.position[k])
            got = model.forward_dynamics(q, tr.velocity[k], tr.actuator[k])
            miss.append(np.max(np.abs(got[2:] - want[2:])))
    assert max(miss_aware) < 1e-8 * (1.0 + np.max(np.abs(want)))
    assert max(miss_plain) > 1.0  # rad/s^2: the plain law's arm torques are for an acceleration the base lacks


def test_the_option_needs_the_mobile_manipulator() -> None:
    with pytest.raises(ValidationError, match=r"controller\.kind"):
        Scenario.model_validate({"model": "arm", "controller": {"kind": "ctp_wholebody_saturation"}})


def test_filtered_derivative_follows_its_first_order_response() -> None:
    """Noise-free encoder on a ramp of exactly 3 counts per period: the difference quotient is D = 3 q / dt
    from the second sample on, and the filter's output v_k = D (1 - a^k) with a = exp(-2 pi f_c dt)."""
    cutoff = 20.0
    sc = Scenario.model_validate({"model": "arm", "sensor": {"kind": "encoder", "noise_counts": 0,
                                                             "velocity_filter_hz": cutoff},
                                  "timing": {"duration": 0.2, "control": "discrete", "rate_hz": 1000.0}})
    q = sensor_quantum("arm", load_params())
    k = np.arange(201)
    dt = 1e-3
    states = np.hstack((np.outer(k, 3.0 * q), np.tile(3.0 * q / dt, (k.size, 1))))
    _, vm = sensor_readings(sc, states)
    a = np.exp(-2.0 * np.pi * cutoff * dt)
    want = np.outer(1.0 - a**k, 3.0 * q / dt)
    np.testing.assert_allclose(vm, want, rtol=1e-9, atol=1e-12)
    raw = sc.model_copy(update={"sensor": sc.sensor.model_copy(update={"velocity_filter_hz": None})})
    _, v_raw = sensor_readings(raw, states)
    np.testing.assert_allclose(v_raw[1:], np.tile(3.0 * q / dt, (200, 1)), rtol=1e-9)


def test_the_velocity_filter_needs_discrete_control() -> None:
    with pytest.raises(ValidationError, match=r"sensor\.velocity_filter_hz"):
        Scenario.model_validate({"model": "arm", "sensor": {"kind": "encoder", "velocity_filter_hz": 20.0},
                                 "timing": {"control": "continuous"}})


def test_the_filter_lowers_the_noise_a_run_sees() -> None:
    """Held still, 3-count noise (integers uniform in -3..3: variance 4) in counts per period: the raw
    difference quotient's RMS is sqrt(2 * 4); through the filter (impulse response h_0 = 1 - a,
    h_k = -(1 - a)^2 a^(k-1)) it is 2 (1 - a) sqrt(2 / (1 + a)), a = exp(-2 pi f_c dt)."""
    def rms(cutoff: float | None) -> np.ndarray:
        sc = Scenario.model_validate({"model": "arm", "controller": {"kind": "none"},
                                      "initial": {"positions": {"shoulder": np.pi / 2}},
                                      "sensor": {"kind": "encoder", "noise_counts": 3, "seed": 4,
                                                 "velocity_filter_hz": cutoff},
                                      "timing": {"duration": 20.0, "control": "discrete", "rate_hz": 1000.0}})
        states = np.zeros((20001, 6))
        _, vm = sensor_readings(sc, states)
        return np.sqrt(np.mean(vm[100:] ** 2, axis=0)) / (sensor_quantum("arm", load_params()) * 1000.0)

    np.testing.assert_allclose(rms(None), np.sqrt(8.0), rtol=0.03)
    a = np.exp(-2.0 * np.pi * 20.0 * 1e-3)
    np.testing.assert_allclose(rms(20.0), 2.0 * (1.0 - a) * np.sqrt(2.0 / (1.0 + a)), rtol=0.03)

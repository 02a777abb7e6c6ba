"""Performance indices (thesis 3.1) against closed forms on synthetic signals.

Error e(t) = exp(-a t) on [0, T]:
    ITAE = (1 - exp(-aT) (1 + aT)) / a^2,  IAE = (1 - exp(-aT)) / a,  ISE = (1 - exp(-2aT)) / (2a);
settles into a band b at t = ln(1/b) / a.
Second-order step response (zeta < 1): peaks at t_n = n pi / w_d with
|e(t_n)| = exp(-zeta pi n / sqrt(1 - zeta^2)); overshoot = exp(-zeta pi / sqrt(1 - zeta^2)).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from sim.metrics import (
    SETTLING_BAND,
    axis_metrics,
    format_settling,
    itae_increment,
    overshoot_percent,
    running_itae,
    settling_time,
)

DT = 1e-4


def _grid(T: float, dt: float = DT) -> np.ndarray:
    return np.linspace(0.0, T, int(round(T / dt)) + 1)


def _exp_integrals(a: float, T: float) -> tuple[float, float, float]:
    itae = (1.0 - np.exp(-a * T) * (1.0 + a * T)) / a**2
    iae = (1.0 - np.exp(-a * T)) / a
    ise = (1.0 - np.exp(-2.0 * a * T)) / (2.0 * a)
    return itae, iae, ise


def _trapezoid_bound(T: float | np.ndarray, max_second_derivative: float | np.ndarray, dt: float = DT) -> float | np.ndarray:
    """Error bound of the composite trapezoid rule: T dt^2 / 12 max|f''|."""
    return T * dt * dt / 12.0 * max_second_derivative


@pytest.mark.parametrize(("a", "T", "sign"), [(2.0, 3.0, 1.0), (0.5, 4.0, -1.0), (10.0, 0.2, 1.0)])
def test_itae_iae_ise_of_an_exponential_error(a: float, T: float, sign: float) -> None:
    t = _grid(T)
    target = 0.7
    e = sign * np.exp(-a * t)
    m = axis_metrics(t, target - e, np.full_like(t, target))
    itae, iae, ise = _exp_integrals(a, T)
    assert abs(m["itae"] - itae) <= _trapezoid_bound(T, 2.0 * a + a * a * T)
    assert abs(m["iae"] - iae) <= _trapezoid_bound(T, a * a)
    assert abs(m["ise"] - ise) <= _trapezoid_bound(T, 4.0 * a * a)
    assert m["final_error"] == pytest.approx(sign * np.exp(-a * T), rel=1e-12)
    assert m["max_abs_error"] == pytest.approx(1.0, rel=1e-12)
    assert m["settling_time"] is None and m["overshoot_percent"] is None, "a reference that does not move has neither"


def test_running_itae_follows_the_closed_form_over_time() -> None:
    a = 3.0
    t = _grid(2.0)
    e = np.column_stack((np.exp(-a * t), -2.0 * np.exp(-a * t)))
    run = running_itae(t, e)
    assert run.shape == e.shape and np.all(run[0] == 0.0)
    want = np.array([_exp_integrals(a, T)[0] for T in t[1:]])
    bound = _trapezoid_bound(t[1:], 2.0 * a + a * a * t[1:])
    assert np.all(np.abs(run[1:, 0] - want) <= bound)
    assert np.all(np.abs(run[1:, 1] - 2.0 * want) <= 2.0 * bound)
    assert np.all(np.diff(run, axis=0) >= 0.0)


@pytest.mark.parametrize("change", [1.0, 2.0, -0.5])
def test_settling_time_of_an_exponential_approach(change: float) -> None:
    a = 4.0
    t = _grid(3.0)
    e = change * np.exp(-a * t)
    expected = np.log(1.0 / SETTLING_BAND) / a
    ts = settling_time(t, e, change)
    assert ts is not None and expected <= ts <= expected + DT


def test_settling_time_through_axis_metrics_for_a_step_response() -> None:
    a = 4.0
    t = _grid(3.0)
    reference = np.where(t > 0.0, 1.0, 0.0)
    position = np.where(t > 0.0, 1.0 - np.exp(-a * t), 0.0)
    m = axis_metrics(t, position, reference)
    expected = np.log(50.0) / a
    assert expected <= m["settling_time"] <= expected + DT
    assert m["overshoot_percent"] == 0.0


def test_settling_time_of_an_underdamped_response_is_its_last_band_crossing() -> None:
    zeta, wn = 0.2, 6.0
    sigma, wd = zeta * wn, wn * np.sqrt(1.0 - zeta**2)
    psi = np.arctan2(sigma, wd)

    def err(t: float | np.ndarray) -> float | np.ndarray:
        return np.exp(-sigma * t) * (np.cos(wd * t) + sigma / wd * np.sin(wd * t))

    decrement = sigma * np.pi / wd
    n_last = int(np.floor(np.log(1.0 / SETTLING_BAND) / decrement))
    t_peak = n_last * np.pi / wd
    t_zero = (n_last * np.pi + np.pi / 2.0 + psi) / wd
    assert abs(abs(err(t_peak)) - np.exp(-decrement * n_last)) < 1e-12
    expected = brentq(lambda s: abs(err(s)) - SETTLING_BAND, t_peak, t_zero, xtol=1e-14)
    t = _grid(6.0)
    ts = settling_time(t, err(t), 1.0)
    assert ts is not None and expected <= ts <= expected + DT


def test_never_settled_gives_none_and_ne() -> None:
    a = 1.0
    t = _grid(np.log(50.0) / a - 0.1)
    assert settling_time(t, np.exp(-a * t), 1.0) is None
    t = _grid(5.0)
    assert settling_time(t, 0.1 * np.cos(2.0 * np.pi * t), 1.0) is None
    assert settling_time(t, np.zeros_like(t), 0.0) is None
    assert format_settling(None) == "N.E."
    assert format_settling(1.23456) == "1.235"


@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.6])
@pytest.mark.parametrize("change", [1.0, -2.0])
def test_overshoot_of_a_second_order_step_response(zeta: float, change: float) -> None:
    wn = 5.0
    sigma, wd = zeta * wn, wn * np.sqrt(1.0 - zeta**2)
    t = _grid(5.0, 1e-5)
    y = change * (1.0 - np.exp(-sigma * t) * (np.cos(wd * t) + sigma / wd * np.sin(wd * t)))
    reference = np.where(t > 0.0, change, 0.0)
    expected = 100.0 * np.exp(-zeta * np.pi / np.sqrt(1.0 - zeta**2))
    assert overshoot_percent(y, change, change) == pytest.approx(expected, abs=1e-6)
    assert axis_metrics(t, y, reference)["overshoot_percent"] == pytest.approx(expected, abs=1e-6)


def test_no_overshoot_for_a_critically_damped_response() -> None:
    wn = 5.0
    t = _grid(5.0)
    y = 1.0 - np.exp(-wn * t) * (1.0 + wn * t)
    assert overshoot_percent(y, 1.0, 1.0) == 0.0


def test_indices_of_an_error_that_is_largest_at_the_end() -> None:
    """e(t) = 1 + t on [0, 2]: t |e| = t + t^2 is 6 at the end, so the trapezoid rule (exact + h^2/3 for a
    quadratic) and a right-endpoint sum (3 h more) are told apart. ITAE = 14/3, IAE = 4 (exact: linear),
    ISE = 26/3 + h^2/3."""
    t = _grid(2.0)
    reference = 0.5 + 0.0 * t
    position = reference - (1.0 + t)
    m = axis_metrics(t, position, reference)
    assert m["itae"] == pytest.approx(14.0 / 3.0 + DT**2 / 3.0, rel=1e-12)
    assert m["iae"] == pytest.approx(4.0, rel=1e-12)
    assert m["ise"] == pytest.approx(26.0 / 3.0 + DT**2 / 3.0, rel=1e-12)
    error = (1.0 + t)[:, None]
    assert running_itae(t, error)[-1, 0] == pytest.approx(14.0 / 3.0 + DT**2 / 3.0, rel=1e-12)
    halves = itae_increment(t[:10001], error[:10001]) + itae_increment(t[10000:], error[10000:])  # chunks share a seam row
    assert halves[0] == pytest.approx(14.0 / 3.0 + DT**2 / 3.0, rel=1e-12)


# ----- closed-form ITAE of e'' + Kd e' + Kp e = 0 (sim.analytic_itae) against an independent integration ---------

def _integrated_itae(kp: float, kd: float, e0: float, de0: float, offset: float) -> float:
    """int_0^inf (s + offset) |e| ds by integrating the ODE with the integral as a state (DOP853, tight)."""
    from scipy.integrate import solve_ivp

    slow = kd / 2.0 - np.sqrt(max(kd * kd / 4.0 - kp, 0.0))
    span = 60.0 / slow
    sol = solve_ivp(lambda s, y: [y[1], -kd * y[1] - kp * y[0], (s + offset) * abs(y[0])], (0.0, span),
                    [e0, de0, 0.0], method="DOP853", rtol=1e-13, atol=1e-16)
    return float(sol.y[2, -1])


@pytest.mark.parametrize(("kp", "kd"), [(400.0, 40.0), (100.0, 40.0), (400.0, 10.0), (44000.0, 3600.0), (2500.0, 12.0)],
                         ids=["critical", "over", "under", "over-thesis-base", "lightly-damped"])
@pytest.mark.parametrize("reference", ["step", "exponential"])
@pytest.mark.parametrize("clock", [0.0, 1.0])
def test_closed_form_itae_matches_an_integration_to_1e_6(kp: float, kd: float, reference: str, clock: float) -> None:
    from sim.analytic_itae import ctp_itae

    e0, de0 = (1.0, 0.0) if reference == "step" else (0.0, 1.0 / 0.1)
    expected = _integrated_itae(kp, kd, e0, de0, 1.0 - clock)
    assert ctp_itae(kp, kd, reference, t0=1.0, clock=clock) == pytest.approx(expected, rel=1e-6)


def test_closed_form_itae_of_a_critically_damped_step_by_hand() -> None:
    """e = (1 + w s) exp(-w s): int s e = 3/w^2, int e = 2/w (Kp = w^2, Kd = 2w), clock at the step."""
    from sim.analytic_itae import ctp_itae

    w = 20.0
    assert ctp_itae(w * w, 2 * w, "step", t0=0.0) == pytest.approx(3.0 / w**2, rel=1e-12)
    assert ctp_itae(w * w, 2 * w, "step", t0=1.0) == pytest.approx(3.0 / w**2 + 2.0 / w, rel=1e-12)


def test_perfect_model_ctp_run_is_the_error_equation() -> None:
    """The simulator's thesis-protocol CTP cell (continuous, no noise, perfect model) against the closed form."""
    from experiments.reproduce import axis_scenario
    from sim.analytic_itae import ctp_itae
    from sim.simulation import run_scenario

    sc = axis_scenario("base_linear", "ctp", False, duration=6.0)
    g = sc.controller.gains["base_linear"]
    itae = run_scenario(sc).metrics()["axes"]["base_linear"]["itae"]
    assert itae == pytest.approx(ctp_itae(g.kp, g.kd, "exponential", t0=1.0), rel=2e-3)


def test_closed_form_refuses_what_it_cannot_compute() -> None:
    from sim.analytic_itae import ctp_itae

    with pytest.raises(ValueError, match="kp and kd"):
        ctp_itae(100.0, 0.0, "step")
    with pytest.raises(ValueError, match="reference"):
        ctp_itae(100.0, 20.0, "ramp")

"""Grid tuning, LQR and the tuning spec, checked against closed forms.

With CTP and a perfect model the locked axis's error obeys e'' + kd e' + kp e
= 0 exactly. From e(0) = 1, e'(0) = 0 (a constant reference 1, axis at 0) and
no sign change (kd^2 >= 4 kp), the Laplace transform E(s) = (s + kd)/(s^2 +
kd s + kp) gives ITAE = -E'(0) = (kd^2 - kp)/kp^2. For the exponential
reference from t0 = 1 s the error starts at t0 with e = 0, e' = 1/tau, so
ITAE = (1/tau) (1/kp + kd/kp^2). The batch integrates on a 1/rate grid by
the trapezoid rule, whose leading error is (h^2/12) [f'(T) - f'(start)] for
f = t e(t): -h^2/12 and -h^2/(12 tau) here; the expected values include it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.optimize import minimize_scalar

from app.cli import main
from experiments.optimize import axis_linearisation, lqr_gains
from experiments.tuning import TuningSpec, describe_spec_error, tune_axis
from sim.batch import AxisTuningProblem, evaluate_gains
from sim.scenario import ReferenceSpec

H = 1e-3
HOLD_ONE = ReferenceSpec(kind="hold", start=1.0)
EXP = ReferenceSpec(kind="exponential", start=0.0, target=1.0, t0=1.0, tau=0.1)


def _ctp(reference: ReferenceSpec, duration: float, axis: str = "shoulder") -> AxisTuningProblem:
    return AxisTuningProblem("arm", axis, "ctp", reference, duration=duration, rate_hz=1.0 / H)


@pytest.mark.parametrize("axis", ["shoulder", "elbow"])
def test_ctp_initial_error_itae_matches_closed_form(axis: str) -> None:
    kp = np.array([400.0, 400.0, 400.0, 900.0])
    kd = np.array([40.0, 50.0, 60.0, 70.0])
    rows = evaluate_gains(_ctp(HOLD_ONE, 4.0, axis), kp, kd)
    expected = (kd**2 - kp) / kp**2 - H**2 / 12.0
    np.testing.assert_allclose(rows[:, 0], expected, rtol=1e-6)
    assert not rows[:, 4].any()


def test_ctp_exponential_itae_matches_closed_form() -> None:
    tau = 0.1
    kp = np.array([400.0, 400.0, 1600.0])
    kd = np.array([40.0, 60.0, 100.0])
    rows = evaluate_gains(_ctp(EXP, 5.0), kp, kd)
    expected = (1.0 / kp + kd / kp**2) / tau - H**2 / (12.0 * tau)
    np.testing.assert_allclose(rows[:, 0], expected, rtol=1e-6)


@pytest.mark.parametrize("duration", [0.05, 0.1])
def test_ctp_itae_of_a_run_cut_short_matches_closed_form(duration: float) -> None:
    """The run ends while the error is still large (e(T) 0.18-0.8), so t |e| does not vanish at the
    end: the trapezoid rule and a right-endpoint sum differ by h/2 T e(T) (~1e-2 relative), a million
    times the tolerance. Overdamped roots r1, r2 of s^2 + kd s + kp; e = (r2 e^(r1 t) - r1 e^(r2 t))/(r2 - r1),
    int_0^T t e^(r t) dt = (e^(r T)(r T - 1) + 1)/r^2; trapezoid error (h^2/12)[f'(T) - f'(0)], f' = e + t e'."""
    kp = np.array([400.0, 900.0, 1600.0])
    kd = np.array([50.0, 100.0, 100.0])
    disc = np.sqrt(kd**2 - 4.0 * kp)
    r1, r2 = (-kd + disc) / 2.0, (-kd - disc) / 2.0

    def integral(r: np.ndarray) -> np.ndarray:
        return (np.exp(r * duration) * (r * duration - 1.0) + 1.0) / r**2

    e_T = (r2 * np.exp(r1 * duration) - r1 * np.exp(r2 * duration)) / (r2 - r1)
    de_T = r1 * r2 * (np.exp(r1 * duration) - np.exp(r2 * duration)) / (r2 - r1)
    exact = (r2 * integral(r1) - r1 * integral(r2)) / (r2 - r1)
    expected = exact + H**2 / 12.0 * (e_T + duration * de_T - 1.0)
    assert np.all(e_T > 0.15)  # the premise: far from zero at the end
    rows = evaluate_gains(_ctp(HOLD_ONE, duration), kp, kd)
    np.testing.assert_allclose(rows[:, 0], expected, rtol=1e-6)
    right_endpoint = expected + H / 2.0 * duration * e_T
    assert np.all(np.abs(rows[:, 0] - right_endpoint) > 1e-3 * expected)


def test_ctp_itae_falls_as_gains_grow() -> None:
    """Thesis 3.2.2: with CTP the ITAE keeps falling as the gains grow (critical damping, kd = 2 sqrt(kp))."""
    kp = np.array([100.0, 400.0, 1600.0, 6400.0, 25600.0])
    rows = evaluate_gains(_ctp(EXP, 4.0), kp, 2.0 * np.sqrt(kp))
    assert np.all(np.diff(rows[:, 0]) < 0.0)
    np.testing.assert_allclose(rows[:, 0], (1.0 / kp + 2.0 * np.sqrt(kp) / kp**2) / 0.1 - H**2 / 1.2, rtol=1e-5)
    spec = TuningSpec(axis="shoulder", controller="ctp", kp_max=2000.0, kd_max=2000.0, kp_points=6, kd_points=6,
                      rounds=1, duration=4.0)
    assert tune_axis(spec).best_kp == 2000.0


def _itae_unit(zeta: float) -> float:
    """ITAE of e'' + 2 zeta e' + e = 0 from e(0) = 1, e'(0) = 0 (omega = 1), by fine trapezoid of the analytic e."""
    t = np.linspace(0.0, 60.0 / zeta, 2_000_001)
    wd = math.sqrt(1.0 - zeta**2)
    e = np.exp(-zeta * t) * (np.cos(wd * t) + zeta / wd * np.sin(wd * t))
    return float(np.trapezoid(t * np.abs(e), t))


def test_grid_with_narrowing_finds_the_itae_optimal_damping() -> None:
    """ITAE = F(zeta)/kp: the box's optimum is kp = kp_max, kd = 2 zeta* sqrt(kp_max), zeta* from the analytic response."""
    opt = minimize_scalar(_itae_unit, bounds=(0.4, 0.99), method="bounded", options={"xatol": 1e-7})
    zeta, f_opt = float(opt.x), float(opt.fun)
    spec = TuningSpec(axis="shoulder", controller="ctp", kp_min=100.0, kp_max=400.0, kd_min=0.0, kd_max=100.0,
                      kp_points=21, kd_points=21, rounds=3, duration=3.0, reference=HOLD_ONE)
    res = tune_axis(spec)
    assert res.best_kp == 400.0
    assert res.best_kd == pytest.approx(2.0 * zeta * 20.0, abs=0.3)
    assert res.best_itae == pytest.approx(f_opt / 400.0, rel=2e-3)
    assert res.best_itae <= res.rounds[0].best_itae
    assert [r.best_itae for r in res.rounds] == sorted([r.best_itae for r in res.rounds], reverse=True)


def test_narrowing_is_at_least_as_good_as_the_coarse_grid() -> None:
    spec = TuningSpec(axis="elbow", controller="pd", kp_max=2000.0, kd_max=200.0, kp_points=8, kd_points=8, rounds=3,
                      duration=3.0)
    res = tune_axis(spec)
    coarse = res.rounds[0]
    assert res.best_itae <= coarse.best_itae
    assert res.best_itae == pytest.approx(float(np.nanmin(np.concatenate([r.itae.ravel() for r in res.rounds]))))
    # the reported best is what an independent single run of those gains gives
    again = evaluate_gains(spec.problem(), np.array([res.best_kp]), np.array([res.best_kd]))
    assert again[0, 0] == res.best_itae
    assert res.rounds[1].kp[0] >= 0.0 and res.rounds[1].kd[0] >= 0.0


@pytest.mark.parametrize(("fields", "field"), [
    ({"kp_min": 500.0, "kp_max": 500.0}, "kp_max"),
    ({"kd_min": 10.0, "kd_max": 5.0}, "kd_max"),
    ({"kp_min": -1.0}, "kp_min"),
    ({"kd_max": -3.0}, "kd_max"),
    ({"kp_points": 600, "kd_points": 600}, "kd_points"),
    ({"axis": "knee"}, "axis"),
    ({"rounds": 0}, "rounds"),
])
def test_bad_specs_are_refused_naming_the_field(fields: dict, field: str) -> None:
    with pytest.raises(ValidationError) as err:
        TuningSpec.model_validate({"axis": "shoulder", **fields})
    assert describe_spec_error(err.value).startswith(f"{field}:")


def test_cli_bad_spec_exits_2_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tune", "--axis", "shoulder", "--kp-min", "10", "--kp-max", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "kp_max" in err


def test_cli_tune_writes_gains_points_and_heatmaps(tmp_path) -> None:
    out = tmp_path / "tune"
    assert main(["tune", "--axis", "waist", "--points", "4", "--rounds", "2", "--duration", "1", "--inline",
                 "--out", str(out)]) == 0
    assert (out / "best_gains_pd.json").exists() and (out / "points_waist_pd.csv").exists()
    assert (out / "heatmap_waist_pd_round1.png").stat().st_size > 1000
    lines = (out / "points_waist_pd.csv").read_text().splitlines()
    assert lines[0].startswith("round,kp,kd,itae") and 1 + 16 < len(lines) <= 1 + 32


def test_lqr_double_integrator_closed_form() -> None:
    """x'' = u, Q = diag(q1, q2), R = r: kp = sqrt(q1/r), kd = sqrt(q2/r + 2 kp)."""
    A, B = axis_linearisation("shoulder", "ctp")
    for q1, q2, r in ((1.0, 0.0, 1e-4), (1.0, 1e-2, 1e-6), (4.0, 3.0, 0.5)):
        kp, kd = lqr_gains(A, B, q1, q2, r)
        assert kp == pytest.approx(math.sqrt(q1 / r), rel=1e-9)
        assert kd == pytest.approx(math.sqrt(q2 / r + 2.0 * math.sqrt(q1 / r)), rel=1e-9)


def test_lqr_gains_of_the_locked_shoulder_match_the_companion_form() -> None:
    """x'' = -a x - c x' + beta u: k1 = -a/beta + sqrt(a^2/beta^2 + q1/r), k2 = -c/beta + sqrt(c^2/beta^2 + q2/r + 2 k1/beta).

    a = G'(1 rad)/I, c = b/I, beta = 1/I from the thesis's rod model (horizontal locked elbow, b = 0.42).
    """
    A, B = axis_linearisation("shoulder", "pd", 1.0)
    inertia = 1.0 / B[1, 0]
    assert A[1, 1] == pytest.approx(-0.42 / inertia)
    a, c, beta = -A[1, 0], -A[1, 1], B[1, 0]
    q1, q2, r = 1.0, 1e-3, 1e-6
    k1 = -a / beta + math.sqrt(a**2 / beta**2 + q1 / r)
    k2 = -c / beta + math.sqrt(c**2 / beta**2 + q2 / r + 2.0 * k1 / beta)
    kp, kd = lqr_gains(A, B, q1, q2, r)
    assert kp == pytest.approx(k1, rel=1e-8)
    assert kd == pytest.approx(k2, rel=1e-8)
    # gravity of the rods at th2 = 1 rad, elbow straight: G = g cos(th) (m2 a2/2 + m3 (a2 + a3/2))
    g_amp = 9.81 * (0.633 * 0.19 / 2 + 1.300 * (0.19 + 0.327 / 2))
    assert a * inertia == pytest.approx(-g_amp * math.sin(1.0), rel=1e-6)

"""Identification from logs: targets on simulated noisy logs, what cannot be identified, bad input.

The truth is the params file's numbers (annex A.1, base decisions), typed
here independently of the code; the logs are simulated by the project's
own kernel with 3-count encoders at 1 kHz.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from app.cli import EXIT_USAGE, main
from experiments.identification import identify_logs
from experiments.identification.excitation import fourier_samples, optimise_excitation
from experiments.identification.logs import LogError, read_log
from experiments.identification.regressor import standard_parameters, standard_regressor
from experiments.shipped_scenarios import load_named
from robot.model import load_arm
from sim.scenario import Scenario
from sim.simulation import run_scenario

ANNEX_MASSES = {"arm.m2": 0.633, "arm.m3": 1.300}
ANNEX_FRICTION = 0.42
CV, CW = 12.0, 1.4


@pytest.fixture(scope="module")
def excitation_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    sc = load_named("identify_arm_excitation")
    assert sc.timing.duration == 30.0 and sc.sensor.kind == "encoder" and sc.sensor.noise_counts == 3
    trace = run_scenario(sc)
    assert trace.status == "finished"
    path = tmp_path_factory.mktemp("ident") / "excitation.csv"
    trace.to_csv(path)
    return path


def _base_csv(tmp: Path, name: str, torques: dict[str, float], heading: float = 0.0) -> Path:
    sc = Scenario.model_validate({
        "name": name, "model": "base", "initial": {"positions": {"base_angular": heading}},
        "controller": {"kind": "none", "open_loop_torques": torques},
        "sensor": {"kind": "encoder", "noise_counts": 3, "seed": 11},
        "timing": {"duration": 10.0, "control": "discrete", "rate_hz": 1000.0},
    })
    path = tmp / f"{name}.csv"
    run_scenario(sc).to_csv(path)
    return path


def test_regressor_times_parameters_is_inverse_dynamics() -> None:
    """Y(q, qd, qdd) theta equals pinocchio's RNEA plus the model's friction (a second algorithm)."""
    model = load_arm()
    rng = np.random.default_rng(3)
    q, qd, qdd = rng.normal(size=(3, 20, 3))
    Y = standard_regressor(model, q, qd, qdd)
    theta = standard_parameters(model)
    data = model.pin_model.createData()
    for k in range(20):
        tau = pin.rnea(model.pin_model, data, q[k], qd[k], qdd[k]) + ANNEX_FRICTION * qd[k]
        np.testing.assert_allclose(Y[k] @ theta, tau, atol=1e-12)


def test_arm_masses_and_friction_from_noisy_excitation(excitation_csv: Path) -> None:
    res = identify_logs([excitation_csv], truth_overrides={})
    est = {e.name: e for e in res.arm.physical}
    for key, true in ANNEX_MASSES.items():
        assert est[key].identifiable
        assert abs(est[key].value - true) / true < 0.05, (key, est[key].value)
        assert est[key].std_error > 0
    for joint in ("waist", "shoulder", "elbow"):
        e = est[f"friction_{joint}"]
        assert abs(e.value - ANNEX_FRICTION) / ANNEX_FRICTION < 0.10, (joint, e.value)
    # the waist rod lies on the waist axis: its mass changes no torque and is said so, not given a number
    assert not est["arm.m1"].identifiable and est["arm.m1"].value is None and "not identifiable" in est["arm.m1"].note
    assert np.isfinite(res.arm.condition_physical) and res.arm.condition_physical >= 1.0
    overlay = res.overlay()
    assert "arm.m1" not in overlay and set(ANNEX_MASSES) <= set(overlay)
    # the overlay is a valid plant and CTP model
    Scenario.model_validate({"model": "arm", "params": overlay,
                             "controller": {"kind": "ctp_decoupled", "model_params": overlay}})


def test_base_friction_from_wheel_torque_runs(tmp_path: Path) -> None:
    logs = [_base_csv(tmp_path, "fwd", {"tau_r": 1.0, "tau_l": 1.0}),
            _base_csv(tmp_path, "turn", {"tau_r": 1.0, "tau_l": -1.0}, np.pi / 4)]
    res = identify_logs(logs, truth_overrides={})
    est = {e.name: e for e in res.base.estimates}
    # constant torques drive each direction one way only: a Coulomb term cannot be told from the drive, so
    # each estimate is either right or refused with that reason (docs/identification.md)
    for name, truth in (("base.linear_friction", CV), ("base.angular_friction", CW), ("base.mass", 12.0)):
        e = est[name]
        assert (e.identifiable and abs(e.value - truth) / truth < 0.05) or "Coulomb" in e.note, (name, e)


def test_turn_only_log_leaves_linear_parameters_unidentified(tmp_path: Path) -> None:
    res = identify_logs([_base_csv(tmp_path, "turn", {"tau_r": 1.0, "tau_l": -1.0})])
    est = {e.name: e for e in res.base.estimates}
    assert est["base.linear_friction"].value is None and not est["base.linear_friction"].identifiable
    assert est["base.angular_friction"].identifiable or "Coulomb" in est["base.angular_friction"].note
    assert "base.linear_friction" not in res.overlay()


def test_emulated_robot_log_identifies_only_the_servo_lag(excitation_csv: Path, tmp_path: Path) -> None:
    """A log with positions but no torques (robots driven by position targets): inertias and friction are
    reported unidentifiable; the lag behind the reference is identified (here made 0.1 s exactly)."""
    log = read_log(excitation_csv)
    shift = 100
    ref = {a: log.references[a] for a in ("waist", "shoulder", "elbow")}
    lines = ["t,ref_waist,ref_shoulder,ref_elbow,meas_waist,meas_shoulder,meas_elbow"]
    for k in range(shift, log.t.size):
        lines.append(",".join(repr(float(x)) for x in (log.t[k], *(ref[a][k] for a in ref), *(ref[a][k - shift] for a in ref))))
    path = tmp_path / "emulated.csv"
    path.write_text("\n".join(lines))
    res = identify_logs([path])
    assert res.arm is None and res.overlay() == {}
    names = {e.name for e in res.unidentified}
    assert {"arm.m2", "arm.m3", "arm.friction"} <= names
    assert all(e.value is None and "no applied torques" in e.note for e in res.unidentified)
    lags = {e.name: e for e in res.servo_lag}
    for axis in ("waist", "shoulder", "elbow"):
        assert lags[f"lag_{axis}"].identifiable and abs(lags[f"lag_{axis}"].value - 0.1) < 0.005


@pytest.mark.parametrize(("edit", "message"), [
    ("drop:u_tau2", "u_tau2"),
    ("drop:t", "time column 't'"),
    ("drop:meas_elbow+pos_elbow", "elbow"),
    ("short", "too short"),
    ("nan:meas_shoulder", "column 'meas_shoulder', data row 1001: 'nan' is NaN or infinite"),
    ("inf:ref_elbow", "column 'ref_elbow', data row 1001: 'inf' is NaN or infinite"),
    ("junk:u_tau1", "column 'u_tau1', data row 1001: 'abc' is NaN or infinite"),
])
def test_bad_logs_are_refused_naming_what_is_wrong(excitation_csv: Path, tmp_path: Path, edit: str, message: str,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    header, *rows = excitation_csv.read_text().splitlines()
    cols = header.split(",")
    table = [r.split(",") for r in rows]
    kind, _, arg = edit.partition(":")
    if kind == "drop":
        idx = [i for i, c in enumerate(cols) if c not in arg.split("+")]
        cols = [cols[i] for i in idx]
        table = [[r[i] for i in idx] for r in table]
    elif kind == "short":
        table = table[:50]
    else:
        table[1000][cols.index(arg)] = {"nan": "nan", "inf": "inf", "junk": "abc"}[kind]
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(",".join(r) for r in [cols, *table]))
    with pytest.raises(LogError, match=message):
        read_log(path)
    assert main(["identify", str(path), "--out", str(tmp_path / "out")]) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_kernel_fourier_reference_matches_the_series_and_its_derivatives() -> None:
    a = np.array([[0.2, -0.05, 0.0], [0.1, 0.02, -0.03], [0.0, 0.0, 0.0]])
    b = np.array([[0.1, 0.01, -0.02], [-0.05, 0.03, 0.01], [0.0, 0.0, 0.0]])
    sc = Scenario.model_validate({
        "model": "arm", "initial": {"positions": {"shoulder": 0.8}},
        "reference": {ax: {"kind": "fourier", "t0": 0.5, "period": 4.0, "sine": list(a[i]), "cosine": list(b[i])}
                      for i, ax in enumerate(("waist", "shoulder", "elbow"))},
        "timing": {"duration": 3.0, "rate_hz": 1000.0},
    })
    tr = run_scenario(sc)
    s = np.clip(tr.t - 0.5, 0.0, None)
    q, qd, _ = fourier_samples(np.array([0.0, 0.8, 0.0]), 4.0, a, b, s)
    after = tr.t > 0.5  # before t0 the reference holds its start (a series not at rest jumps in velocity there)
    np.testing.assert_allclose(tr.reference, q, atol=1e-12)
    np.testing.assert_allclose(tr.reference_velocity[after], qd[after], atol=1e-12)
    # velocity is the derivative of position (central differences, independent of the formula)
    np.testing.assert_allclose(np.gradient(tr.reference[:, 1], tr.t)[600:-10], qd[600:-10, 1], atol=1e-5)


def test_fourier_reach_is_checked_against_joint_limits() -> None:
    with pytest.raises(ValueError, match=r"reference\.shoulder\.sine/cosine"):
        Scenario.model_validate({"model": "arm", "reference": {
            "shoulder": {"kind": "fourier", "sine": [0.0], "cosine": [1.5]}}})


def test_excitation_lowers_the_condition_number_within_limits() -> None:
    model = load_arm()
    exc = optimise_excitation(model, harmonics=3, samples=80, maxiter=15)
    assert exc.condition < exc.initial_condition
    q, qd, qdd = exc.sample(np.linspace(0.0, exc.period, 500))
    lims = np.array(model.params.arm.joint_limits)
    assert np.all(q >= lims[:, 0]) and np.all(q <= lims[:, 1])
    assert np.all(np.abs(qd) <= np.array([1.0, 0.8, 1.0]) + 1e-3)
    np.testing.assert_allclose(qd[0], 0.0, atol=1e-9)   # starts from rest
    np.testing.assert_allclose(qdd[0], 0.0, atol=1e-9)

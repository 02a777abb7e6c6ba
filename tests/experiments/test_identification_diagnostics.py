"""Identification never reports a confident wrong number: on every shipped scenario's log and on the
console's default PD run, each reported parameter is within 5 % of the truth or marked not identifiable.

The truth is the params file's numbers (plus each scenario's overrides), typed here where it matters:
the default PD run's base mass was reported 5.48 +- 0.03 kg for 12 before the arm's reaction was removed.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.lab.session import default_scenario
from experiments.identification import identify_logs
from experiments.identification.diagnostics import correlation_time, held_out, honest_fit
from experiments.identification.logs import log_from_trace
from experiments.shipped_scenarios import load_named
from sim.simulation import run_scenario

SHIPPED = ("identify_arm_excitation", "v1_arm_vertical", "v2_arm_horizontal", "v3_arm_elbow_pulse", "v4_base_forward",
           "v5_base_backward", "v6_base_turn", "v7_mm_arm_falls", "v8_mm_push_arm", "v9_mm_push_base", "v10_slip_turn")


def _wrong(result: dict) -> list[str]:
    out = []
    for p in result["parameters"]:
        if not p["identifiable"]:
            assert p["value"] is None and p["note"].startswith("not identifiable")
            continue
        assert p["std_error"] is not None and p["std_error"] >= 0.0
        if p["truth"] and abs(p["value"] - p["truth"]) > 0.05 * abs(p["truth"]):
            out.append(f"{p['name']} {p['value']:.4g} for {p['truth']:.4g}")
    return out


def test_shipped_scenarios_report_nothing_wrong() -> None:
    import glob
    from pathlib import Path

    shipped = sorted(Path(f).stem for f in glob.glob("experiments/scenarios/*.yaml"))
    assert tuple(sorted(SHIPPED)) == tuple(shipped), "a scenario was added: list it in SHIPPED"
    for name in SHIPPED:
        sc = load_named(name)
        res = identify_logs([log_from_trace(run_scenario(sc))], truth_overrides=dict(sc.params)).as_dict()
        assert not _wrong(res), (name, _wrong(res))
        assert isinstance(res["diagnostics_passed"], bool)
        assert all(set(c) == {"name", "passed", "detail"} for c in res["diagnostics"])
        assert res["diagnostics_passed"] == all(c["passed"] for c in res["diagnostics"])


def test_base_runs_identify_what_they_drive() -> None:
    """The open-loop base runs still give numbers where the log can tell them (not everything refused)."""
    arm = identify_logs([log_from_trace(run_scenario(load_named("identify_arm_excitation")))], truth_overrides={}).as_dict()
    got = {p["name"]: p["value"] for p in arm["parameters"] if p["identifiable"]}
    assert abs(got["arm.m2"] - 0.633) < 0.01 and abs(got["arm.m3"] - 1.300) < 0.02


def test_default_pd_run_is_not_confidently_wrong() -> None:
    trace = run_scenario(default_scenario())
    res = identify_logs([log_from_trace(trace)], truth_overrides={}).as_dict()
    assert not _wrong(res), _wrong(res)
    mass = next(p for p in res["parameters"] if p["name"] == "base.mass")
    # either a right mass or a refusal, never the 5.48 +- 0.03 of a constant arm share
    assert mass["value"] is None or abs(mass["value"] - 12.0) < 0.6
    assert res["diagnostics_passed"] is False  # the arm steps while the base drives: the halves disagree


def test_honest_standard_error_covers_correlated_noise() -> None:
    """Residuals correlated over ~50 samples: the scaled standard error covers the spread of the slope over
    independent draws (the textbook one is about 7x too small)."""
    rng = np.random.default_rng(4)
    n, k = 4000, np.ones(50) / np.sqrt(50)
    x = np.linspace(-1.0, 1.0, n)
    A = np.column_stack([x, np.ones(n)])
    slopes, ses = [], []
    for _ in range(200):
        noise = np.convolve(rng.normal(size=n + 49), k, mode="valid")
        theta, se, _ = honest_fit(A, 2.0 * x + noise)
        slopes.append(theta[0])
        ses.append(se[0])
    spread = float(np.std(slopes))
    assert 0.6 * spread < float(np.median(ses)) < 2.0 * spread
    assert 40.0 < correlation_time(np.convolve(rng.normal(size=n + 49), k, mode="valid")) < 140.0


def test_held_out_check_fails_an_unmodelled_term() -> None:
    """y = 2 x + a step the model lacks: the held-out prediction fails; without the step it passes."""
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 10.0, 5000)
    x = np.sin(1.3 * t)
    A = np.column_stack([x, np.cos(0.7 * t)])
    block = np.floor(t / 1.0).astype(int)
    clean = 2.0 * x + 0.01 * rng.normal(size=t.size)
    assert held_out(A, clean, block).prediction_ok
    assert not held_out(A, clean + np.where(t > 5.0, 1.0, 0.0) * (block % 2), block).prediction_ok


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_non_finite_value_in_any_column_is_refused(tmp_path, value: str) -> None:
    from experiments.identification.logs import LogError, read_log

    rows = ["t,base_linear,base_angular,tau_r,tau_l,extra"] + [f"{i * 0.01},{i * 1e-3},0,1,1,0" for i in range(300)]
    rows[42] = rows[42].rsplit(",", 1)[0] + f",{value}"
    path = tmp_path / "log.csv"
    path.write_text("\n".join(rows))
    with pytest.raises(LogError, match=rf"log.csv: column 'extra', data row 42: '{value}' is NaN or infinite"):
        read_log(path)

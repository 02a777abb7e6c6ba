"""`mmlab reproduce --quick`: both protocols in report.json, every gap with its tested hypotheses."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from experiments.gap_hypotheses import in_band
from robot.params import load_params

CELL_KEYS = {"axis", "noise", "controller", "itae", "thesis_itae", "ratio", "settling_s", "tracking_settling_s",
             "thesis_settling_s", "peak_torque", "torque_limit", "explanation", "hypotheses", "explained_ratio"}


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> tuple[int, dict, str]:
    out = tmp_path_factory.mktemp("reproduce")
    code = main(["reproduce", "--quick", "--quiet", "--out", str(out)])
    return code, json.loads((out / "report.json").read_text()), (out / "report.md").read_text()


def test_reproduce_exits_0_and_prints_verdicts(report) -> None:
    code, data, md = report
    assert code == 0, data["physics_failures"]
    assert data["physics_failures"] == []
    assert any(v.startswith("thesis:") for v in data["verdicts"])
    assert "## Protocol `thesis`" in md and "## Protocol `fair`" in md and "t_s tracking" in md


def test_report_json_schema(report) -> None:
    _, data, md = report
    assert set(data["protocols"]) == {"thesis", "fair"}
    thesis, fair = data["protocols"]["thesis"]["cells"], data["protocols"]["fair"]["cells"]
    assert len(thesis) == 5 * 2 * 2 and len(fair) == 5 * 2 * 2 * 2
    for cell in (*thesis, *fair):
        assert set(cell) >= CELL_KEYS, CELL_KEYS - set(cell)
    assert {r["reading"] for r in data["readings"]} == {"difference_quotient", "position_only", "sampled", "robot"}
    assert "lab_protocol" in data
    if data["lab_protocol"] is None:
        assert data["lab_protocol_reason"]
    assert data["monte_carlo"] is None  # the reduced Monte-Carlo is not in a quick run, and says so
    assert "## Monte-Carlo over model errors (reduced)" in md and "Not in a quick run" in md


def test_every_fair_run_stays_within_its_actuator_limit(report) -> None:
    _, data, _ = report
    p = load_params()
    limits = {"waist": p.arm.torque_limits[0], "shoulder": p.arm.torque_limits[1], "elbow": p.arm.torque_limits[2],
              "base_linear": p.base.torque_limit, "base_angular": p.base.torque_limit}
    for cell in data["protocols"]["fair"]["cells"]:
        assert cell["torque_limit"] == limits[cell["axis"]]
        assert cell["peak_torque"] <= limits[cell["axis"]] * (1 + 1e-9)
    # the thesis's gains, unlimited, ask far more of the arm than it has
    peaks = [c["peak_torque"] / c["torque_limit"] for c in data["protocols"]["thesis"]["cells"]]
    assert max(peaks) > 100.0


def test_every_gap_has_its_hypotheses_and_an_honest_explanation(report) -> None:
    _, data, _ = report
    for protocol in ("thesis", "fair"):
        for cell in data["protocols"][protocol]["cells"]:
            if in_band(cell["ratio"]):
                assert cell["hypotheses"] == [] and cell["explained_ratio"] is None
                continue
            assert cell["hypotheses"], cell
            if cell["explained_ratio"] is None:
                assert cell["explanation"].startswith("unexplained")
            else:
                assert in_band(cell["explained_ratio"])
                assert cell["explained_ratio"] in [h["ratio"] for h in cell["hypotheses"]]


def test_thesis_pd_waist_gap_is_the_thesis_contradicting_itself(report) -> None:
    _, data, _ = report
    cell = next(c for c in data["protocols"]["thesis"]["cells"]
                if c["axis"] == "waist" and c["controller"] == "pd" and not c["noise"])
    names = [h["name"] for h in cell["hypotheses"]]
    assert any("inconsistent with itself" in n for n in names)
    assert any("printed formula" in n for n in names) and any("t = 0" in n for n in names)


def test_tables_csv_reads_back_as_numbers(report, tmp_path_factory) -> None:
    from tests.experiments.test_csv_numbers import numeric_columns

    (path,) = tmp_path_factory.getbasetemp().glob("reproduce[0-9]*/tables_3_5_3_6.csv")
    labels = {"protocol", "axis", "controller", "noise", "reference", "status"}  # noise: with or without (True/False)
    cols = numeric_columns(path.read_text(), labels=labels, optional={"thesis_itae", "ratio", "thesis_settling",
                                                                      "explained_ratio", "settling_time",
                                                                      "tracking_settling_time"})
    assert cols["itae"] and all(x >= 0.0 for x in cols["itae"]) and all(k > 0.0 for k in cols["kp"])

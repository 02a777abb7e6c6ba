"""`mmlab reproduce --quick`: both protocols in report.json, every reading judged on its class, every cell's status."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from experiments.gap_hypotheses import STATUSES, in_band, log_distance
from robot.params import load_params

CELL_KEYS = {"axis", "noise", "controller", "itae", "thesis_itae", "ratio", "settling_s", "tracking_settling_s",
             "thesis_settling_s", "peak_torque", "torque_limit", "explanation", "hypotheses", "explained_ratio", "status"}
HYPOTHESIS_KEYS = {"name", "class", "declared", "within_3x_before", "within_3x_after", "median_abs_log10_before",
                   "median_abs_log10_after", "passed"}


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


def test_every_reading_is_judged_on_its_class_by_the_fixed_criterion(report) -> None:
    _, data, _ = report
    assert data["hypotheses"]
    cells = {c["id"]: c for p in ("thesis", "fair") for c in data["protocols"][p]["cells"]}
    for h in data["hypotheses"]:
        assert set(h) >= HYPOTHESIS_KEYS and h["declared"] is True
        members = [c for c in cells.values() if h["name"] in [x["name"] for x in c["hypotheses"]]]
        assert len(members) == h["cells"] > 0
        before = sorted(log_distance(c["ratio"]) for c in members)
        after = sorted(log_distance(next(x["ratio"] for x in c["hypotheses"] if x["name"] == h["name"])) for c in members)
        assert h["within_3x_before"] == sum(in_band(c["ratio"]) for c in members)
        n = len(before)
        med = [(v[(n - 1) // 2] + v[n // 2]) / 2 for v in (before, after)]
        assert h["median_abs_log10_before"] == pytest.approx(med[0])
        passed = h["within_3x_after"] > h["within_3x_before"] and med[1] < med[0]
        assert h["passed"] is passed, h["name"]
        if h["class"].startswith("thesis protocol, every PD"):
            assert all(c["controller"] == "pd" for c in members)


def test_every_cell_has_one_status_backed_by_a_passed_reading_or_a_proof(report) -> None:
    _, data, _ = report
    passed = {h["name"] for h in data["hypotheses"] if h["passed"]}
    for protocol in ("thesis", "fair"):
        for cell in data["protocols"][protocol]["cells"]:
            assert cell["status"] in STATUSES
            assert (cell["status"] == "reproduced") == in_band(cell["ratio"])
            if cell["status"] == "explained":
                assert cell["hypothesis"] in passed
                ratio = next(h["ratio"] for h in cell["hypotheses"] if h["name"] == cell["hypothesis"])
                assert in_band(ratio) and ratio == cell["explained_ratio"]
                if protocol == "fair":
                    assert cell["hypothesis"].startswith("fair: ")  # only a run under the fair protocol
            else:
                assert "hypothesis" not in cell
            if cell["status"] == "thesis_inconsistent":
                assert cell["inconsistency"]
    counts = data["status_counts"]
    assert sum(counts["thesis"].values()) == 20 and sum(counts["fair"].values()) == 40


def test_noise_free_ctp_cells_carry_the_closed_form_itae(report) -> None:
    _, data, _ = report
    ctp = [c for c in data["protocols"]["thesis"]["cells"] if c["controller"] == "ctp" and not c["noise"]]
    assert len(ctp) == 5
    for cell in ctp:
        readings = cell["analytic_itae"]["readings"]
        as_written = readings["as written (exponential from 1 s, clock from 0)"]["itae"]
        assert cell["itae"] == pytest.approx(as_written, rel=0.2)  # the simulated run is that error equation
        if not any(in_band(v["ratio"]) for v in readings.values()):
            assert cell["status"] in ("thesis_inconsistent", "explained")
    linear = next(c for c in ctp if c["axis"] == "base_linear")
    assert "thesis in degrees" not in linear["analytic_itae"]["readings"]  # not a reading of the linear axis


def test_fair_cells_report_the_commanded_torque_saturation_and_chatter(report) -> None:
    _, data, _ = report
    for cell in data["protocols"]["fair"]["cells"]:
        assert cell["peak_commanded_torque"] >= cell["peak_torque"]
        assert 0.0 <= cell["saturated_fraction"] <= 1.0
        assert cell["chatter_hz"] >= 0.0
        if cell["saturated_fraction"] > 0.0:
            assert cell["peak_commanded_torque"] > cell["torque_limit"]


def test_an_unknown_reading_is_a_one_line_error_naming_the_field(capsys) -> None:
    assert main(["reproduce", "--quick", "--quiet", "--reading", "moon phase"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("error: --reading: unknown reading 'moon phase'")


def test_tables_csv_reads_back_as_numbers(report, tmp_path_factory) -> None:
    from tests.experiments.test_csv_numbers import numeric_columns

    (path,) = tmp_path_factory.getbasetemp().glob("reproduce[0-9]*/tables_3_5_3_6.csv")
    labels = {"protocol", "axis", "controller", "noise", "reference", "run_status", "status", "hypothesis"}  # noise: True/False
    cols = numeric_columns(path.read_text(), labels=labels, optional={"thesis_itae", "ratio", "thesis_settling",
                                                                      "explained_ratio", "settling_time",
                                                                      "tracking_settling_time"})
    assert cols["itae"] and all(x >= 0.0 for x in cols["itae"]) and all(k > 0.0 for k in cols["kp"])

"""Chapter 4 under the emulated Katana firmware: the rates reported are measured from timestamps.

The figures are recomputed here from the trace's own timestamps and the emulator's request log; a
configured rate that the loop did not hold must show (a constructed series with a skipped period).
"""

from __future__ import annotations

import numpy as np
import pytest

from experiments.firmware_study import PD_MATCH, arm_cells
from experiments.lab_protocol import measured_rates, rate_from_times, run_emulated
from experiments.lab_protocol_gaps import chapter4_summary, summary_markdown


def test_rate_from_times_is_periods_over_span() -> None:
    t = np.arange(0.0, 1.0, 0.04)  # 25 periods of 40 ms ...
    t = np.delete(t, 10)  # ... one skipped: 23 periods over 0.96 s
    got = rate_from_times(t)
    assert got is not None
    assert got["rate_hz"] == pytest.approx(23 / 0.96) and got["rate_hz"] < 25.0
    assert got["period_max_s"] == pytest.approx(0.08) and got["period_min_s"] == pytest.approx(0.04)
    assert rate_from_times([0.0]) is None


@pytest.fixture(scope="module")
def firmware_report():
    return run_emulated(repeats=1, arm_servo="firmware", duration=6.0, log=lambda _m: None)


def test_rates_are_measured_on_the_simulated_clock(firmware_report) -> None:
    rates = measured_rates(firmware_report)
    traces = [r.trace for r in firmware_report.runs if r.trace is not None]
    assert len(traces) == 2
    expected = np.mean([(tr.t.size - 1) / (tr.t[-1] - tr.t[0]) for tr in traces])
    assert rates["host_loop"]["rate_hz"] == pytest.approx(expected, rel=1e-12)
    assert rates["host_loop"]["period_max_s"] == pytest.approx(max(np.diff(tr.t).max() for tr in traces))
    # the Katana saw one target for motor 1 per control period, and its firmware ticked every 10 ms
    assert rates["katana_targets"]["rate_hz"] == pytest.approx(expected, rel=0.02)
    assert rates["katana_firmware"]["rate_hz"] == pytest.approx(100.0, rel=1e-6)
    summary = chapter4_summary(firmware_report)
    text = summary_markdown(summary)
    assert "emulated Katana servo: firmware" in text
    assert f"{rates['host_loop']['rate_hz']:.2f} Hz" in text


def test_arm_cells_status_and_pd_match(firmware_report) -> None:
    cells = arm_cells(firmware_report)
    for axis, row in cells["joints"].items():
        assert row["pd_over_ctp"] == pytest.approx(row["pd"] / row["ctp"])
        assert row["thesis_pd_over_ctp"] == pytest.approx({"waist": 7.8531 / 7.8021, "shoulder": 2.8098 / 2.7793,
                                                           "elbow": 3.9514 / 3.8800}[axis])
        for name in ("ctp", "pd"):
            inside = 1 / 3 <= row[f"{name}_ratio"] <= 3
            assert row[f"{name}_status"] == ("reproduced" if inside else "not_reproduced")
    assert cells["pd_matches_ctp"] == all(PD_MATCH[0] <= r["pd_over_ctp"] <= PD_MATCH[1] for r in cells["joints"].values())

"""The chapter-4 protocol on the slipping emulated base: the controllers read wheel odometry, the camera
sees the true pose, and the summary scores the "wheel slip" hypothesis beside the others."""

from __future__ import annotations

import math

from experiments.lab_protocol import LabReport, run_emulated
from experiments.lab_protocol_gaps import HYPOTHESES, chapter4_summary

OBJECT = (2.6, 0.3, 0.3)


def _end_gaps(report: LabReport) -> list[float]:
    """Distance (m) between where each run's odometry and the camera's true pose say the base ended."""
    return [math.dist(r.goal["camera_final_xy"], r.goal["final_xy"]) for r in report.runs if r.goal]


def test_the_odometry_misses_the_slide_only_on_the_slipping_base() -> None:
    kwargs = {"repeats": 1, "controllers": ("pd",), "object_xyz": OBJECT, "duration": 9.0, "log": lambda _: None}
    rigid = run_emulated(**kwargs)
    slip = run_emulated(**kwargs, base_model="slip")
    assert [r.status for r in rigid.runs + slip.runs] == ["finished", "finished"]
    assert max(_end_gaps(rigid)) < 2e-3  # nothing slides: the wheel odometry is the truth (up to one SIP's lag)
    assert min(_end_gaps(slip)) > 0.01  # the turns slid the base sideways by centimetres
    summary = chapter4_summary(rigid, {"wheel slip": slip})
    assert "wheel slip" in [h["name"] for h in summary["hypotheses"]]
    cell = next(c for c in summary["cells"] if (c["axis"], c["controller"]) == ("base_angular", "pd"))
    tried = {h["name"]: h["ratio"] for h in cell["hypotheses"]}
    assert tried["wheel slip"] == slip.average("pd", "base_angular")["itae"] / cell["thesis_itae"]
    assert next(h for h in HYPOTHESES if h.name == "wheel slip").run == {"base_model": "slip"}

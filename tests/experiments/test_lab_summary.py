"""Tables 4.1/4.2 against the thesis: ratios, the hypotheses of the gaps, the JSON shape.

Built from hand-made runs whose numbers are chosen here; the thesis's values are typed
in from its tables 4.1 and 4.2, not read from the code.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments.lab_protocol import LabReport, RunResult
from experiments.lab_protocol_gaps import HYPOTHESES, chapter4_summary, itae_from, summary_markdown

AXES = ("waist", "shoulder", "elbow", "base_linear", "base_angular")
THESIS = {("waist", "ctp_decoupled"): (7.8021, 17.6008), ("waist", "pd"): (7.8531, 17.1884),
          ("shoulder", "ctp_decoupled"): (2.7793, 10.8030), ("shoulder", "pd"): (2.8098, 10.7823),
          ("elbow", "ctp_decoupled"): (3.8800, 13.8637), ("elbow", "pd"): (3.9514, 13.7791),
          ("base_linear", "ctp_decoupled"): (4.49, 4.43), ("base_linear", "pd"): (6.3094, 4.9784),
          ("base_angular", "ctp_decoupled"): (11.6472, 1.4664), ("base_angular", "pd"): (50.0046, 3.9736)}


def _report(itae: dict[tuple[str, str], float], settling: float | None = 2.0) -> LabReport:
    """One finished run per controller with the given ITAE per (axis, controller), 1.0 elsewhere."""
    runs = [RunResult(ctrl, 0, "finished", {a: {"itae": itae.get((a, ctrl), 1.0), "settling_time": settling} for a in AXES})
            for ctrl in ("ctp_decoupled", "pd")]
    return LabReport(runs, ("ctp_decoupled", "pd"))


def _scaled(factor: float, only: set[tuple[str, str]] | None = None, rest: float = 1.0) -> LabReport:
    """Runs whose ITAE is ``factor`` times the thesis's in the cells ``only`` (all when None), ``rest`` elsewhere."""
    return _report({k: (factor * v[0] if only is None or k in only else rest) for k, v in THESIS.items()})


def test_readings_are_judged_on_their_whole_class_and_explain_only_when_they_pass() -> None:
    ours = {("waist", "ctp_decoupled"): 0.78, ("waist", "pd"): 7.0, ("elbow", "pd"): 100.0}
    variants = {
        # closes the waist CTP gap (3.9 / 7.8 = 0.5) but throws every other cell far off: fails its class
        "servo profile off": _scaled(0.5, {("waist", "ctp_decoupled")}, rest=1000.0),
        # every cell at 1.5x the thesis: all 10 within 3x, median |log10| 0.18: passes
        "run length": _scaled(1.5),
        # base cells exactly the thesis's: judged on the 4 base cells only
        "wheel slip": _scaled(1.0, {k for k in THESIS if k[0].startswith("base")}),
    }
    summary = json.loads(json.dumps(chapter4_summary(_report(ours), variants)))  # JSON-able as it is
    cells = {(c["axis"], c["controller"]): c for c in summary["cells"]}
    assert set(cells) == set(THESIS)
    for key, cell in cells.items():
        assert set(cell) >= {"axis", "controller", "itae", "thesis_itae", "ratio", "settling_s", "thesis_settling_s",
                             "explanation", "hypotheses", "explained_ratio", "status"}
        assert cell["thesis_itae"] == THESIS[key][0] and cell["thesis_settling_s"] == THESIS[key][1]
        assert cell["ratio"] == pytest.approx(cell["itae"] / THESIS[key][0])
    judged = {h["name"]: h for h in summary["hypotheses"]}
    servo, length, slip = judged["servo profile off"], judged["run length"], judged["wheel slip"]
    # before: within 3x are waist PD (7.0/7.85), shoulder CTP (1/2.78) and shoulder PD (1/2.81)
    assert (servo["cells"], servo["within_3x_before"], servo["within_3x_after"]) == (10, 3, 1)
    assert servo["passed"] is False
    assert (length["within_3x_after"], length["passed"]) == (10, True)
    assert length["median_abs_log10_after"] == pytest.approx(np.log10(1.5))
    assert (slip["cells"], slip["class"], slip["within_3x_before"], slip["within_3x_after"]) == (4, "chapter 4, base cells", 0, 4)
    assert all(h["declared"] for h in summary["hypotheses"])
    waist = cells[("waist", "ctp_decoupled")]
    assert waist["status"] == "explained" and waist["hypothesis"] == "run length"  # not the failed reading, though nearer
    assert waist["explained_ratio"] == pytest.approx(1.5)
    assert cells[("waist", "pd")]["status"] == "reproduced" and "hypothesis" not in cells[("waist", "pd")]
    base = cells[("base_angular", "pd")]
    assert base["hypothesis"] == "run length"  # both passed; the first declared explains
    assert "wheel slip" not in [h["name"] for h in cells[("elbow", "pd")]["hypotheses"]]  # not in its class
    assert summary["status_counts"] == {"reproduced": 3, "explained": 7, "thesis_inconsistent": 0, "not_reproduced": 0}
    # PD/CTP per axis, ours and the thesis's
    assert summary["tables"]["4.1"]["waist"]["pd_over_ctp"] == pytest.approx(7.0 / 0.78)
    assert summary["tables"]["4.2"]["base_angular"]["thesis_pd_over_ctp"] == pytest.approx(50.0046 / 11.6472)
    text = summary_markdown(summary)
    assert "0.78 / 7.8 = 0.1" in text and "| servo profile off | run |" in text and "| no |" in text


def test_without_a_passing_reading_a_gap_stays_not_reproduced() -> None:
    summary = chapter4_summary(_report({("elbow", "pd"): 100.0}), {"run length": _scaled(1000.0)})
    cell = next(c for c in summary["cells"] if (c["axis"], c["controller"]) == ("elbow", "pd"))
    assert cell["status"] == "not_reproduced" and cell["explained_ratio"] is None
    assert summary["hypotheses"][0]["passed"] is False


def test_a_controller_that_never_finished_is_not_explained_away() -> None:
    report = LabReport([RunResult("ctp_decoupled", 0, "faulted"), RunResult("pd", 0, "faulted")], ("ctp_decoupled", "pd"))
    summary = chapter4_summary(report, {})
    for cell in summary["cells"]:
        assert cell["itae"] is None and cell["ratio"] is None
        assert cell["status"] == "not_reproduced"
    assert {h.name for h in HYPOTHESES} >= {"run length", "wheel slip"}


def test_itae_from_another_time_origin_against_the_closed_form() -> None:
    """A constant error E over [0, T]: counted from o < 0, ITAE = E ((T - o)^2 - o^2) / 2; from o > 0, E (T - o)^2 / 2."""
    t = np.linspace(0.0, 10.0, 1001)
    e = np.full_like(t, -0.1)
    assert itae_from(t, e, 0.0) == pytest.approx(0.1 * 100 / 2)
    assert itae_from(t, e, -5.0) == pytest.approx(0.1 * (15.0**2 - 5.0**2) / 2)
    assert itae_from(t, e, 2.0) == pytest.approx(0.1 * 8.0**2 / 2)

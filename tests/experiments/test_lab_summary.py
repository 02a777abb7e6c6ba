"""Tables 4.1/4.2 against the thesis: ratios, the hypotheses of the gaps, the JSON shape.

Built from hand-made runs whose numbers are chosen here; the thesis's values are typed
in from its tables 4.1 and 4.2, not read from the code.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments.lab_protocol import HYPOTHESES, LabReport, RunResult, chapter4_summary, itae_from, summary_markdown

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


def test_every_cell_has_its_ratio_and_the_gaps_their_tested_causes() -> None:
    ours = {("waist", "ctp_decoupled"): 0.78, ("waist", "pd"): 7.0, ("elbow", "pd"): 100.0}
    variants = {  # the waist CTP gap closed best by the run length, the elbow PD gap by nothing
        "servo profile off": _report({("waist", "ctp_decoupled"): 3.9, ("elbow", "pd"): 40.0}),
        "run length": _report({("waist", "ctp_decoupled"): 7.0, ("elbow", "pd"): 20.0}),
    }
    summary = json.loads(json.dumps(chapter4_summary(_report(ours), variants)))  # JSON-able as it is
    cells = {(c["axis"], c["controller"]): c for c in summary["cells"]}
    assert set(cells) == set(THESIS)
    for key, cell in cells.items():
        assert set(cell) >= {"axis", "controller", "itae", "thesis_itae", "ratio", "settling_s", "thesis_settling_s",
                             "explanation", "hypotheses", "explained_ratio"}
        assert cell["thesis_itae"] == THESIS[key][0] and cell["thesis_settling_s"] == THESIS[key][1]
        assert cell["ratio"] == pytest.approx(cell["itae"] / THESIS[key][0])
        assert cell["settling_s"] == 2.0
    waist = cells[("waist", "ctp_decoupled")]
    assert waist["ratio"] == pytest.approx(0.78 / 7.8021)
    assert [h["name"] for h in waist["hypotheses"]] == ["servo profile off", "run length"]  # the ones run
    assert waist["hypotheses"][0]["ratio"] == pytest.approx(3.9 / 7.8021)
    assert waist["explained_ratio"] == pytest.approx(7.0 / 7.8021)  # the nearer to 1 of the two inside [1/3, 3]
    assert waist["explanation"].startswith("run length")
    inside = cells[("waist", "pd")]  # 7.0 / 7.8531: within 3x, no cause needed
    assert inside["hypotheses"] == [] and inside["explained_ratio"] is None
    elbow = cells[("elbow", "pd")]  # 100 / 3.95 = 25; 40 and 20 leave it over 3x
    assert elbow["explained_ratio"] is None and elbow["explanation"].startswith("unexplained")
    assert [h["ratio"] for h in elbow["hypotheses"]] == pytest.approx([40.0 / 3.9514, 20.0 / 3.9514])
    # PD/CTP per axis, ours and the thesis's
    assert summary["tables"]["4.1"]["waist"]["pd_over_ctp"] == pytest.approx(7.0 / 0.78)
    assert summary["tables"]["4.2"]["base_angular"]["thesis_pd_over_ctp"] == pytest.approx(50.0046 / 11.6472)
    assert {h["name"] for h in summary["hypotheses"]} == {h.name for h in HYPOTHESES}
    text = summary_markdown(summary)
    assert "0.78 / 7.8 = 0.1" in text and "unexplained" in text


def test_a_controller_that_never_finished_is_not_explained_away() -> None:
    report = LabReport([RunResult("ctp_decoupled", 0, "faulted"), RunResult("pd", 0, "faulted")], ("ctp_decoupled", "pd"))
    summary = chapter4_summary(report, {})
    for cell in summary["cells"]:
        assert cell["itae"] is None and cell["ratio"] is None
        assert cell["explanation"].startswith("unexplained")


def test_itae_from_another_time_origin_against_the_closed_form() -> None:
    """A constant error E over [0, T]: counted from o < 0, ITAE = E ((T - o)^2 - o^2) / 2; from o > 0, E (T - o)^2 / 2."""
    t = np.linspace(0.0, 10.0, 1001)
    e = np.full_like(t, -0.1)
    assert itae_from(t, e, 0.0) == pytest.approx(0.1 * 100 / 2)
    assert itae_from(t, e, -5.0) == pytest.approx(0.1 * (15.0**2 - 5.0**2) / 2)
    assert itae_from(t, e, 2.0) == pytest.approx(0.1 * 8.0**2 / 2)

"""Guided labs: shipped files validate, instructors add labs over REST with errors naming the field,
a step's setup reaches the session, its check judges the latest run and a pass is recorded with the
session in the run store's file."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.lab.labs import LabBook, LabError, StepCheck, evaluate, parse_lab, shipped_labs
from tests.app.test_api import INSTRUCTOR, lab, new_session


def test_the_shipped_labs_cover_the_thesis() -> None:
    labs = shipped_labs()
    assert sorted(labs) == ["model-error-and-wholebody", "pd-vs-ctp", "trust-the-model", "tune-pd-by-itae",
                            "write-the-control-law"]
    assert [s.setup.test for s in labs["trust-the-model"].steps] == ["v1_arm_vertical", "v4_base_forward",
                                                                     "v6_base_turn", "v9_mm_push_base"]


@pytest.mark.parametrize(("patch", "field"), [
    ({"steps": []}, "steps"),
    ({"steps": [{"title": "a", "text": "b", "check": {"kind": "metric", "axis": "knee", "metric": "itae",
                                                      "at_most": 1}}]}, "steps.0.check"),
    ({"steps": [{"title": "a", "text": "b", "setup": {"test": "v99"}, "check": {"kind": "finished"}}]}, "steps.0.setup"),
    ({"steps": [{"title": "a", "text": "b", "check": {"kind": "finished", "tolerence": 1}}]}, "steps.0.check.tolerence"),
])
def test_a_bad_lab_is_refused_naming_the_field(patch: dict, field: str) -> None:
    with pytest.raises(LabError) as info:
        parse_lab({"name": "x", "title": "X", **patch})
    assert str(info.value).startswith(field), str(info.value)


def test_checks_compare_the_runs_own_numbers() -> None:
    check = StepCheck(kind="metric", axis="shoulder", metric="itae", at_most=1.5, tolerance=0.05, controller="pd")
    run = {"status": "finished", "controller": "pd", "metrics": {"shoulder": {"itae": 1.52}}}
    assert evaluate(check, run)[0]
    assert not evaluate(check, {**run, "metrics": {"shoulder": {"itae": 1.56}}})[0]
    assert "ctp" in evaluate(check, {**run, "controller": "ctp_decoupled"})[1]
    assert not evaluate(check, {**run, "status": "interrupted"})[0] and not evaluate(check, None)[0]


def test_labs_over_rest_and_a_finished_step_recorded(tmp_path: Path) -> None:
    with lab(tmp_path, console=False) as client:
        assert len(client.get("/labs").json()) == 5
        body = {"title": "Mine", "steps": [{"title": "Run PD", "text": "Press Run.",
                                            "check": {"kind": "finished", "controller": "pd"}}]}
        assert client.put("/labs/mine", json=body).status_code == 401
        bad = client.put("/labs/mine", json={**body, "steps": [{"title": "t", "text": "x", "check": {"kind": "metric"}}]},
                         headers=INSTRUCTOR)
        assert bad.status_code == 422 and "steps.0.check" in bad.json()["detail"]
        assert client.put("/labs/mine", json=body, headers=INSTRUCTOR).json() == {"name": "mine", "steps": 1,
                                                                                   "replaced": False}
        assert client.get("/labs/mine").json()["steps"][0]["title"] == "Run PD"

        sid, h = new_session(client)
        view = client.post(f"/sessions/{sid}/labs/trust-the-model/steps/1/setup", headers=h).json()
        assert view["test"] == "v1_arm_vertical" and view["status"] == "running"
        early = client.post(f"/sessions/{sid}/labs/trust-the-model/steps/1/check", headers=h).json()
        assert early["passed"] is False and "no finished run" in early["why"]
        client.post(f"/sessions/{sid}/advance", json={"seconds": 300.0}, headers=h)
        done = client.post(f"/sessions/{sid}/labs/trust-the-model/steps/1/check", headers=h).json()
        assert done["passed"] is True and done["recorded"] is True
        assert "terminal" not in done["why"] and "(at most 1e-06) ✓" in done["why"]  # v1's numbers beside the verdict
        other = client.post(f"/sessions/{sid}/labs/trust-the-model/steps/2/check", headers=h).json()
        assert other["passed"] is False and "not this step's" in other["why"] and "Both wheels" in other["why"]
        by_title = client.get("/labs/Lab 1 · Trust the model: the thesis's checks (2.3)").json()
        assert by_title["name"] == "trust-the-model" == client.get("/labs/lab 1").json()["name"]
        missing = client.get("/labs/Lab 9")
        assert missing.status_code == 404 and missing.json()["detail"].startswith("lab: no lab 'Lab 9'")
        steps = client.get(f"/sessions/{sid}/labs", headers=h).json()
        run_id = client.get(f"/sessions/{sid}", headers=h).json()["results"][-1]["run_id"]
        assert [(s["lab"], s["step"], s["run_id"]) for s in steps] == [("trust-the-model", 1, run_id)]
        assert client.post(f"/sessions/{sid}/labs/trust-the-model/steps/9/check", headers=h).status_code == 404
        db = client.app.state.store.path
    assert LabBook(db).finished_steps(sid)[0]["run_id"] == run_id  # in the run store's file, after a restart
    assert LabBook(db).get("mine") is not None

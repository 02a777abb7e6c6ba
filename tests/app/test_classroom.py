"""The instructor's class view over REST: every session listed, pushes reach every session, freeze is
kept, results export as CSV with units; all behind the instructor token."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from tests.app.test_api import INSTRUCTOR, lab, new_session


def test_class_overview_push_freeze_and_export(tmp_path: Path) -> None:
    with lab(tmp_path, console=False) as client:
        ids = [new_session(client) for _ in range(3)]
        assert client.get("/class").status_code == 401
        assert client.get("/class", headers=ids[0][1]).status_code in (401, 403)
        view = client.get("/class", headers=INSTRUCTOR).json()
        assert sorted(s["id"] for s in view["sessions"]) == sorted(i for i, _ in ids) and view["frozen"] is False
        assert all(s["status"] == "ready" and s["latest"] is None for s in view["sessions"])

        pushed = client.post("/class/push", json={"test": "v4_base_forward"}, headers=INSTRUCTOR).json()
        assert sorted(pushed["sessions"]) == sorted(i for i, _ in ids) and not pushed["refused"]
        assert {s["test"] for s in client.get("/class", headers=INSTRUCTOR).json()["sessions"]} == {"v4_base_forward"}
        sid, h = ids[0]
        client.post(f"/sessions/{sid}/advance", json={"seconds": 300.0}, headers=h)
        row = next(s for s in client.get("/class", headers=INSTRUCTOR).json()["sessions"] if s["id"] == sid)
        assert row["latest"]["name"] == "v4_base_forward" and row["latest"]["passed"] is True

        bad = client.post("/class/push", json={"lab": "trust-the-model", "test": "v1_arm_vertical"}, headers=INSTRUCTOR)
        assert bad.status_code == 422 and "lab" in bad.json()["detail"]
        assert client.post("/class/push", json={"lab": "nope"}, headers=INSTRUCTOR).status_code == 404
        assert client.post("/class/push", json={"lab": "trust-the-model"}, headers=INSTRUCTOR).status_code == 200
        assert client.post("/class/freeze", json={"frozen": True}, headers=INSTRUCTOR).json()["frozen"] is True
        view = client.get("/class", headers=INSTRUCTOR).json()
        assert view["frozen"] is True and view["lab"] == "trust-the-model" and view["lab_push"] == 1

        text = client.get("/class/results.csv", headers=INSTRUCTOR).text
        rows = list(csv.DictReader(io.StringIO(text)))
        assert "itae [rad·s² (m·s² base linear)]" in rows[0] and "settling_time [s]" in rows[0]
        assert {r["session"] for r in rows} == {sid} and {r["check_passed"] for r in rows} == {"pass"}
        for r in rows:  # numbers, not NumPy reprs (tests/experiments/test_csv_numbers.py reads the other CSVs)
            itae = r["itae [rad·s² (m·s² base linear)]"]  # empty for an open-loop check (no reference)
            assert (itae == "" if r["controller"] == "none" else float(itae) >= 0.0) and float(r["run"]) >= 1
            assert r["settling_time [s]"] == "" or float(r["settling_time [s]"]) >= 0.0
        assert client.get("/class/results.csv").status_code == 401
        assert "Class view" in client.get("/class/view").text


def test_the_export_reads_the_store_with_names_lab_steps_and_the_open_loop_rule(tmp_path: Path) -> None:
    with lab(tmp_path, console=False) as client:
        sid, h = new_session(client)
        other, h2 = new_session(client)
        assert client.put(f"/sessions/{sid}/name", json={"name": "  Ada   L "}, headers=h).json()["name"] == "Ada L"
        for bad in ("", "   ", "x" * 61, "bell\x07"):
            r = client.put(f"/sessions/{sid}/name", json={"name": bad}, headers=h)
            assert r.status_code == 422 and r.json()["detail"].startswith("name:"), (bad, r.text)
        assert client.put(f"/sessions/{sid}/name", json={"name": "Eve"}, headers=h2).status_code in (401, 403)
        view = client.get("/class", headers=INSTRUCTOR).json()
        assert {s["id"]: s["student"] for s in view["sessions"]} == {sid: "Ada L", other: ""}

        client.post(f"/sessions/{sid}/labs/Lab 2/steps/1/setup", headers=h)  # by the title's lead
        client.post(f"/sessions/{sid}/advance", json={"seconds": 21.0}, headers=h)
        assert client.post(f"/sessions/{sid}/labs/tune-pd-by-itae/steps/1/check", headers=h).json()["passed"]
        client.post(f"/sessions/{sid}/tests/v1_arm_vertical", headers=h)
        client.post(f"/sessions/{sid}/advance", json={"seconds": 31.0}, headers=h)
        assert client.delete(f"/sessions/{sid}", headers=h).status_code in (200, 204)  # the tab closed
        assert client.put(f"/class/names/{sid}", json={"name": "Ada Lovelace"}, headers=INSTRUCTOR).status_code == 200
        assert client.put(f"/class/names/{sid}", json={"name": "Ada"}, headers=h2).status_code in (401, 403)

        rows = list(csv.DictReader(io.StringIO(client.get("/class/results.csv", headers=INSTRUCTOR).text)))
        mine = [r for r in rows if r["session"] == sid]
        assert mine and {r["student"] for r in mine} == {"Ada Lovelace"}  # a closed session's runs, named
        pd = [r for r in mine if r["controller"] == "pd"]
        assert {(r["lab"], r["step"]) for r in pd} == {("tune-pd-by-itae", "1")} and len(pd) == 5  # one row per axis
        shoulder = next(r for r in pd if r["axis"] == "shoulder")
        assert 9.0 < float(shoulder["itae [rad·s² (m·s² base linear)]"]) < 10.0  # the step's "about 9.6"
        v1 = [r for r in mine if r["controller"] == "none"]
        assert v1 and {r["check_passed"] for r in v1} == {"pass"} and {r["lab"] for r in v1} == {"tune-pd-by-itae"}
        assert all(r["itae [rad·s² (m·s² base linear)]"] == "" and r["note"] == "open loop: no reference" for r in v1)

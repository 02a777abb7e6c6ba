"""A stored validation run carries its verdict: ``GET /runs/{id}`` says whether the check passed."""

from __future__ import annotations

from pathlib import Path

from tests.app.support.scenarios import SHORT_ARM
from tests.app.test_api import lab, new_session


def test_a_stored_check_shows_pass_or_fail_and_a_plain_run_none(tmp_path: Path) -> None:
    with lab(tmp_path, console=False) as client:
        sid, h = new_session(client, {"test": "v1_arm_vertical"})
        view = client.post(f"/sessions/{sid}/advance", json={"seconds": 300.0}, headers=h).json()
        assert view["status"] == "finished", view
        result = view["results"][-1]
        run = client.get(f"/runs/{result['run_id']}").json()
        assert run["check"]["name"] == "v1_arm_vertical"
        assert run["check"]["passed"] is result["test"]["passed"] is True  # the arm falls as the thesis's does
        assert run["check"]["numbers"] and run["check"]["checks"]
        sid2, h2 = new_session(client, {"scenario": SHORT_ARM})
        plain = client.post(f"/sessions/{sid2}/advance", json={"seconds": 5.0}, headers=h2).json()["results"][-1]
        assert client.get(f"/runs/{plain['run_id']}").json()["check"] is None

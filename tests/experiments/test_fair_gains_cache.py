"""The shipped fair-gain cache is valid for the shipped code, and nothing is written into the source tree."""

from __future__ import annotations

import json
from pathlib import Path

from experiments import fair_protocol as fair


def test_every_shipped_entry_matches_todays_spec_and_robot() -> None:
    """Recompute every key: a change of a tuning spec, the tuner's criterion or the robot's numbers makes the
    shipped file stale, and `mmlab reproduce` would retune (run ``python -m experiments.fair_protocol --ship``)."""
    shipped = json.loads(fair.GAINS_FILE.read_text())
    robot = fair.params_fingerprint()
    stale = [fair.gains_key(*cell) for cell in fair.cell_keys()
             if not fair.valid_entry(shipped.get(fair.gains_key(*cell)), fair.tuning_spec(*cell), robot)]
    assert stale == []
    assert set(shipped) == {fair.gains_key(*cell) for cell in fair.cell_keys()}


def test_a_stale_entry_is_detected() -> None:
    shipped = json.loads(fair.GAINS_FILE.read_text())
    key = fair.gains_key("shoulder", "pd", "exponential", False)
    entry = {**shipped[key], "spec": {**shipped[key]["spec"], "command_bound": 3.0}}
    assert not fair.valid_entry(entry, fair.tuning_spec("shoulder", "pd", "exponential", False), fair.params_fingerprint())


def test_retuned_cells_go_to_the_user_cache_not_the_shipped_file(tmp_path: Path, monkeypatch) -> None:
    shipped = json.loads(fair.GAINS_FILE.read_text())
    key = fair.gains_key("waist", "pd", "min_jerk", False)
    stale = dict(shipped)
    stale[key] = {**shipped[key], "params": "another robot"}
    ship_copy = tmp_path / "shipped.json"
    ship_copy.write_text(json.dumps(stale))
    before = ship_copy.read_text()
    monkeypatch.setenv("MMLAB_CACHE_DIR", str(tmp_path / "cache"))
    tuned = []
    gains = fair.fair_gains(progress=tuned.append, shipped=ship_copy)
    assert tuned == [f"tuning {key}"]  # only the stale cell
    assert ship_copy.read_text() == before
    cached = json.loads((tmp_path / "cache" / "fair_gains.json").read_text())
    assert cached[key]["kp"] == gains[key]["kp"] == shipped[key]["kp"]  # the same tuning gives the same gains
    assert fair.user_cache_file() == tmp_path / "cache" / "fair_gains.json"

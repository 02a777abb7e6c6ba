"""A headless job's samples go to files as it runs and then into the store: the stored run is the same,
sample for sample, as the in-memory record packed at once, across block and read boundaries."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.lab import spill
from app.lab.budget import Deadline
from app.lab.jobs import RunOverBudgetError, run_headless, run_headless_stored
from app.lab.session import default_scenario
from app.lab.store import _ARRAYS, RunStore
from sim.scenario import Scenario


def _scenario(duration: float, model: str = "mobile_manipulator") -> Scenario:
    base = default_scenario().model_dump()
    if model != "mobile_manipulator":
        base = {"name": "arm", "model": model, "timing": {}}
    return Scenario.model_validate({**base, "timing": {"duration": duration, "rate_hz": 1000.0}})


@pytest.mark.parametrize("model", ["mobile_manipulator", "arm"])
def test_a_spilled_run_is_stored_as_the_in_memory_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, model: str) -> None:
    monkeypatch.setattr(spill, "BLOCK_ROWS", 1000)
    monkeypatch.setattr(spill, "READ_ROWS", 777)  # reads that straddle the written blocks
    store = RunStore(tmp_path / "runs.db")
    scenario = _scenario(4.0, model)
    result = run_headless_stored(store, scenario)
    trace = run_headless(scenario)
    stored, expected = store.trace(result["run_id"]), store.trace(store.add(trace))
    assert stored is not None and expected is not None and stored.t.size == 4001
    for name in (*_ARRAYS, "commanded"):
        a, b = getattr(stored, name), getattr(expected, name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert a.shape == b.shape and np.array_equal(a, b), name
    if model == "arm":
        assert not stored.base_xy.any()  # no base: zeros, as the in-memory record gives
    metrics = trace.metrics()
    assert result["metrics"] == {**metrics, "wall_time": result["metrics"]["wall_time"]}
    assert result["status"] == trace.status == "finished"
    with store.open_trace(result["run_id"]) as streamed:  # the CSV download's reader
        assert sum(b["t"].shape[0] for b in streamed.blocks(rows=1500)) == 4001
    assert not list(tmp_path.glob("mmlab-run-*"))  # the spill folder is gone


def test_a_spilled_run_over_budget_keeps_the_run_so_far(tmp_path: Path) -> None:
    store = RunStore(tmp_path / "runs.db")
    with pytest.raises(RunOverBudgetError) as err:
        run_headless_stored(store, _scenario(600.0), deadline=Deadline(0.05))
    result = err.value.result
    assert result is not None and result["status"] == "cancelled"
    kept = store.trace(result["run_id"])
    assert kept is not None and 0 < kept.t.size < 600_001 and kept.t[-1] == pytest.approx((kept.t.size - 1) * 1e-3)
    assert not list(tmp_path.glob("mmlab-run-*"))

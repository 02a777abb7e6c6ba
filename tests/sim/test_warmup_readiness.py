"""A run that needs an entry point a warm-up is still compiling waits for it, and goes on once it is ready;
with no warm-up under way nothing waits."""

from __future__ import annotations

import threading

from sim.kernel import readiness
from sim.scenario import Scenario
from sim.simulation import run_scenario
from sim.warmup import ORDER, entry_points


def _arm_run() -> Scenario:
    return Scenario.model_validate({"name": "gate", "model": "arm", "timing": {"duration": 0.01}})


def test_a_run_waits_for_its_entry_point_and_goes_on_when_it_is_ready() -> None:
    readiness.begin([readiness.DISCRETE])
    results: list[object] = []
    worker = threading.Thread(target=lambda: results.append(run_scenario(_arm_run())), daemon=True)
    try:
        worker.start()
        worker.join(0.5)
        assert worker.is_alive() and not results, "the run went on while its entry point was pending"
        assert readiness.pending() == [readiness.DISCRETE]
    finally:
        readiness.mark_ready(readiness.DISCRETE)
    worker.join(120.0)
    assert not worker.is_alive() and len(results) == 1
    assert readiness.pending() == []


def test_nothing_waits_without_a_warmup_and_other_entry_points_do_not_block() -> None:
    readiness.begin([readiness.CONTINUOUS_ROS2])
    try:
        assert readiness.wait_until_ready(readiness.DISCRETE, timeout=0.0)
        assert not readiness.wait_until_ready(readiness.CONTINUOUS_ROS2, timeout=0.0)
        trace = run_scenario(_arm_run())  # discrete: not pending, runs at once
        assert len(trace.t) == 11
    finally:
        readiness.mark_ready(readiness.CONTINUOUS_ROS2)


def test_the_warmup_covers_every_entry_point_once_with_the_default_run_first() -> None:
    assert list(entry_points()) == list(ORDER)
    assert len(set(ORDER)) == len(ORDER) == 7
    assert ORDER[0] == readiness.DISCRETE == Scenario.model_validate({"name": "d", "model": "arm"}).timing.control


def test_the_warmup_in_worker_processes_readies_every_entry_point_and_reports_each() -> None:
    from sim.warmup import PARTS, Warmup

    lines: list[str] = []
    seconds = Warmup(lines.append, workers=2).start().join(600.0)
    assert sorted(seconds) == sorted(ORDER)
    assert readiness.pending() == []
    for name in (*PARTS, *ORDER):
        assert any(line.startswith(name) for line in lines), (name, lines)
    assert f"{len(ORDER)}/{len(ORDER)}" in lines[-1]

"""Torque limits have one source, the params file: no study carries a fallback constant, and each study's
limits equal the file's."""

from __future__ import annotations

import re
from pathlib import Path

from robot.params import load_params

ROOT = Path(__file__).resolve().parents[1]
FALLBACK = re.compile(r"(DEFAULT|FALLBACK)\w*_?(ACTUATOR|TORQUE)\w*LIMIT"
                      r"|limit\w*\W*(=|:).*\"tau_?[rl1-3]\"\s*:\s*\d+(\.\d*)?\s*[,}]", re.IGNORECASE)
"""A named default limit, or limits given as literal numbers per actuator (the old 10/10/8/8/4 N*m);
open-loop torques (``open_loop_torques={"tau_r": 1.5}``) are not limits."""


def _sources() -> list[Path]:
    return [p for d in ("robot", "sim", "experiments", "app") for p in (ROOT / d).rglob("*.py")]


def test_no_fallback_limit_constants_in_the_tree() -> None:
    hits = [f"{p.relative_to(ROOT)}:{i}: {line.strip()}" for p in _sources()
            for i, line in enumerate(p.read_text().splitlines(), 1) if FALLBACK.search(line)]
    assert hits == []


def test_the_grep_finds_the_old_fallback() -> None:
    """The pattern must catch what it is meant to catch."""
    assert FALLBACK.search('DEFAULT_ACTUATOR_LIMITS = {"tau_r": 10.0, "tau_l": 10.0}')
    assert FALLBACK.search('limits = {"tau1": 8.0, "tau2": 8}')
    assert FALLBACK.search('"torque_limits": {"tau_r": 10.0, "tau_l": 10.0},')
    assert not FALLBACK.search('open_loop_torques={"tau_r": 1.5, "tau_l": 0.5}')
    assert not FALLBACK.search('limits = robot_torque_limits("mobile_manipulator")')


def _file_limits() -> dict[str, float]:
    p = load_params()
    return {"tau_r": p.base.torque_limit, "tau_l": p.base.torque_limit,
            **dict(zip(("tau1", "tau2", "tau3"), p.arm.torque_limits, strict=True))}


def test_every_study_saturates_at_the_file_limits() -> None:
    from experiments import fair_protocol, robustness
    from robot.model.axes import ACTUATORS
    from sim.build import controller_arrays, plant_model_and_tree, robot_torque_limits
    from sim.scenario import Scenario

    def build_arrays_for(dump: dict) -> dict[str, float]:
        sc = Scenario.model_validate(dump)
        _, tree = plant_model_and_tree(sc)
        return dict(zip(ACTUATORS[sc.model], (float(u) for u in controller_arrays(sc, tree).u_max), strict=True))

    assert robot_torque_limits("mobile_manipulator") == _file_limits()
    studies = {"monte_carlo": robustness.scenario_for("coupled", "ctp_wholebody", {}, seed=0),
               "fair": fair_protocol.fair_scenario("shoulder", "pd", "exponential", True, 10.0, 1.0).model_dump(mode="json")}
    for name, dump in studies.items():
        limits = build_arrays_for(dump)
        want = {a: v for a, v in _file_limits().items() if a in limits}
        assert limits == want, name

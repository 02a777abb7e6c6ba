"""The console's "Identify model" folder driven through its handles, on a real viser server and client, with
the session in this process and over a pipe (a console process): a stored run of the session identified,
its table shown, and the identified model made the session's CTP model.

The truth is the params file's annex A.1 numbers (m2 0.633 kg, m3 1.300 kg), typed here."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from app.console.identify_panel import ALL_RUNS, FOLDER_TITLE, NO_RUNS, IdentifyPanel
from app.console.tabs import ClientState
from app.lab.session_manager import SessionManager
from experiments.shipped_scenarios import load_named, scenario_names
from tests.app.support.console_tab import MODES, console_tab
from tests.app.support.polling import wait_for
from tests.app.test_console import click

M2, M3 = 0.633, 1.300


@pytest.fixture(params=MODES)
def tab(request: pytest.FixtureRequest, tmp_path: Any) -> Iterator[tuple[ClientState, SessionManager]]:
    """A tab of the console on the session manager, or on its stand-in over a pipe (a console process)."""
    with console_tab(request.param, tmp_path, lambda state: state.gui.identify.wait(60.0)) as tab:
        yield tab


def excitation_run(manager: SessionManager, session_id: str, duration: float = 8.0) -> str:
    """Finish a shortened identify_arm_excitation run in the session (stored in the run store); its run id."""
    live = manager.get(session_id)
    sc = load_named("identify_arm_excitation")
    live.load(sc.model_copy(update={"timing": sc.timing.model_copy(update={"duration": duration})}))
    live.advance_now(duration + 0.01)
    return wait_for(lambda: live.results and live.results[-1].get("run_id"), what="stored run")


def test_identify_a_stored_run_and_use_it_as_the_ctp_model(tab: tuple[ClientState, SessionManager]) -> None:
    state, manager = tab
    gui, session = state.gui, state.session
    panel: IdentifyPanel = gui.identify
    assert panel.folder.label == FOLDER_TITLE
    assert panel.runs.value == NO_RUNS and panel.use.disabled
    click(panel.start)  # nothing stored yet: refused, naming the field
    assert "runs:" in gui.message_md.content and not panel.running
    run_id = excitation_run(manager, session.id)
    click(panel.refresh_runs)
    assert ALL_RUNS in panel.runs.options and any(run_id in o for o in panel.runs.options)
    click(panel.runs, next(o for o in panel.runs.options if run_id in o))
    click(panel.start)
    assert "Identification started" in gui.message_md.content
    assert panel.wait(60.0), "the identification did not finish"
    assert panel.error is None, panel.error
    est = {p["name"]: p for p in panel.result["identification"]["parameters"]}
    assert abs(est["arm.m2"]["value"] - M2) / M2 < 0.05 and abs(est["arm.m3"]["value"] - M3) / M3 < 0.05
    table = panel.table_md.content
    assert panel.table_md.visible and "| arm.m2 |" in table and "not identifiable" in table  # arm.m1: on its axis
    assert "condition number" in table and not panel.use.disabled
    assert session.scenario.controller.model_params == {}
    said = panel.diagnostics_md.content  # absent diagnostics said as such, never taken as passed
    assert panel.diagnostics_md.visible and any(w in said for w in ("No diagnostics available", "Diagnostics passed"))
    click(panel.use)  # first what it changes, nothing applied yet
    assert session.scenario.controller.model_params == {} and panel.confirm.visible and panel.diff_md.visible
    assert f"| arm.m3 | {1.3:.5g} | {est['arm.m3']['value']:.5g} |" in panel.diff_md.content, panel.diff_md.content
    click(panel.confirm)
    model = session.scenario.controller.model_params
    assert model["arm.m2"] == est["arm.m2"]["value"] and "arm.m1" not in model
    assert session.scenario.params == {}  # the simulated robot is unchanged: only the controller's model
    assert "CTP's model" in gui.message_md.content


def test_a_second_identification_waits_for_the_first(tab: tuple[ClientState, SessionManager]) -> None:
    """One identification at a time in the whole console: another tab's start is refused while one runs."""
    from app.console import identify_panel

    state, manager = tab
    gui, panel = state.gui, state.gui.identify
    run_id = excitation_run(manager, state.session.id, duration=2.0)
    click(panel.refresh_runs)
    click(panel.runs, next(o for o in panel.runs.options if run_id in o))
    assert identify_panel.ONE_AT_A_TIME.acquire(blocking=False)  # as if another tab were identifying
    try:
        click(panel.start)
        assert "another tab is identifying" in gui.message_md.content and not panel.running
    finally:
        identify_panel.ONE_AT_A_TIME.release()
    click(panel.start)
    assert "Identification started" in gui.message_md.content
    assert panel.wait(60.0) and panel.error is None, panel.error
    assert identify_panel.ONE_AT_A_TIME.acquire(blocking=False)  # released when the run ended
    identify_panel.ONE_AT_A_TIME.release()


def test_shipped_scenarios_load_excitation_first(tab: tuple[ClientState, SessionManager]) -> None:
    state, _ = tab
    panel: IdentifyPanel = state.gui.identify
    assert panel.scenario.options[0] == "identify_arm_excitation" and panel.scenario.value == "identify_arm_excitation"
    assert set(panel.scenario.options) == set(scenario_names())
    click(panel.load)
    assert state.session.scenario == load_named("identify_arm_excitation")
    assert "press Run" in state.gui.message_md.content


@pytest.mark.parametrize(("result", "passed", "shown"), [
    ({"identification": {"overlay": {"arm.m3": 1.2}}}, None, "No diagnostics available"),
    ({"identification": {"overlay": {"arm.m3": 1.2}}, "diagnostics_passed": False,
      "diagnostics": [{"name": "residual whiteness", "passed": False, "detail": "lag-1 autocorrelation 0.8"}]},
     False, "Diagnostics failed"),
    ({"identification": {"overlay": {"arm.m3": 1.2}}, "diagnostics_passed": True,
      "diagnostics": [{"name": "residual whiteness", "passed": True, "detail": "0.02"}]}, True, "Diagnostics passed"),
])
def test_diagnostics_gate_the_use_button(result: dict[str, Any], passed: bool | None, shown: str) -> None:
    from app.console.identify_panel import diagnostics, diagnostics_text

    got, checks = diagnostics(result)
    assert got is passed
    text = diagnostics_text(got, checks)
    assert shown in text and all(c["name"] in text and c["detail"] in text for c in checks)


def test_a_model_whose_diagnostics_fail_is_not_offered(tab: tuple[ClientState, SessionManager]) -> None:
    state, _ = tab
    panel: IdentifyPanel = state.gui.identify
    result = {"identification": {"parameters": [{"name": "arm.m3", "value": 1.2, "std_error": 0.01, "truth": 1.3}],
                                 "overlay": {"arm.m3": 1.2}},
              "diagnostics_passed": False,
              "diagnostics": [{"name": "excitation", "passed": False, "detail": "base moved: arm not excited"}]}
    panel.show(result)
    assert not panel.use.visible and "Diagnostics failed" in panel.diagnostics_md.content
    assert "base moved" in panel.diagnostics_md.content and "diagnostics failed" in state.gui.message_md.content
    click(panel.confirm)
    assert state.session.scenario.controller.model_params == {} and "diagnostics failed" in state.gui.message_md.content

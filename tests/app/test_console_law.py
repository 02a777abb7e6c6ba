"""The console's "My controller" folder driven through its handles, on a real viser server and client, with
the session in this process and over a pipe (a console process): a refused law shows its line and column and
leaves the session as it was, a law is used in the session, and "Run beside PD and CTP" shows the three
ITAEs (a law that is PD gives PD's ITAE exactly, a built-in run made here)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from app.console.law_panel import FOLDER_TITLE, LawPanel
from app.console.tabs import ClientState
from app.lab.session_manager import SessionManager
from sim.scenario import Scenario
from sim.simulation import run_scenario
from tests.app.support.console_tab import MODES, console_tab
from tests.app.test_console import click

ARM = {"name": "law-arm", "model": "arm",
       "controller": {"kind": "pd", "gains": {"shoulder": {"kp": 100.0, "kd": 5.0}, "elbow": {"kp": 50.0, "kd": 2.0}}},
       "reference": {"shoulder": {"kind": "step", "target": 0.5, "t0": 0.1}}, "timing": {"duration": 1.0}}


@pytest.fixture(params=MODES)
def tab(request: pytest.FixtureRequest, tmp_path: Any) -> Iterator[tuple[ClientState, SessionManager]]:
    with console_tab(request.param, tmp_path, lambda state: state.gui.law_panel.wait(60.0)) as (state, manager):
        manager.get(state.session.id).load(Scenario.model_validate(ARM))
        yield state, manager


def test_a_refused_law_shows_line_and_column_and_changes_nothing(tab: tuple[ClientState, SessionManager]) -> None:
    state, manager = tab
    gui, panel = state.gui, state.gui.law_panel
    assert isinstance(panel, LawPanel) and panel.folder.label == FOLDER_TITLE
    click(panel.code, "a = kp*e\ntau = a + ().__class__")
    click(panel.use)
    assert panel.error_md.visible and "line 2, column 11" in panel.error_md.content
    assert "attribute access" in gui.message_md.content
    assert manager.get(state.session.id).scenario.controller.kind == "pd"
    click(panel.code, "tau = kp*e + kd*de + G(q)")
    click(panel.use)
    assert not panel.error_md.visible
    live = manager.get(state.session.id)
    assert live.scenario.controller.kind == "custom" and live.scenario.controller.law == "tau = kp*e + kd*de + G(q)"


def test_run_beside_pd_and_ctp_shows_the_three_itaes(tab: tuple[ClientState, SessionManager]) -> None:
    state, _ = tab
    panel = state.gui.law_panel
    click(panel.code, "tau = kp*e + kd*de")
    click(panel.beside)
    assert panel.wait(60.0), "the comparison did not finish"
    labels = [r[0] for r in panel.rows]
    assert labels == ["my law", "PD", "CTP"]
    mine, pd, ctp = (r[2]["shoulder"]["itae"] for r in panel.rows)
    expected = run_scenario(Scenario.model_validate(ARM)).metrics()["axes"]["shoulder"]["itae"]
    assert mine == pd == expected
    assert ctp != pd
    assert panel.table.visible and "my law ITAE" in panel.table.content and f"{pd:.4g}" in panel.table.content

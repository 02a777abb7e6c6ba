"""The console's tuning folder driven through its handles, on a real viser server and client."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from app.console.tabs import ClientState
from app.console.tuning import FOLDER_TITLE, TuningFolder
from tests.app.support.console_tab import MODES, console_tab
from tests.app.support.polling import wait_for
from tests.app.test_console import click


@pytest.fixture(params=MODES)
def tab(request: pytest.FixtureRequest, tmp_path: Any) -> Iterator[ClientState]:
    """A tab of the console on the session manager, or on its stand-in over a pipe (a console process)."""
    with console_tab(request.param, tmp_path, lambda state: state.gui.tuning.wait(60.0)) as (state, _manager):
        yield state


def tiny(tuning: TuningFolder, axis: str = "shoulder") -> None:
    tuning.axis.value = axis
    tuning.controller.value = "PD"
    tuning.points.value = 5.0
    tuning.rounds.value = 1.0
    tuning.duration.value = 2.0
    tuning.kp_max.value = 2000.0
    tuning.kd_max.value = 400.0


def test_sweep_runs_in_the_background_and_its_gains_apply(tab: ClientState) -> None:
    gui, session = tab.gui, tab.session
    tuning: TuningFolder = gui.tuning
    assert tuning.folder.label == FOLDER_TITLE
    assert tuning.apply.disabled and not tuning.heatmap.visible
    tiny(tuning)
    before = session.scenario.controller.gains["shoulder"]
    click(tuning.start)
    assert "Sweep started" in gui.message_md.content
    assert tuning.wait(60.0), "the sweep did not finish"
    assert tuning.progress.value == 100.0
    assert tuning.outcome is not None and tuning.outcome.found
    image = tuning.heatmap.image
    assert tuning.heatmap.visible and image.ndim == 3 and image.shape[2] == 3 and image.shape[0] > 100
    assert image.dtype == np.uint8 and np.ptp(image) > 0
    result = tuning.outcome.result
    assert f"Kp = {result.best_kp:.6g}" in tuning.best_md.content and "ITAE" in tuning.best_md.content
    assert not tuning.apply.disabled
    assert session.scenario.controller.gains["shoulder"] == before  # nothing applied yet
    click(tuning.apply)
    after = session.scenario.controller.gains["shoulder"]
    assert (after.kp, after.kd) == (result.best_kp, result.best_kd) != (before.kp, before.kd)
    assert gui.gain_numbers["shoulder"]["kp"].value == result.best_kp  # the gains folder shows them
    assert "Applied" in gui.message_md.content


def test_one_sweep_per_tab_and_bad_values_refused(tab: ClientState) -> None:
    gui = tab.gui
    tuning: TuningFolder = gui.tuning
    click(tuning.apply)
    assert "no sweep result yet" in gui.message_md.content
    tiny(tuning)
    tuning.points.value = 2.5
    click(tuning.start)
    assert "whole number" in gui.message_md.content and not tuning.running
    tuning.points.value = 500.0
    click(tuning.start)
    assert "above the maximum" in gui.message_md.content and not tuning.running
    tuning.points.value = 5.0
    tuning.kp_max.value = 0.0
    click(tuning.start)
    assert "Kp max" in gui.message_md.content and not tuning.running
    tuning.kp_max.value = float("nan")
    click(tuning.start)
    assert "finite" in gui.message_md.content and not tuning.running
    tuning.kp_max.value = 2000.0
    tuning.axis.value = "knee"
    click(tuning.start)
    assert "unknown choice" in gui.message_md.content and not tuning.running
    tuning.axis.value = "shoulder"
    tuning.points.value = 40.0
    tuning.duration.value = 20.0
    click(tuning.start)
    assert tuning.running
    click(tuning.start)
    assert "already running" in gui.message_md.content
    wait_for(lambda: 0.0 < tuning.progress.value < 100.0, what="progress as chunks finish")
    assert tuning.wait(120.0)
    assert tuning.progress.value == 100.0



def test_my_law_tunes_the_gains_of_the_sessions_custom_law(tab: ClientState) -> None:
    gui, session = tab.gui, tab.session
    tuning: TuningFolder = gui.tuning
    tiny(tuning)
    tuning.controller.value = "My law"
    click(tuning.start)
    assert "run one from My controller first" in gui.message_md.content and not tuning.running
    law = "tau = kp*e + kd*de + G(q)"
    click(gui.law_panel.code, law)
    click(gui.law_panel.use)
    assert session.scenario.controller.kind == "custom"
    click(tuning.start)
    assert tuning.wait(120.0), "the sweep did not finish"
    assert tuning.outcome is not None and tuning.outcome.found
    result = tuning.outcome.result
    assert result.spec.controller == "custom" and result.spec.law == law and result.spec.control == "discrete"
    click(tuning.apply)
    after = session.scenario.controller.gains["shoulder"]
    assert (after.kp, after.kd) == (result.best_kp, result.best_kd)
    assert "They were tuned for" not in gui.message_md.content  # tuned for the law the session runs

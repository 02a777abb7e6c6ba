"""The console's base-model dropdown and the slipping base's check, through the session layer
(in the server's process and over the console process's pipe)."""

from __future__ import annotations

import math

import pytest

from app.console.base_model_panel import BASE_MODEL_LABEL
from app.console.tabs import ClientState
from app.lab.protocol import SessionError
from app.lab.session import LiveSession
from experiments.validation import get_test
from robot.params import load_params
from tests.app import test_console
from tests.app.support.polling import wait_for
from tests.app.test_console import click

lab, tab, session = test_console.lab, test_console.tab, test_console.session  # the console's fixtures


def test_the_dropdown_puts_the_next_run_on_the_slipping_base(tab: ClientState, session: LiveSession) -> None:
    """Test 6's +-1 N*m turns the no-slip base at L(tau_r/2Rr - tau_l/2Rl)/Cw; on the slipping base it is
    below the breakaway torque mu m g (wheelbase/2) R/L, so the base only creeps (tanh law's bound)."""
    gui = tab.gui
    session.load(get_test("v6_base_turn").scenario())  # as PUT /sessions/{id}/scenario would
    wait_for(lambda: gui.base_model.dropdown.value == BASE_MODEL_LABEL["no_slip"], what="no-slip shown")
    click(gui.base_model.dropdown, BASE_MODEL_LABEL["slip"])
    assert session.scenario.base_model == "slip" and session.snapshot()["base_model"] == "slip"
    session.advance_now(3.0)
    b = load_params().base
    a = b.wheelbase / 2.0
    breakaway = b.tyre_friction * b.mass * 9.81 * a * b.wheel_radius_right / b.track
    assert breakaway > 1.0  # test 6's torque is below it
    creep_bound = b.slip_speed * math.atanh(1.0 / breakaway) / a
    w_slip = session.snapshot()["velocity"][1]
    assert 0.0 < w_slip <= creep_bound
    click(gui.base_model.dropdown, BASE_MODEL_LABEL["no_slip"])  # mid-run: the next run, after Reset
    assert session.scenario.base_model == "no_slip" and "next run" in gui.message_md.content
    click(gui.run_buttons, "Reset")
    session.advance_now(3.0)
    w_rigid = session.snapshot()["velocity"][1]
    w_inf = b.track * (1.0 / (2 * b.wheel_radius_right) + 1.0 / (2 * b.wheel_radius_left)) / b.angular_friction
    assert w_rigid == pytest.approx(w_inf * (1.0 - math.exp(-3.0 * b.angular_friction / b.yaw_inertia)), rel=2e-2)
    assert w_rigid > 10.0 * w_slip


def test_the_tenth_check_button_runs_v10_and_passes(tab: ClientState, session: LiveSession) -> None:
    gui = tab.gui
    gui.speed.value = "4x"
    click(gui.test_buttons["v10_slip_turn"])
    assert session.test_name == "v10_slip_turn" and session.scenario.base_model == "slip"
    wait_for(lambda: gui.base_model.dropdown.value == BASE_MODEL_LABEL["slip"], what="the check's base shown")
    assert "breaks away" in gui.check_md.content
    click(gui.base_model.dropdown, BASE_MODEL_LABEL["no_slip"])  # while the check runs: for the student's setup
    assert session.scenario.base_model == "slip"
    wait_for(lambda: session.results, timeout=60.0, what="the check to finish")
    assert session.results[-1]["test"]["passed"], session.results[-1]["test"]
    click(gui.run_buttons, "Reset")
    assert session.test_name is None and session.scenario.base_model == "no_slip"


def test_bad_base_model_choices_are_refused_naming_the_field(session: LiveSession) -> None:
    with pytest.raises(SessionError, match="base_model"):
        session.set_base_model("skid")
    session.load(get_test("v1_arm_vertical").scenario())
    with pytest.raises(SessionError, match="base_model: 'slip' needs a model with a base"):
        session.set_base_model("slip")

"""The console driven from Python: a real viser server, real client handles.

A minimal websocket client speaks viser's protocol (the version subprotocol
and one camera message, after which viser calls on_client_connect), so the
console builds a real per-client GUI; the tests then set handle values and
click buttons as viser does for a browser event.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack
from typing import Any

import numpy as np
import pytest
import viser

from app.console import forms
from app.console.scene import pose_from_snapshot
from app.console.tabs import ClientState, Console, attach_console
from app.lab.session import LiveSession
from app.lab.session_manager import SessionManager
from app.lab.store import RunStore
from experiments.validation import ALL_TESTS
from tests.app.support.bridged import bridged
from tests.app.support.fake_browser import FakeBrowser
from tests.app.support.polling import wait_for


@pytest.fixture(params=["in_process", "over_a_pipe"])
def lab(request: pytest.FixtureRequest, tmp_path: Any) -> Iterator[tuple[viser.ViserServer, SessionManager, Console]]:
    """The console on the session manager itself, and on its stand-in over a pipe (as in a console process)."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    manager = SessionManager(RunStore(tmp_path / "runs.db"), max_sessions=2)
    manager.start()
    with ExitStack() as stack:
        source = manager if request.param == "in_process" else stack.enter_context(bridged(manager))[0]
        console = attach_console(server, source, publish_hz=20.0, plot_hz=10.0)
        yield server, manager, console
        console.stop()
    manager.stop()
    server.stop()


@pytest.fixture
def tab(lab: tuple[viser.ViserServer, SessionManager, Console]) -> Iterator[ClientState]:
    server, _, console = lab
    browser = FakeBrowser(server.get_port())
    client_id = next(iter(wait_for(server.get_clients, what="client")))
    state = wait_for(lambda: console.client_state(client_id), what="console state")
    yield state
    console.stop()
    browser.close()


@pytest.fixture
def session(lab: tuple[viser.ViserServer, SessionManager, Console], tab: ClientState) -> LiveSession:
    """The tab's session itself (in the manager, whichever way the console reaches it)."""
    found = lab[1].get(tab.session.id)
    assert found is not None
    return found


def click(button: Any, value: str | None = None) -> None:
    """What viser does on a browser click: set the value, run the callbacks."""
    button.value = True if value is None else value


def test_each_tab_gets_a_session_and_loses_it_on_close(lab: tuple[viser.ViserServer, SessionManager, Console]) -> None:
    server, manager, console = lab
    first = FakeBrowser(server.get_port())
    second = FakeBrowser(server.get_port())
    wait_for(lambda: len(console.clients()) == 2, what="two tabs")
    ids = {s.session.id for s in console.clients()}
    assert len(ids) == 2 and {s.id for s in manager.list()} == ids
    third = FakeBrowser(server.get_port())  # max_sessions=2: the lab is full
    wait_for(lambda: len(server.get_clients()) == 3, what="third client")
    third_id = max(server.get_clients())
    wait_for(lambda: console.is_refused(third_id), what="refusal")
    assert console.client_state(third_id) is None
    first.close()
    wait_for(lambda: len(manager.list()) == 1, what="session deleted")
    second.close()
    third.close()
    wait_for(lambda: not manager.list(), what="all sessions deleted")


def test_gains_controller_and_presets_reach_the_session(tab: ClientState, session: LiveSession) -> None:
    gui = tab.gui
    gui.controller.value = "CTP whole-body"
    assert session.scenario.controller.kind == "ctp_wholebody"
    gui.gain_numbers["waist"]["kp"].value = 1234.5
    assert session.scenario.controller.gains["waist"].kp == 1234.5
    assert gui.gain_sliders["waist"]["kp"].value == pytest.approx(3.09, abs=0.01)
    gui.gain_sliders["elbow"]["kd"].value = 2.0
    assert session.scenario.controller.gains["elbow"].kd == 100.0
    assert gui.gain_numbers["elbow"]["kd"].value == 100.0
    click(gui.preset_buttons["PD tuned in simulation"])
    assert session.scenario.controller.kind == "pd"
    assert session.scenario.controller.gains["shoulder"].kp == 18000.0
    assert gui.gain_numbers["shoulder"]["kd"].value == 800.0
    assert gui.warning_md.visible and "cannot hold" in gui.warning_md.content
    click(gui.preset_buttons["reset"])
    assert session.scenario.controller.gains["waist"].kp == 100.0
    assert not gui.warning_md.visible


def test_bad_values_are_refused_with_a_message(tab: ClientState, session: LiveSession) -> None:
    gui = tab.gui
    before = session.scenario.controller.gains["waist"].kp
    gui.gain_numbers["waist"]["kp"].value = -5.0  # below the number field's min: viser does not check from Python
    assert session.scenario.controller.gains["waist"].kp == before
    assert gui.message_md.visible and "Refused" in gui.message_md.content
    assert gui.gain_numbers["waist"]["kp"].value == before  # reverted
    gui.gain_numbers["waist"]["kp"].value = float("nan")
    assert session.scenario.controller.gains["waist"].kp == before
    gui.gain_sliders["waist"]["kd"].value = 42.0  # beyond the slider's max
    assert "above the maximum" in gui.message_md.content
    gui.controller.value = "LQR"
    assert session.scenario.controller.kind == "pd"
    gui.speed.value = "10x"
    assert session.speed == 1.0
    gui.noise_counts.value = 2.5
    assert "whole number" in gui.message_md.content and session.scenario.sensor.kind == "ideal"
    gui.dist_direction.value = (0.0, 0.0, 0.0)
    gui.dist_target.value = "body: elbow_link"
    click(gui.dist_apply)
    assert "non-zero" in gui.message_md.content and not session.sim.disturbances
    gui.ref_shape.value = "waypoints"
    gui.ref_waypoints.value = "waist: 3 0, 1 0.5"
    click(gui.ref_apply)
    assert "strictly increasing" in gui.message_md.content


def test_reference_sensor_disturbance_and_speed(tab: ClientState, session: LiveSession) -> None:
    gui = tab.gui
    gui.ref_shape.value = "exponential"
    gui.ref_targets["shoulder"].value = 0.8
    gui.ref_tau.value = 0.2
    click(gui.ref_apply)
    ref = session.scenario.reference["shoulder"]
    assert (ref.kind, ref.target, ref.tau, ref.t0) == ("exponential", 0.8, 0.2, 1.0)
    gui.ref_shape.value = "waypoints"
    gui.ref_waypoints.value = "elbow: 1 0, 2 0.4, 4 -0.2"
    click(gui.ref_apply)
    assert session.scenario.reference["elbow"].waypoints[-1] == (4.0, -0.2)
    gui.noise_on.value = True
    gui.noise_counts.value = 5.0
    assert (session.scenario.sensor.kind, session.scenario.sensor.noise_counts) == ("encoder", 5)
    gui.speed.value = "4x"
    assert session.speed == 4.0
    gui.dist_target.value = "body: shoulder_link"
    gui.dist_magnitude.value = 2.0
    gui.dist_direction.value = (0.0, 2.0, 0.0)
    click(gui.dist_apply)
    placed = session.sim.disturbances[-1]
    assert placed.body == "shoulder_link" and placed.force == pytest.approx([0.0, 2.0, 0.0])


def test_run_pause_reset_and_live_publishing(tab: ClientState, session: LiveSession) -> None:
    gui = tab.gui
    click(gui.run_buttons, "Run")
    assert session.status == "running"
    wait_for(lambda: session.sim.t > 1.5, what="simulated time")
    wait_for(lambda: gui.axis_plots["waist"].data[0].size > 50, what="plot data")
    t, _pos, ref = gui.axis_plots["waist"].data
    assert t.size <= 1000 and np.all(np.diff(t) > 0) and ref[-1] == pytest.approx(0.5)
    assert len(gui.error_plot.data) == 6 and len(gui.itae_plot.data) == 6
    wait_for(lambda: "running" in gui.status_md.content, what="status line")
    click(gui.run_buttons, "Pause")
    assert session.status == "paused"
    wait_for(lambda: tab.scene.base.position[0] > 0.0, what="base moving in the scene")
    snap = session.snapshot()
    x, y, _phi, _arm = pose_from_snapshot(snap)
    wait_for(lambda: np.allclose(tab.scene.base.position[:2], (x, y)), what="scene at the snapshot")
    click(gui.run_buttons, "Reset")
    assert session.status == "ready" and session.sim.t == 0.0


def test_plots_show_the_whole_run_with_its_extremes_in_float32(tab: ClientState, session: LiveSession) -> None:
    """Whichever way the frames come (in this process, or over a pipe as changes), the plots end where the
    run is and keep each series' smallest and largest value; they go as float32, thinned to their pixels."""
    gui = tab.gui
    click(gui.run_buttons, "Run")
    wait_for(lambda: session.sim.t > 2.5, what="simulated time")
    click(gui.run_buttons, "Pause")
    window = session.plot_window()
    nv = len(session.axes)
    waist = 1 + list(session.axes).index("waist")

    def shown() -> bool:
        t = gui.axis_plots["waist"].data[0]
        return t.size > 0 and float(t[-1]) == pytest.approx(window[-1, 0], abs=1e-6)

    wait_for(shown, what="plots at the paused run")
    t, pos, ref = gui.axis_plots["waist"].data
    assert t.dtype == np.float32 and pos.dtype == np.float32
    assert float(t[0]) == pytest.approx(window[0, 0], abs=1e-6)
    assert t.size < window.shape[0] and np.all(np.diff(t) >= 0.0)
    for sent, column in ((pos, waist), (ref, waist + nv)):
        assert float(sent.max()) == pytest.approx(window[:, column].max(), rel=1e-6, abs=1e-7)
        assert float(sent.min()) == pytest.approx(window[:, column].min(), rel=1e-6, abs=1e-7)
    itae = gui.itae_plot.data
    assert float(itae[1 + waist - 1].max()) == pytest.approx(window[:, waist + 3 * nv].max(), rel=1e-6, abs=1e-9)


def test_validation_test_button_runs_and_fills_results(tab: ClientState, session: LiveSession) -> None:
    gui = tab.gui
    assert [b.label for b in gui.test_buttons.values()] == [t.title for t in ALL_TESTS]  # the nine, then v10
    gui.speed.value = "4x"
    click(gui.test_buttons["v4_base_forward"])
    assert session.test_name == "v4_base_forward" and session.status == "running"
    wait_for(lambda: gui.layout_model == "base", what="layout of the base model")
    assert not gui.gain_folders["waist"].visible and gui.gain_folders["base_linear"].visible
    assert gui.dist_target.options[0] == "axis: base_linear"
    assert gui.controller.value == forms.CONTROLLER_LABEL["none"]
    wait_for(lambda: session.results, timeout=20.0, what="the run to finish")
    wait_for(lambda: "v4_base_forward" in gui.results_html.content, what="results table")
    assert "pass" in gui.results_html.content
    # The numbers the check measured, beside its verdict: in Results, under the status line and by the check.
    speed = next(c for c in session.results[-1]["test"]["checks"] if c["what"].startswith("terminal speed"))
    shown = f"terminal speed = (tau_r/2Rr + tau_l/2Rl)/Cv (m/s) {speed['value']:.6g} ({speed['expected']:.6g} ±"
    wait_for(lambda: shown in gui.status_md.content and "check passed" in gui.status_md.content, what="status verdict")
    assert shown in gui.results_html.content and shown in gui.check_md.content
    assert "∅" not in gui.results_html.content and "ITAE</th>" not in gui.results_html.content  # open loop: no rows
    click(gui.download)
    assert "CSV" in gui.message_md.content


def test_api_changes_show_in_the_widgets(tab: ClientState, session: LiveSession) -> None:
    gui = tab.gui
    session.set_gains({"shoulder": {"kp": 777.0, "kd": 7.0}})  # as the REST API would
    session.set_controller("ctp_decoupled")
    session.set_speed(0.5)
    wait_for(lambda: gui.gain_numbers["shoulder"]["kp"].value == 777.0, what="gain refresh")
    wait_for(lambda: gui.controller.value == forms.CONTROLLER_LABEL["ctp_decoupled"], what="controller refresh")
    wait_for(lambda: gui.speed.value == "0.5x", what="speed refresh")
    assert session.scenario.controller.gains["shoulder"].kp == 777.0  # refreshing did not write back


def test_forms_parse_and_refuse() -> None:
    assert forms.slider_to_gain(0.0, "waist", "kp") == 0.0  # the slider's left end reads 0 and means 0
    assert forms.slider_to_gain(3.0, "waist", "kp") == 1000.0
    assert forms.gain_to_slider(0.0) == forms.GAIN_LOG_MIN == 0.0 and forms.gain_marks()[0] == (0.0, "0")
    with pytest.raises(forms.InputError):
        forms.whole(3.5, "n", 0, 10)
    with pytest.raises(forms.InputError):
        forms.parse_waypoints("knee: 1 0, 2 1", ("waist",))
    specs = forms.reference_specs("min-jerk", ("waist",), {"waist": 0.3}, 5.0, 0.5, 0.1, 2.0, "", {"waist": 0.1})
    assert specs["waist"].t0 == 5.5 and specs["waist"].start == 0.1 and specs["waist"].duration == 2.0
    html = forms.results_html([{"name": "a", "controller": "pd", "status": "finished", "gains": {"waist": {"kp": 1, "kd": 2}},
                                "metrics": {"waist": {"itae": 0.5, "settling_time": None}}}])
    assert "N.E." in html and "0.5" in html

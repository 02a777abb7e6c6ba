"""What the console tells a student is true: status and messages follow the state, a check gives the
student's setup back, open-loop runs claim no tracking error, no run vanishes, downloads carry units,
and the camera keeps the robot in view."""

from __future__ import annotations

import csv
import io
from typing import Any

import numpy as np
import pytest

from app.console import forms
from app.console.gui import BLANK
from app.console.scene import CameraFollower
from app.console.tabs import ClientState
from app.lab.downloads import csv_header, csv_with_units
from app.lab.run_record import OPEN_LOOP_NOTE
from app.lab.session import LiveSession
from tests.app.support.polling import wait_for
from tests.app.test_console import click, lab, session, tab  # noqa: F401  (fixtures)


# ----- session: messages, checks, interrupted runs (no browser) ------------------------------
def _student_session() -> LiveSession:
    s = LiveSession("s1", "secret")
    s.set_gains({"shoulder": {"kp": 150.0, "kd": 9.0}})
    return s


def test_finished_message_is_cleared_by_the_next_state_change() -> None:
    s = _student_session()
    s.load(s.scenario.model_copy(update={"timing": s.scenario.timing.model_copy(update={"duration": 0.2})}))
    s.advance_now(0.3)
    assert s.status == "finished" and "finished" in s.snapshot()["message"]
    s.reset()
    assert s.snapshot()["message"] == ""
    s.advance_now(0.1)
    s.run()
    assert s.snapshot()["message"] == ""


def test_a_check_keeps_the_students_setup_and_reset_brings_it_back() -> None:
    s = _student_session()
    s.start_test("v4_base_forward")
    assert s.test_name == "v4_base_forward" and s.scenario.controller.kind == "none"
    s.start_test("v1_arm_vertical")  # a second check still remembers the student's setup, not the first check's
    s.reset()
    assert s.test_name is None and s.status == "ready"
    assert s.scenario.controller.kind == "pd" and s.scenario.controller.gains["shoulder"].kp == 150.0
    assert s.scenario.model == "mobile_manipulator"
    s.set_controller("ctp_decoupled")  # adding a controller after Reset is not judged by the unloaded check
    s.advance_now(0.05)
    s.reset()
    assert not any(r.get("test") for r in s.results)


def test_interrupted_runs_stay_in_the_results_with_their_status() -> None:
    s = _student_session()
    s.advance_now(0.2)
    s.reset()
    s.start_test("v4_base_forward")
    s.advance_now(0.1)
    s.load(s.scenario)
    assert [r["status"] for r in s.results] == ["interrupted", "interrupted"]
    assert s.results[1]["name"] == "v4_base_forward" and "test" not in s.results[1]
    s.reset()  # nothing ran since: nothing more to keep
    assert len(s.results) == 2


# ----- forms: open loop, CSV units --------------------------------------------------------------
def test_open_loop_results_show_no_itae_against_a_zero_reference() -> None:
    run = {"name": "turn", "controller": "none", "status": "finished", "gains": {},
           "metrics": {"base_angular": {"itae": 773.0, "settling_time": None}}}
    html = forms.results_html([run])
    assert "773" not in html and OPEN_LOOP_NOTE in html


def test_csv_header_names_every_unit() -> None:
    names = ["t", "pos_base_linear", "vel_waist", "force_base_linear", "force_elbow", "u_tau1", "x", "meas_shoulder"]
    assert csv_header(names, ("base_linear", "waist")) == [
        "t [s]", "pos_base_linear [m]", "vel_waist [rad/s]", "force_base_linear [N]", "force_elbow [N·m]", "u_tau1 [N·m]",
        "x [m]", "meas_shoulder [rad]"]
    text = csv_with_units("t,pos_waist\n0.0,1.0\n", ("waist",))
    assert list(csv.reader(io.StringIO(text))) == [["t [s]", "pos_waist [rad]"], ["0.0", "1.0"]]


# ----- camera ------------------------------------------------------------------------------------
class _LaggingCamera:
    """A client's camera as the server sees it: what it reads back is the browser's echo of an older set."""

    def __init__(self) -> None:
        self.sent: list[tuple[np.ndarray, np.ndarray]] = [(np.array([-0.9, -2.6, 1.6]), np.array([0.5, -0.2, 0.3]))]
        self._position, self._look_at = self.sent[0]

    @property
    def position(self) -> np.ndarray:
        return self.sent[max(0, len(self.sent) - 3)][0]

    @position.setter
    def position(self, value: Any) -> None:
        value = np.asarray(value, dtype=float)
        self._look_at = self._look_at + (value - self._position)  # viser drags look_at along
        self._position = value
        self.sent.append((self._position, self._look_at))

    @property
    def look_at(self) -> np.ndarray:
        return self.sent[max(0, len(self.sent) - 3)][1]

    @look_at.setter
    def look_at(self, value: Any) -> None:
        self._look_at = np.asarray(value, dtype=float)
        self.sent.append((self._position, self._look_at))


class _Client:
    def __init__(self) -> None:
        self.camera = _LaggingCamera()


def test_camera_follows_the_base_all_the_way_with_a_lagging_echo() -> None:
    client = _Client()
    follower = CameraFollower(client)  # type: ignore[arg-type]
    snap = {"axes": ["base_linear", "base_angular"], "position": [0.0, 0.0], "base_xy": [0.0, 0.0]}
    for x in np.linspace(0.0, 6.76, 200):  # 10 s of both wheels forward
        follower.update({**snap, "position": [x, 0.0], "base_xy": [x, 0.0]}, True)
    position, look_at = client.camera._position, client.camera._look_at
    assert look_at[:2] == pytest.approx([6.76 + 0.5, -0.2], abs=0.02)
    assert position - look_at == pytest.approx([-1.4, -2.4, 1.3], abs=0.02)  # the user's view angle and distance kept


# ----- the tab: message line, Reset after a check, open-loop plots ------------------------------------------
def test_the_message_line_follows_the_state_and_never_jumps(tab: ClientState, session: LiveSession) -> None:  # noqa: F811
    gui = tab.gui
    assert gui.message_md.visible and gui.message_md.content == BLANK
    gui.gain_numbers["shoulder"]["kp"].value = 150.0
    gui.speed.value = "4x"
    click(gui.test_buttons["v4_base_forward"])
    assert "Running check" in gui.message_md.content and "Reset brings yours back" in gui.message_md.content
    assert gui.check_md.visible and "(τr/2Rr + τl/2Rl)/Cv" in gui.check_md.content and not gui.pd_note.visible
    wait_for(lambda: gui.open_loop_md.visible and not gui.error_plot.visible, what="open-loop note instead of error plots")
    wait_for(lambda: session.status == "finished", timeout=30.0, what="the check to finish")
    wait_for(lambda: gui.message_md.content == BLANK, what="the check's message cleared")
    assert gui.message_md.visible
    click(gui.run_buttons, "Reset")
    assert session.test_name is None and session.scenario.controller.gains["shoulder"].kp == 150.0
    assert "your controller and gains are back" in gui.message_md.content
    assert gui.layout_model == "mobile_manipulator" and gui.gain_folders["shoulder"].visible
    assert gui.controller.value == "PD" and gui.pd_note.visible and not gui.check_md.visible
    wait_for(lambda: gui.gain_numbers["shoulder"]["kp"].value == 150.0, what="gains shown again")
    wait_for(lambda: gui.error_plot.visible and not gui.open_loop_md.visible, what="error plots back with a controller")


def test_a_frame_read_before_a_click_does_not_clear_what_the_click_said(tab: ClientState, session: LiveSession) -> None:  # noqa: F811
    """The publisher reads a frame, the student clicks a check, then that (older) frame is published: the
    message belongs to the state the click made, so only a later change of that state clears it."""
    gui = tab.gui
    stale = session.snapshot()
    assert stale["status"] == "ready"
    click(gui.test_buttons["v4_base_forward"])
    assert "Running check" in gui.message_md.content
    with tab.lock:
        gui.publish_status(stale)
        fresh = session.snapshot()
        gui.publish_status(fresh)
    assert fresh["status"] == "running" and "Running check" in gui.message_md.content
    wait_for(lambda: session.status == "finished", timeout=30.0, what="the check to finish")
    wait_for(lambda: gui.message_md.content == BLANK, what="the check's message cleared when it ended")


# ----- plot axes -----------------------------------------------------------------------------------------
def test_live_plots_label_both_axes_and_keep_a_minimum_span(tab: ClientState) -> None:  # noqa: F811
    gui = tab.gui
    plot = gui.axis_plots["shoulder"]
    assert plot.axes[0]["label"] == "t (s)" and plot.axes[1]["label"] == "rad" and plot.title.startswith("shoulder")
    assert gui.itae_plot.axes[1]["label"] == "rad·s²" and "ITAE" in gui.itae_plot.title  # short: it runs along the plot
    y = plot.scales["y"]["range"]
    assert (y["min"]["soft"], y["max"]["soft"], y["min"]["mode"]) == (-0.01, 0.01, 1)  # at least 0.02 rad shown
    assert gui.error_plot.scales["y"]["range"]["max"]["soft"] == forms.MIN_PLOT_SPAN["error"] / 2


# ----- live views that explain ------------------------------------------------------------------------
def test_torques_show_commanded_and_pick_up_applied_and_saturation() -> None:
    from app.console.torque_panel import torque_html

    snap = {"actuator": [1.0, 1.0, 0.0, -2.5, 0.25]}
    text = torque_html("mobile_manipulator", snap)
    assert "shoulder (τ2)" in text and "-2.50" in text and "applied (N·m)</th>" not in text and "actuator limits" in text
    text = torque_html("mobile_manipulator", {**snap, "applied_torque": [1.0, 1.0, 0.0, -2.0, 0.25],
                                              "saturated": [False, False, False, True, False]})
    assert "applied (N·m)" in text and text.count("saturated") == 1 and "-2.00" in text


def test_start_here_and_the_pd_offset_are_explained(tab: ClientState, session: LiveSession) -> None:  # noqa: F811
    gui = tab.gui
    assert "Start here" in gui.help_md.content and "Reset" in gui.help_md.content
    assert gui.pd_note.visible and "gravity" in gui.pd_note.content and "/ Kp" in gui.pd_note.content
    gui.controller.value = "CTP whole-body"
    assert not gui.pd_note.visible
    click(gui.run_buttons, "Run")
    wait_for(lambda: "shoulder (τ2)" in gui.torques.html.content, what="torque table")


# ----- the Lab folder --------------------------------------------------------------------------------------
def test_a_lab_step_loads_checks_and_is_recorded(lab: Any, tab: ClientState, session: LiveSession) -> None:  # noqa: F811
    from app.lab.labs import LabBook

    panel = tab.gui.lab_panel
    assert panel is not None and not panel.actions.visible
    panel.choice.value = "Lab 1 · Trust the model: the thesis's checks (2.3)"
    assert "Step 1 of 4" in panel.text.content and panel.actions.visible
    click(panel.actions, "Check my result")
    assert "Not yet" in panel.verdict.content and panel.step == 1
    click(panel.actions, "Load this step")
    assert session.test_name == "v1_arm_vertical"
    session.advance_now(300.0)  # the run to its end at once (what the browser sees at 1x over 30 s)
    assert session.status == "finished"
    wait_for(lambda: tab.session.results, what="the tab to see the finished run")  # over a pipe: the next frame
    click(panel.actions, "Check my result")
    assert "Step passed" in panel.verdict.content and panel.step == 2 and panel.passed == {1}
    assert "Step 2 of 4" in panel.text.content and panel.progress.value == 25.0
    steps = LabBook(lab[1].store.path).finished_steps(session.id)
    assert [(s["lab"], s["step"], s["run_id"]) for s in steps] == [("trust-the-model", 1, session.results[-1]["run_id"])]


def test_a_click_waiting_behind_other_work_does_what_was_clicked(tab: ClientState, session: LiveSession) -> None:  # noqa: F811
    """Load, then Check, clicked while the tab is busy: the first click's callback waits for the tab's lock
    while the group's value is already the second option. The Load must still load (not check twice)."""
    import threading

    panel = tab.gui.lab_panel
    assert panel is not None
    panel.choice.value = "Lab 1 · Trust the model: the thesis's checks (2.3)"
    callback = panel.actions._impl.update_cb[0]
    read = threading.Event()

    class Clicked:  # the event's target as viser passes it: the group, whose value is read once
        @property
        def value(self) -> str:
            read.set()
            return "Load this step"

    event = type("Event", (), {"target": Clicked(), "client": None, "client_id": None})()
    with tab.gui.lock:  # the tab busy (a refresh on the publisher's thread, another click's work)
        worker = threading.Thread(target=callback, args=(event,))
        worker.start()
        assert read.wait(10.0), "the click's option was not read before the callback waited for the tab"
        panel.actions._impl.value = "Check my result"  # the next click has arrived meanwhile
    worker.join(10.0)
    assert not worker.is_alive() and session.test_name == "v1_arm_vertical"
    assert "Step 1 loaded" in tab.gui.message_md.content and not panel.verdict.visible


# ----- the class view's settings reach the tab -----------------------------------------------------------
def test_freeze_and_a_pushed_lab_reach_the_tab(lab: Any, tab: ClientState, session: LiveSession) -> None:  # noqa: F811
    from app.lab.labs import LabBook, set_class_state

    book = LabBook(lab[1].store.path)
    gui = tab.gui
    set_class_state(book, frozen=True)
    wait_for(lambda: gui.frozen, timeout=15.0, what="the tab frozen")
    before = session.scenario.controller.gains["shoulder"].kp
    gui.gain_numbers["shoulder"]["kp"].value = 999.0
    assert session.scenario.controller.gains["shoulder"].kp == before and "frozen" in gui.message_md.content
    assert "Refused: Kp of shoulder" in gui.message_md.content, gui.message_md.content  # names the field
    assert gui.gain_numbers["shoulder"]["kp"].value == before  # the field shows the value in force again
    click(gui.run_buttons, "Run")
    assert session.status == "ready" and "Refused: Simulation · Run" in gui.message_md.content, gui.message_md.content
    assert gui.freeze_md.visible
    set_class_state(book, frozen=False, lab="pd-vs-ctp")
    wait_for(lambda: not gui.frozen and "Step 1 of 3" in gui.lab_panel.text.content, timeout=15.0,
             what="unfrozen, lab opened")
    assert gui.lab_panel.lab.name == "pd-vs-ctp"
    gui.gain_numbers["shoulder"]["kp"].value = 999.0
    assert session.scenario.controller.gains["shoulder"].kp == 999.0


def test_the_student_names_themself_and_a_bad_name_is_refused(
        lab: Any, tab: ClientState, session: LiveSession) -> None:  # noqa: F811
    from app.lab.labs import LabBook

    book = LabBook(lab[1].store.path)
    gui = tab.gui
    assert gui.name_prompt.visible and "Type your name" in gui.name_prompt.content
    gui.name_box.value = "   "
    assert "Refused: name:" in gui.message_md.content and session.id not in book.names()
    gui.name_box.value = "  Grace   H "
    assert book.names()[session.id] == "Grace H" and not gui.name_prompt.visible
    assert "Name saved: Grace H" in gui.message_md.content


def test_feedback_run_on_a_finished_run_a_stale_refusal_and_the_robots_limits(
        tab: ClientState, session: LiveSession) -> None:  # noqa: F811
    from robot.params import load_params

    gui = tab.gui
    with session.lock:
        session.advance_now(session.scenario.timing.duration + 0.01)
    wait_for(lambda: session.snapshot()["status"] == "finished", what="the run's end")
    click(gui.run_buttons, "Run")
    assert "press Reset" in gui.message_md.content and session.snapshot()["status"] == "finished"
    click(gui.dist_apply)
    assert "Apply now" in gui.message_md.content and "press Reset" in gui.message_md.content
    click(gui.run_buttons, "Reset")

    gui.gain_numbers["shoulder"]["kd"].value = -5.0
    assert "Refused" in gui.message_md.content and "Kd of shoulder" in gui.message_md.content
    assert gui.gain_numbers["shoulder"]["kd"].value == 5.0  # the value in force shown again, the refusal says why
    gui.gain_numbers["shoulder"]["kd"].value = 7.0
    assert session.scenario.controller.gains["shoulder"].kd == 7.0
    assert "Refused" not in gui.message_md.content  # a valid value clears the stale refusal

    folder = gui.model_folder
    folder.robot_limits.value = True
    own = load_params().arm.torque_limits
    assert [folder.limits[a].value for a in ("tau1", "tau2", "tau3")] == list(own)  # the robot's, not 0
    click(folder.apply)
    assert session.scenario.controller.robot_torque_limits and not session.scenario.controller.torque_limits
    assert f"shoulder (τ2) {own[1]:g} (the robot's)" in gui.message_md.content, gui.message_md.content
    assert [folder.limits[a].value for a in ("tau1", "tau2", "tau3")] == list(own)  # still shown after Apply

"""One browser tab's controls, plots and results, bound to one LiveSession.

:func:`build_session_gui` takes anything with viser's ``gui`` API (a real
``ClientHandle``); callbacks validate every value (:mod:`app.console.forms`),
call the session and report refusals in the message line, never raising.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import viser
from pydantic import ValidationError

from app.console import forms
from app.console.base_model_panel import BaseModelControls, add_slip_checks
from app.console.forms import ALL_AXES, AXIS_LABEL, InputError
from app.console.guide import PD_NOTE, START_HERE, check_guide
from app.console.identify_panel import add_identify_panel
from app.console.lab_panel import LabPanel, LabSource
from app.console.law_panel import add_law_panel
from app.console.model_panel import add_model_folder
from app.console.plot_envelope import PlotEnvelope, set_plot_data
from app.console.torque_panel import TorquePanel
from app.console.tuning import add_tuning_folder
from app.lab.downloads import csv_with_units
from app.lab.protocol import SessionError
from app.lab.run_record import OPEN_LOOP_NOTE
from app.lab.session import LiveSession
from experiments.validation import ALL_TESTS, VALIDATION_TESTS
from robot.model.axes import AXES
from sim.scenario import MAX_GAIN, describe_validation_error

log = logging.getLogger(__name__)

AXIS_COLOURS = {"base_linear": "#1c7ed6", "base_angular": "#7048e8", "waist": "#e8590c", "shoulder": "#2b8a3e",
                "elbow": "#c2255c"}
RUN_ACTIONS = ("Run", "Pause", "Reset")
FROZEN_MESSAGE = "🔒 Controls are frozen by the instructor: watch the robot; they come back when unfrozen."
BLANK = "\u00a0"
"""The empty message line (a non-breaking space keeps its height)."""
PLOT_HEIGHT = 170
PLOT_PADDING = (12, 18, 0, 4)


def _series(label: str, colour: str, width: float = 2.0, dash: tuple[float, ...] | None = None) -> dict[str, Any]:
    s: dict[str, Any] = {"label": label, "stroke": colour, "width": width}
    if dash:
        s["dash"] = dash
    return s


def _x_series() -> dict[str, Any]:
    return {"label": "t (s)"}


Y_AXIS = {"space": 12, "size": 58}
"""uPlot's y axis: at least 12 px between ticks (three or more labelled ticks on a short plot), 58 px for the
tick labels (``-1.5708`` uncut)."""


def _axes(y_label: str) -> tuple[dict[str, Any], ...]:
    """The axes of a plot: run time, and ``y_label`` (short: it runs along a plot 150 px high)."""
    return ({"label": "t (s)"}, {"label": y_label, **Y_AXIS})


def _scales(min_span: float, duration: float) -> dict[str, Any]:
    """The whole run on the time axis, 0 to ``duration`` s (a double click goes back to it after a zoom)."""
    return {"x": {"time": False, "range": (0.0, float(duration))}, "y": forms.y_scale(min_span)}


def _position_series(axis: str, reference: bool) -> tuple[dict[str, Any], ...]:
    """Position and reference of one axis; the reference hidden when there is none (open loop)."""
    ref = _series("reference" if reference else "reference (none: open loop)", "#868e96", 1.5, (6.0, 4.0))
    return (_x_series(), _series("position", AXIS_COLOURS[axis]), {**ref, "show": reference})


def _empty(n: int) -> tuple[np.ndarray, ...]:
    return tuple(np.zeros(1) for _ in range(n))


class SessionGui:
    """Widgets of one client; ``refresh`` pulls values from the session, ``publish`` pushes live data."""

    def __init__(self, client: viser.ClientHandle, session: LiveSession, labs: LabSource | None = None) -> None:
        self.client = client
        self.session = session
        self.lock = threading.RLock()
        self._quiet = threading.local()
        self.seen_version = -1
        self.layout_model: str | None = None
        self.results_count = -1
        self._warning_key: tuple[str, str] | None = None
        self._plot_key: tuple[Any, ...] = ()
        self._envelope = PlotEnvelope()
        """The plots' points as sent, redone only where the run's rows grew."""
        self._status = ""
        self._says = 0
        """Messages said so far (an action that said nothing leaves the count as it was)."""
        self._error_shown = False
        """Whether the message line shows a refusal."""
        self._verdict = ("", "")
        """(check, its verdict and measured numbers) of the latest run, shown while that check is loaded."""
        self._said_in: str | None = None
        self._said_after = -1
        self._open_loop: bool | None = None
        self.frozen = False
        """Controls locked by the instructor (the class view): every change is refused with a message."""
        self._lab_push = 0
        self._expired = False
        gui = client.gui
        gui.set_panel_label("mmlab · mobile manipulator lab")
        gui.main_panel.set_width(380)
        self._build_status(gui)
        self.labs = labs
        if labs is not None:
            self._build_name(gui)
        with gui.add_folder("Start here", expand_by_default=False):
            self.help_md = gui.add_markdown(START_HERE)
        self.lab_panel = LabPanel(self, gui, labs) if labs is not None else None
        self._build_run(gui)
        self._build_tests(gui)
        self.base_model = BaseModelControls(self, gui)
        self._build_controller(gui)
        self.model_folder = add_model_folder(self, gui)
        self._build_reference(gui)
        self._build_sensor(gui)
        self._build_disturbance(gui)
        self.tuning = add_tuning_folder(self, gui)
        self.identify = add_identify_panel(self, gui)
        self.law_panel = add_law_panel(self, gui)
        self._build_side_panel(gui)
        self.refresh()

    # ----- building ---------------------------------------------------------
    def _build_status(self, gui: Any) -> None:
        self.status_md = gui.add_markdown("…")
        self.freeze_md = gui.add_markdown(f"**{FROZEN_MESSAGE}**", visible=False)  # for as long as the freeze lasts
        self.warning_md = gui.add_markdown("", visible=False)
        self.message_md = gui.add_markdown(BLANK)  # always there: the panel does not jump when a message appears

    def _build_name(self, gui: Any) -> None:
        """The student's display name, asked as the tab opens (the instructor's class view and export show it)."""
        self.name_prompt = gui.add_markdown("👤 **Type your name** below so your instructor can tell who is who.")
        self.name_box = gui.add_text("Your name", "", hint="shown to your instructor (class view, results); "
                                     "1 to 60 characters")
        self.name_box.on_update(self._on_name)

    def _on_name(self, _event: Any) -> None:
        """Save the name (allowed while frozen: it changes no control); a bad one is refused naming the field."""
        if getattr(self._quiet, "on", False) or self.labs is None:
            return
        with self.lock:
            try:
                name = self.labs.set_name(self.session.id, self.name_box.value)
            except ValueError as exc:
                self.say(f"Refused: {exc}", error=True)
                return
            self.name_prompt.visible = False
            self.say(f"Name saved: {name}.")

    def _build_run(self, gui: Any) -> None:
        with gui.add_folder("Run"):
            self.run_buttons = gui.add_button_group("Simulation", RUN_ACTIONS)
            self.run_buttons.on_click(self._choice_handler(self._on_run_action))
            self.speed = gui.add_dropdown("Speed", tuple(forms.SPEED_LABELS), initial_value="1x",
                                          hint="simulated seconds per wall second")
            self.speed.on_update(self._handler(self._on_speed))
            self.follow = gui.add_checkbox("Camera follows the base", True)
            self.download = gui.add_button("Download CSV of the run", icon=viser.Icon.DOWNLOAD)
            self.download.on_click(self._handler(self._on_download))

    def _build_tests(self, gui: Any) -> None:
        self.test_buttons: dict[str, Any] = {}
        with gui.add_folder("Thesis model checks (2.3)"):
            self.check_md = gui.add_markdown("", visible=False)
            for test in VALIDATION_TESTS:
                button = gui.add_button(test.title, hint=f"loads and runs {test.name}")
                button.on_click(self._handler(lambda name=test.name: self._on_test(name)))
                self.test_buttons[test.name] = button
            add_slip_checks(self, gui)

    def _build_controller(self, gui: Any) -> None:
        self.gain_folders: dict[str, Any] = {}
        self.gain_sliders: dict[str, dict[str, Any]] = {}
        self.gain_numbers: dict[str, dict[str, Any]] = {}
        with gui.add_folder("Controller and gains"):
            self.controller = gui.add_dropdown("Controller", tuple(forms.CONTROLLERS), initial_value="PD")
            self.controller.on_update(self._handler(self._on_controller))
            self.pd_note = gui.add_markdown(PD_NOTE)
            self.preset_buttons: dict[str, Any] = {}
            for name in (*forms.GAIN_PRESETS, "reset"):
                label = "Reset gains" if name == "reset" else f"Preset: {name}"
                button = gui.add_button(label, color="gray" if name == "reset" else None)
                button.on_click(self._handler(lambda n=name: self._on_preset(n)))
                self.preset_buttons[name] = button
            for axis in ALL_AXES:
                with gui.add_folder(f"Gains · {AXIS_LABEL[axis]}", expand_by_default=False) as folder:
                    self.gain_folders[axis] = folder
                    self.gain_sliders[axis], self.gain_numbers[axis] = {}, {}
                    for which in ("kp", "kd"):
                        name = which.capitalize()
                        slider = gui.add_slider(f"{name} (log₁₀, 0 = off)", forms.GAIN_LOG_MIN, forms.GAIN_LOG_MAX, 0.01,
                                                forms.GAIN_LOG_MIN, marks=forms.gain_marks(),
                                                hint="decades: 2 = 100, 4 = 10k; the left end is a gain of 0; "
                                                     "type exact or sub-1 values below")
                        number = gui.add_number(name, 0.0, min=0.0, max=MAX_GAIN, step=0.001)
                        what = f"{name} of {AXIS_LABEL[axis]}"
                        slider.on_update(self._handler(lambda a=axis, w=which: self._on_gain_slider(a, w), what=what))
                        number.on_update(self._handler(lambda a=axis, w=which: self._on_gain_number(a, w), what=what))
                        self.gain_sliders[axis][which], self.gain_numbers[axis][which] = slider, number

    def _build_reference(self, gui: Any) -> None:
        self.ref_targets: dict[str, Any] = {}
        with gui.add_folder("Reference", expand_by_default=False):
            self.ref_shape = gui.add_dropdown("Shape", tuple(forms.REFERENCE_SHAPES), initial_value="step")
            self.ref_shape.on_update(self._handler(self._show_reference_fields, guarded=False))
            self.ref_delay = gui.add_number("Starts in (s)", 1.0, min=0.0, max=forms.MAX_REFERENCE_DELAY_S, step=0.1)
            self.ref_tau = gui.add_number("Time constant τ (s)", 0.1, min=0.001, max=100.0, step=0.01)
            self.ref_move = gui.add_number("Move time (s)", 2.0, min=0.01, max=300.0, step=0.1)
            for axis in ALL_AXES:
                self.ref_targets[axis] = gui.add_number(f"Target {AXIS_LABEL[axis]} ({forms.unit(axis)})", 0.0,
                                                        min=-forms.MAX_REFERENCE, max=forms.MAX_REFERENCE, step=0.01)
            self.ref_waypoints = gui.add_text("Waypoints", "waist: 1 0, 3 0.8, 6 -0.4", multiline=True,
                                              hint="one line per axis: 'axis: t q, t q, ...' (t in s of run time)")
            self.ref_apply = gui.add_button("Apply reference")
            self.ref_apply.on_click(self._handler(self._on_reference))

    def _build_sensor(self, gui: Any) -> None:
        with gui.add_folder("Sensors", expand_by_default=False):
            self.noise_on = gui.add_checkbox("Encoder noise", False, hint="quantised encoders with random counts of error")
            self.noise_counts = gui.add_number("Noise (counts)", 3.0, min=0.0, max=10_000.0, step=1.0)
            self.noise_on.on_update(self._handler(self._on_sensor))
            self.noise_counts.on_update(self._handler(self._on_sensor))

    def _build_disturbance(self, gui: Any) -> None:
        with gui.add_folder("Disturbance", expand_by_default=False):
            self.dist_target = gui.add_dropdown("Acts on", tuple(forms.disturbance_targets("mobile_manipulator")))
            self.dist_magnitude = gui.add_number("Magnitude (N or N·m)", 3.0, min=-forms.MAX_DISTURBANCE,
                                                 max=forms.MAX_DISTURBANCE, step=0.1)
            self.dist_direction = gui.add_vector3("Force direction (world)", (1.0, 0.0, 0.0), step=0.1,
                                                  hint="body forces only; normalised")
            self.dist_duration = gui.add_number("Duration (s)", 0.1, min=0.001, max=forms.MAX_PULSE_S, step=0.01)
            self.dist_apply = gui.add_button("Apply now", color="pink")
            self.dist_apply.on_click(self._handler(self._on_disturbance))

    def _build_side_panel(self, gui: Any) -> None:
        self.panel = gui.add_panel()
        self.axis_plots: dict[str, Any] = {}
        self._min_spans: list[tuple[Any, float]] = []
        """Every plot and the smallest y span it shows (its scales change with the run's duration)."""
        self._x_span = float(self.session.scenario.timing.duration)
        with self.panel.add_tab("Live plots", viser.Icon.CHART_LINE):
            for axis in ALL_AXES:
                span = forms.MIN_PLOT_SPAN[forms.unit(axis)]
                self.axis_plots[axis] = gui.add_uplot(
                    _empty(3), _position_series(axis, True), title=f"{AXIS_LABEL[axis]}: position and reference",
                    axes=_axes(forms.unit(axis)), scales=_scales(span, self._x_span), height=PLOT_HEIGHT,
                    padding=PLOT_PADDING)
                self._min_spans.append((self.axis_plots[axis], span))
            # One pair per model, shown by layout: a uPlot whose series change keeps a stale x range in the browser.
            self.error_plots: dict[str, Any] = {}
            self.itae_plots: dict[str, Any] = {}
            self.open_loop_md = gui.add_markdown(f"*{OPEN_LOOP_NOTE}: the controller is off, so there is no "
                                                 "error or ITAE to plot.*", visible=False)
            for model, axes in AXES.items():
                shown = model == "mobile_manipulator"
                self.error_plots[model] = gui.add_uplot(
                    _empty(len(axes) + 1), self._axis_series(axes), title="error = reference − position (m: base linear)",
                    axes=_axes("rad or m"), scales=_scales(forms.MIN_PLOT_SPAN["error"], self._x_span),
                    height=PLOT_HEIGHT + 20, padding=PLOT_PADDING, visible=shown)
                self.itae_plots[model] = gui.add_uplot(
                    _empty(len(axes) + 1), self._axis_series(axes), title="running ITAE (m·s²: base linear)",
                    axes=_axes("rad·s²"), scales=_scales(forms.MIN_PLOT_SPAN["itae"], self._x_span),
                    height=PLOT_HEIGHT + 20, padding=PLOT_PADDING, visible=shown)
                self._min_spans += [(self.error_plots[model], forms.MIN_PLOT_SPAN["error"]),
                                    (self.itae_plots[model], forms.MIN_PLOT_SPAN["itae"])]
        with self.panel.add_tab("Torques", viser.Icon.BOLT):
            gui.add_markdown("**Motor torques** now, per actuator (N·m; wheels: each side's pair).")
            self.torques = TorquePanel(gui)
        with self.panel.add_tab("Results", viser.Icon.TABLE):
            gui.add_markdown("**Finished runs** (newest on the right): compare PD and CTP side by side.")
            self.results_html = gui.add_html(forms.results_html([]))
        self.panel.dock_left()
        self.panel.set_width(470)

    @property
    def error_plot(self) -> Any:
        """The error plot of the model shown."""
        return self.error_plots[self.layout_model or "mobile_manipulator"]

    @property
    def itae_plot(self) -> Any:
        """The running-ITAE plot of the model shown."""
        return self.itae_plots[self.layout_model or "mobile_manipulator"]

    @staticmethod
    def _axis_series(axes: tuple[str, ...]) -> tuple[dict[str, Any], ...]:
        return (_x_series(), *(_series(AXIS_LABEL[a], AXIS_COLOURS[a], 1.5) for a in axes))

    # ----- callback plumbing --------------------------------------------------
    @contextmanager
    def quietly(self) -> Iterator[None]:
        """Set widget values from Python without running their callbacks (this thread only)."""
        previous = getattr(self._quiet, "on", False)
        self._quiet.on = True
        try:
            yield
        finally:
            self._quiet.on = previous

    def _handler(self, action: Callable[[], None], guarded: bool = True, what: str | None = None
                 ) -> Callable[[Any], None]:
        """A widget's callback: silent while values are set from Python; refused, saying which widget, while the
        class is frozen; else the action, its refusal shown in the message line (``guarded``: the widgets then
        show the session's values again)."""
        def handle(event: Any) -> None:
            if getattr(self._quiet, "on", False):
                return
            with self.lock:
                if self.frozen:
                    self.say(frozen_refusal(what or _widget_name(event)))
                    self.refresh()
                    return
                self._run_safely(action, revert=guarded)

        return handle

    def _choice_handler(self, action: Callable[[str], None], guarded: bool = True) -> Callable[[Any], None]:
        """A button group's handler: the option clicked is read as the click's callback starts, before it
        waits for the tab's lock (the group's value is one field: read after another click's work, it could
        already be the next click's option, and this click's action would be lost)."""
        def handle(event: Any) -> None:
            choice = str(event.target.value)
            self._handler(lambda: action(choice), guarded)(event)

        return handle

    def _run_safely(self, action: Callable[[], None], revert: bool) -> None:
        said = self._says
        try:
            action()
        except InputError as exc:
            self.say(f"Refused: {exc}", error=True)
        except ValidationError as exc:
            self.say(f"Refused: {describe_validation_error(exc)}", error=True)
        except (SessionError, ValueError) as exc:
            self.say(f"Refused: {exc}", error=True)
        except Exception as exc:
            log.exception("console callback failed")
            self.say(f"Could not do that ({type(exc).__name__}: {exc})", error=True)
        else:
            self.seen_version = self.session.version
            if self._error_shown and self._says == said:  # a valid value after a refusal: the refusal is stale
                self.say("")
            if self._said_in == "":  # what the action said belongs to the state it made
                self._said_after = self.seen_version
            return
        if revert:
            self.refresh()

    def say(self, text: str, error: bool = False) -> None:
        """Show a message line (errors also as a notification); it is cleared when the session's state changes."""
        self.message_md.content = ("❗ " if error else "") + text if text else BLANK
        self._says += 1
        self._error_shown = error
        self._said_in = "" if text else None  # the state it belongs to: the next published one
        self._said_after = self.seen_version  # ... of this version or later (a frame read before is stale)
        if error:
            self.client.add_notification("Not applied", text, color="red", auto_close_seconds=6.0)

    # ----- actions -------------------------------------------------------------
    def _on_run_action(self, action: str) -> None:
        if action not in RUN_ACTIONS:
            raise InputError(f"unknown action '{action}'")
        if action == "Run":
            status = self.session.snapshot()["status"]
            if status in ("finished", "diverged"):
                raise InputError(f"the run has {status}: press Reset to start it again from rest, then Run")
            self.session.run()
            self.say(self.warning_md.content if self.warning_md.visible else "Running.")
        elif action == "Pause":
            self.session.pause()
            self.say("Paused.")
        else:
            had_check = self.session.test_name is not None
            self.session.reset()
            self.refresh()  # a check's Reset brings back another configuration (model, controller, gains)
            self.say("Reset: the check is unloaded and your controller and gains are back." if had_check
                     else "Reset to the initial state.")

    def _on_speed(self) -> None:
        self.session.set_speed(forms.speed_value(self.speed.value))

    def _on_download(self) -> None:
        trace = self.session.current_trace()
        if trace.t.size < 2 and self.session.results and self.session.store is not None:
            run_id = self.session.results[-1].get("run_id")
            stored = self.session.store.trace(run_id) if run_id else None
            trace = stored if stored is not None else trace
        if trace.t.size < 2:
            raise InputError("nothing to download yet: run the simulation first")
        name = (self.session.test_name or trace.scenario.name).replace(" ", "_")
        text = csv_with_units(trace.to_csv(), tuple(trace.axes))
        self.client.send_file_download(f"mmlab_{name}_{self.session.id}.csv", text.encode(), save_immediately=True)
        self.say(f"Sent {trace.t.size} samples as CSV.")

    def _on_test(self, name: str) -> None:
        self.session.start_test(name)
        self._verdict = ("", "")  # the verdict of the check's previous run goes with it
        self.refresh()
        title = next(t.title for t in ALL_TESTS if t.name == name)
        self.say(f"Running check: {title}. It uses its own controller and gains; Reset brings yours back.")

    def _on_controller(self) -> None:
        kind = forms.controller_kind(self.controller.value)
        if kind == "custom":
            raise InputError("controller: write your law in the 'My controller' folder and press 'Use in this session'")
        self.session.set_controller(kind)
        self.pd_note.visible = kind == "pd"
        self.update_warning()

    def _on_preset(self, name: str) -> None:
        kind, gains = forms.preset_gains(name, self.session.scenario.controller.kind)
        axes = self.session.axes
        self.session.set_gains({a: g for a, g in gains.items() if a in axes})
        if kind != self.session.scenario.controller.kind:
            self.session.set_controller(kind)
        self.refresh()
        what = "default gains" if name == "reset" else f"'{name}'"
        self.say(f"Loaded {what} with {forms.CONTROLLER_LABEL[kind]}.")

    def _on_gain_slider(self, axis: str, which: str) -> None:
        value = forms.slider_to_gain(self.gain_sliders[axis][which].value, axis, which)
        with self.quietly():
            self.gain_numbers[axis][which].value = value
        self._set_gain(axis, which, value)

    def _on_gain_number(self, axis: str, which: str) -> None:
        value = forms.gain_value(self.gain_numbers[axis][which].value, axis, which)
        with self.quietly():
            self.gain_sliders[axis][which].value = forms.gain_to_slider(value)
        self._set_gain(axis, which, value)

    def _set_gain(self, axis: str, which: str, value: float) -> None:
        if axis not in self.session.axes:
            raise InputError(f"the '{self.session.scenario.model}' model has no {AXIS_LABEL[axis]} axis")
        current = self.session.scenario.controller.gains.get(axis)
        gains = current.model_dump() if current is not None else {"kp": 0.0, "kd": 0.0}
        gains[which] = value
        self.session.set_gains({axis: gains})
        self.update_warning()

    def _on_reference(self) -> None:
        snap = self.session.snapshot()
        axes = tuple(snap["axes"])
        specs = forms.reference_specs(
            self.ref_shape.value, axes, {a: self.ref_targets[a].value for a in axes}, snap["t"], self.ref_delay.value,
            self.ref_tau.value, self.ref_move.value, self.ref_waypoints.value, dict(zip(axes, snap["reference"], strict=True)))
        for axis, spec in specs.items():
            self.session.set_reference(axis, spec)
        self.update_warning()
        self.say(f"Reference '{self.ref_shape.value}' applied to {', '.join(AXIS_LABEL[a] for a in specs)}.")

    def _show_reference_fields(self) -> None:
        shape = self.ref_shape.value
        self.ref_tau.visible = shape == "exponential"
        self.ref_move.visible = shape == "min-jerk"
        self.ref_waypoints.visible = shape == "waypoints"
        self.ref_delay.visible = shape not in ("waypoints", "hold")
        axes = AXES[self.layout_model or "mobile_manipulator"]
        for axis, handle in self.ref_targets.items():
            handle.visible = axis in axes and shape not in ("waypoints", "hold")

    def _on_sensor(self) -> None:
        spec = forms.sensor_spec(self.noise_on.value, self.noise_counts.value, self.session.scenario.sensor.seed)
        self.session.set_sensor(spec)
        self.update_warning()

    def _on_disturbance(self) -> None:
        status = self.session.snapshot()["status"]
        if status in ("finished", "diverged"):
            raise InputError(f"Apply now: the run has {status}, so a pulse would act on nothing; press Reset, "
                             "then Run, then Apply now")
        spec = forms.disturbance_spec(self.session.scenario.model, self.dist_target.value, self.dist_magnitude.value,
                                      self.dist_direction.value, self.dist_duration.value)
        placed = self.session.apply_disturbance(spec)
        self.say(f"Disturbance on {self.dist_target.value} from t = {placed.t0:.2f} s to {placed.t1:.2f} s.")

    # ----- pulling from the session ------------------------------------------
    def refresh(self) -> None:
        """Show the session's configuration in every widget (callbacks stay silent)."""
        with self.lock, self.quietly():
            self.seen_version = self.session.version
            self.identify.update_runs()
            sc = self.session.scenario
            self._apply_layout(sc.model)
            self._fit_time_axes(float(sc.timing.duration))
            self.base_model.refresh()
            self.controller.value = forms.CONTROLLER_LABEL[sc.controller.kind]
            self.pd_note.visible = sc.controller.kind == "pd"
            self._show_check_guide(self.session.test_name)
            for axis in sc.axes():
                g = sc.controller.gains.get(axis)
                for which in ("kp", "kd"):
                    value = float(getattr(g, which)) if g is not None else 0.0
                    self.gain_numbers[axis][which].value = value
                    self.gain_sliders[axis][which].value = forms.gain_to_slider(value)
                spec = sc.reference.get(axis)
                if spec is not None and spec.kind not in ("hold", "ramp", "waypoints"):
                    self.ref_targets[axis].value = float(spec.target)
            kinds = [sc.reference[a].kind for a in sc.axes() if a in sc.reference]
            if kinds and kinds[0] in forms.REFERENCE_LABEL:
                self.ref_shape.value = forms.REFERENCE_LABEL[kinds[0]]
            self._show_reference_fields()
            self.noise_on.value = sc.sensor.kind == "encoder"
            self.noise_counts.value = float(sc.sensor.noise_counts)
            self.speed.value = forms.speed_label(self.session.speed)
            self.model_folder.refresh()
            key = (type(self.session).__name__, sc.model_dump_json(include={"model", "params", "controller", "sensor",
                                                                             "timing", "reference"}))
            if key != self._warning_key:  # the check linearises the loop twice: only when its inputs changed
                self._warning_key = key
                self.update_warning()

    def _verdict_of(self, test: str | None) -> str:
        """The latest run's verdict when it was a run of the check ``test`` (empty otherwise)."""
        name, line = self._verdict
        return line if test is not None and name == test else ""

    def _show_check_guide(self, test: str | None) -> None:
        """What the loaded check should show, and beside it the verdict of its run with the measured numbers."""
        guide = check_guide(test)
        verdict = self._verdict_of(test)
        text = f"{guide}  \n{verdict}" if guide and verdict else guide or verdict
        self.check_md.content, self.check_md.visible = text or BLANK, bool(text)

    def _apply_layout(self, model: str) -> None:
        """Show the widgets and plots of the model's axes only."""
        if model == self.layout_model:
            return
        axes = AXES[model]
        with self.client.atomic():
            for axis in ALL_AXES:
                self.gain_folders[axis].visible = axis in axes
                self.axis_plots[axis].visible = axis in axes
            self._show_error_plots(model, bool(self._open_loop))
            options = tuple(forms.disturbance_targets(model))
            self.dist_target.options = options
            if self.dist_target.value not in options:
                self.dist_target.value = options[0]
        self.layout_model = model
        self._plot_key = ()

    def _fit_time_axes(self, duration: float) -> None:
        """Every plot's time axis from 0 to the run's duration (a check lasts 10 or 30 s, a run 20)."""
        if duration == self._x_span:
            return
        self._x_span = duration
        with self.client.atomic():
            for handle, span in self._min_spans:
                handle.scales = _scales(span, duration)

    def _show_error_plots(self, model: str, open_loop: bool) -> None:
        for name in AXES:
            self.error_plots[name].visible = self.itae_plots[name].visible = name == model and not open_loop
        self.open_loop_md.visible = open_loop

    def update_warning(self) -> None:
        """Discrete-loop stability of the current gains, now and at the targets."""
        try:
            text = forms.loop_warning(self.session.scenario, self.session.snapshot()["position"])
        except Exception as exc:  # the check is advice; never let it break a callback
            log.exception("stability check failed")
            text = f"stability check unavailable: {exc}"
        self.warning_md.content = f"⚠️ **Gains too stiff for the discrete loop.** {text}" if text else ""
        self.warning_md.visible = bool(text)

    # ----- publishing -----------------------------------------------------------
    def refresh_if_changed(self, version: int) -> None:
        """Refresh when the session moved past the last version this GUI saw (a change made elsewhere)."""
        if version <= self.seen_version:
            return
        with self.lock:
            if version > self.seen_version:
                self.refresh()

    def publish_status(self, snap: dict[str, Any]) -> None:
        self.refresh_if_changed(snap["version"])
        n = len(self.session.results)
        if n != self.results_count:
            latest = self.session.results[-1] if n else None
            self._verdict = (str(latest["name"]), forms.verdict_line(latest)) if latest else ("", "")
            self._show_check_guide(snap["test"])
        text = forms.status_markdown(snap)
        verdict = self._verdict_of(snap["test"])
        if verdict and snap["status"] not in ("running", "ready"):
            text += "  \n" + verdict
        if self._expired:
            text = "**This session has ended** (idle too long or closed). Reload the page for a new one."
        if text != self._status:
            self.status_md.content = text
            self._status = text
        if snap["version"] < self._said_after:
            pass  # a frame read before the message's action: it says nothing of the state the message is about
        elif self._said_in == "":
            self._said_in = snap["status"]
        elif self._said_in is not None and snap["status"] != self._said_in:
            self.say("")  # the message was about the state before this one
        self.torques.update(snap["model"], snap)
        open_loop = snap["controller"] == "none"
        if open_loop != self._open_loop:
            self._open_loop = open_loop
            self._show_error_plots(self.layout_model or snap["model"], open_loop)
            for axis, handle in self.axis_plots.items():  # no reference line where there is none
                handle.series = _position_series(axis, not open_loop)
        if n != self.results_count:
            self.results_html.content = forms.results_html(self.session.results)
            if n > self.results_count >= 0:
                self._announce(self.session.results[-1])
            self.results_count = n

    def _announce(self, result: dict[str, Any]) -> None:
        test = result.get("test")
        verdict = "" if not test else (" — check passed" if test["passed"] else " — check FAILED")
        self.client.add_notification(f"Run {result['status']}{verdict}", f"{result['name']}: see the Results tab.",
                                     color="green" if result["status"] == "finished" else "red", auto_close_seconds=6.0)

    def apply_class(self, settings: dict[str, Any]) -> None:
        """The class view's settings: freeze or unfreeze the controls, open a lab pushed to every tab."""
        frozen = bool(settings.get("frozen"))
        if frozen != self.frozen:
            self.frozen = frozen
            self.freeze_md.visible = frozen
            self.say(FROZEN_MESSAGE if frozen else "Controls are yours again.")
        push, lab = int(settings.get("lab_push") or 0), settings.get("lab")
        if push != self._lab_push:
            self._lab_push = push
            if lab and self.lab_panel is not None:
                with self.lock:
                    self.lab_panel.open(str(lab))
                self.say(f"Your instructor opened a lab: {self.lab_panel.lab.title if self.lab_panel.lab else lab}.")

    def mark_expired(self) -> None:
        self._expired = True

    def publish_plots(self, window: np.ndarray) -> None:
        """The run's plot rows [t, positions, references, errors, ITAE] (the whole run) into the uPlots, thinned to
        their pixels (:class:`~app.console.plot_envelope.PlotEnvelope`)."""
        model = self.layout_model or "mobile_manipulator"
        axes = AXES[model]
        nv = len(axes)
        if window.ndim != 2 or window.shape[1] != 1 + 4 * nv or window.shape[0] == 0:
            return
        key = (model, window.shape[0], float(window[-1, 0]), float(window[0, 0]))
        if key == self._plot_key:
            return
        self._plot_key = key
        column = np.ascontiguousarray(self._envelope.update(window, self._x_span).T)  # what the pixels can show, float32
        t = column[0]
        col = {name: i for i, name in enumerate(axes)}
        with self.client.atomic():
            for axis in axes:
                i = col[axis]
                set_plot_data(self.axis_plots[axis], (t, column[1 + i], column[1 + nv + i]))
            set_plot_data(self.error_plot, (t, *(column[1 + 2 * nv + i] for i in range(nv))))
            set_plot_data(self.itae_plot, (t, *(column[1 + 3 * nv + i] for i in range(nv))))


def _widget_name(event: Any) -> str:
    """The label of the widget an event came from (a button group's: its label and the option clicked)."""
    target = getattr(event, "target", None)
    label = str(getattr(target, "label", "") or "that control")
    if isinstance(target, viser.GuiButtonGroupHandle):
        return f"{label} · {target.value}"
    return label


def frozen_refusal(what: str) -> str:
    """The message line when a frozen tab refuses ``what``."""
    return f"🔒 Refused: {what} — the instructor has frozen the controls (the widgets show what is in force)."


def build_session_gui(client: viser.ClientHandle, session: LiveSession, labs: LabSource | None = None) -> SessionGui:
    """Build one tab's GUI for ``session`` (with a Lab folder when given the labs)."""
    return SessionGui(client, session, labs)


def show_lab_full(client: viser.ClientHandle, reason: str) -> None:
    """A modal instead of a GUI when no session can be created."""
    with client.gui.add_modal("The lab is full"):
        client.gui.add_markdown(f"{reason}\n\nEvery browser tab runs its own robot. Close an unused tab, "
                                "or reload this page in a few minutes.")

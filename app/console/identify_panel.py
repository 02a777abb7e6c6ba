"""The console's "Identify model" folder: identify the robot's parameters from this session's stored runs,
show them, and use them as the CTP's model (``controller.model_params``) of the session.

The identification (:func:`app.lab.identification.identify`, which calls :mod:`experiments.identification`)
runs on a background thread, one at a time in the whole console (:data:`ONE_AT_A_TIME`: a second tab is
told to wait), never on viser's event loop, within the REST route's sample limits; the traces
come from the run store (over the link in a console process of its own). Refusals go to the tab's
message line.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import viser

from app.console.background import BackgroundWork
from app.console.forms import InputError
from app.console.panel_owner import PanelOwner
from app.lab.identification import Gathered, IdentifyInputError, check_size, identify, model_overlay, run_log
from experiments.shipped_scenarios import load_named, scenario_names
from robot.params import load_params

log = logging.getLogger(__name__)
ONE_AT_A_TIME = threading.Semaphore(1)
"""At most one identification runs in the console process (they are CPU-bound and outside the job queue)."""

FOLDER_TITLE = "Identify model"
ALL_RUNS = "All stored runs"
NO_RUNS = "(no stored run yet)"


def parameter_table(result: dict[str, Any]) -> str:
    """Markdown table of an identification's parameters: value ± standard error, truth where known."""
    rows = ["| parameter | identified | ± std. error | truth |", "|---|---|---|---|"]
    for p in result["identification"]["parameters"]:
        value = "not identifiable" if p["value"] is None else f"{p['value']:.5g}"
        se = "" if p["std_error"] is None else f"{p['std_error']:.2g}"
        truth = "" if p["truth"] is None else f"{p['truth']:.5g}"
        rows.append(f"| {p['name']} | {value} | {se} | {truth} |")
    cond = result.get("condition_number")
    if cond is not None:
        rows += ["", f"Arm regressor condition number: {cond:.4g}"]
    notes = result["identification"].get("notes", [])
    rows += [f"* {n}" for n in notes]
    return "\n".join(rows)


FIRST_SCENARIO = "identify_arm_excitation"
"""The shipped scenario offered first: torques that excite the arm (what identification needs)."""


def shipped_scenarios() -> tuple[str, ...]:
    """The shipped scenarios' names, the excitation one first."""
    names = scenario_names()
    return (FIRST_SCENARIO, *(n for n in names if n != FIRST_SCENARIO)) if FIRST_SCENARIO in names else tuple(names)


def diagnostics(result: dict[str, Any]) -> tuple[bool | None, list[dict[str, Any]]]:
    """(passed, checks) of an identification's diagnostics; passed is None when it carries none (not taken
    as passed)."""
    for where in (result, result.get("identification") or {}):
        if "diagnostics_passed" in where:
            return bool(where["diagnostics_passed"]), list(where.get("diagnostics") or [])
    return None, []


def diagnostics_text(passed: bool | None, checks: list[dict[str, Any]]) -> str:
    """What the panel says of the diagnostics: a warning listing the failed checks, their pass, or none."""
    if passed is None:
        return "ℹ️ **No diagnostics available** for this identification: check the standard errors before using it."
    lines = [f"* {'✓' if c.get('passed') else '✗'} {c.get('name', '?')}: {c.get('detail', '')}" for c in checks]
    if passed:
        return "\n".join(["✅ **Diagnostics passed.**", *lines])
    return "\n".join(["⚠️ **Diagnostics failed: this model is not offered as the CTP's.** "
                      "Identify from a run that excites every parameter (e.g. `identify_arm_excitation`).", *lines])


def current_value(scenario: Any, key: str) -> Any:
    """What the CTP's model has now for a dotted key: its ``model_params`` entry, else the params file's."""
    if key in scenario.controller.model_params:
        return scenario.controller.model_params[key]
    value: Any = load_params(scenario.params)
    for part in key.split("."):
        value = value[part] if isinstance(value, dict) else getattr(value, part, None)
        if value is None:
            return None
    return value


def _fmt(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return f"{value:.5g}" if isinstance(value, float) else str(value)


def diff_table(scenario: Any, overlay: dict[str, Any]) -> str:
    """Markdown table of what "Use as the CTP model" changes: each key, the model's value now, the new one."""
    rows = ["| CTP model | now | identified | change |", "|---|---|---|---|"]
    for key in sorted(overlay):
        now, new = current_value(scenario, key), overlay[key]
        change = ""
        if isinstance(now, (int, float)) and isinstance(new, (int, float)) and now:
            change = f"{100.0 * (float(new) - float(now)) / abs(float(now)):+.1f} %"
        rows.append(f"| {key} | {_fmt(now)} | {_fmt(new)} | {change} |")
    return "\n".join(rows)


def run_label(index: int, result: dict[str, Any]) -> str:
    return f"#{index + 1} {result.get('name') or 'run'} ({result.get('status', '?')}, {result['run_id']})"


class IdentifyPanel(BackgroundWork):
    """Widgets and background identification of one tab; ``owner`` is the tab (:class:`~app.console.panel_owner.PanelOwner`)."""

    def __init__(self, owner: PanelOwner, gui: Any) -> None:
        self.owner = owner
        self.session = owner.session
        self.result: dict[str, Any] | None = None
        self.error: str | None = None
        self._choices: dict[str, list[str]] = {}
        with gui.add_folder(FOLDER_TITLE, expand_by_default=False) as self.folder:
            self.intro_md = gui.add_markdown(
                "Learn the robot's masses and friction from this session's stored runs (a run with torques "
                "that excite the arm: e.g. the scenario `identify_arm_excitation`), then use them as the CTP's "
                "model.")
            names = shipped_scenarios()
            self.scenario = gui.add_dropdown("Shipped scenario", names, initial_value=names[0],
                                             hint="loads it into this session (Reset and Run it, then identify)")
            self.load = gui.add_button("Load scenario", color="gray")
            self.load.on_click(owner._handler(self._on_load))
            self.runs = gui.add_dropdown("Runs", (NO_RUNS,), initial_value=NO_RUNS,
                                         hint="the session's finished runs stored in the run store")
            self.refresh_runs = gui.add_button("Refresh run list", color="gray")
            self.refresh_runs.on_click(owner._handler(self.update_runs, guarded=False))
            self.robot_log = gui.add_checkbox("Runs on the robots (torques not applied)", False,
                                              hint="only each axis's lag behind the reference is identified")
            self.com = gui.add_checkbox("Also the COMs along the links (slower)", False,
                                        hint="where the shoulder's and the elbow's centre of mass lie")
            self.start = gui.add_button("Identify", icon=viser.Icon.PLAYER_PLAY)
            self.start.on_click(owner._handler(self._on_start, guarded=False))
            self.table_md = gui.add_markdown("", visible=False)
            self.diagnostics_md = gui.add_markdown("", visible=False)
            self.use = gui.add_button("Use as the CTP model", disabled=True,
                                      hint="shows what it changes first; then confirm")
            self.use.on_click(owner._handler(self._on_use))
            self.diff_md = gui.add_markdown("", visible=False)
            self.confirm = gui.add_button("Confirm: use this model", visible=False, color="pink",
                                          hint="sets controller.model_params of this session (it is reset)")
            self.confirm.on_click(owner._handler(self._on_confirm))
        self.update_runs()

    def _on_load(self) -> None:
        """Load the shipped scenario chosen into the session (Run runs it)."""
        name = str(self.scenario.value)
        try:
            scenario = load_named(name)
        except KeyError as exc:
            raise InputError(f"shipped scenario: {exc.args[0]}") from None
        if self.session.test_name is not None:
            self.session.reset()  # a loaded check first gives the student's configuration back
        self.session.load(scenario)
        self.owner.refresh()
        self.owner.say(f"Loaded the scenario '{name}' ({scenario.timing.duration:g} s): press Run, let it finish, "
                       "then Refresh run list and Identify.")

    def update_runs(self) -> None:
        """Offer the session's stored runs (newest last) and "all" in the dropdown."""
        stored = self.session.stored_runs()
        choices: dict[str, list[str]] = {}
        if stored:
            choices[ALL_RUNS] = [r["run_id"] for r in stored]
            for r in reversed(stored):
                choices[run_label(r["index"], r)] = [r["run_id"]]
        else:
            choices[NO_RUNS] = []
        self._choices = choices
        keep = self.runs.value if self.runs.value in choices else next(iter(choices))
        self.runs.options = tuple(choices)
        self.runs.value = keep

    def chosen(self) -> list[str]:
        """Run ids the dropdown names (InputError when there is none)."""
        ids = self._choices.get(self.runs.value)
        if not ids:
            raise InputError("runs: this session has no stored run yet: finish a run (e.g. identify_arm_excitation) first")
        return list(ids)

    def _on_start(self) -> None:
        if self.running:
            raise InputError("an identification is already running in this tab; wait for it to finish")
        ids = self.chosen()
        if not ONE_AT_A_TIME.acquire(blocking=False):
            raise InputError("another tab is identifying a model right now; try again in a few seconds")
        robot = bool(self.robot_log.value)
        self.result = self.error = None
        self.use.disabled = True
        self.use.visible = True
        self._hide_diff()
        self.diagnostics_md.visible = False
        self.table_md.content = f"Identifying from {len(ids)} run(s)…"
        self.table_md.visible = True
        try:
            self._start(self._identify_once, (ids, robot, bool(self.com.value)), f"mmlab-identify-{self.session.id}")
        except BaseException:
            ONE_AT_A_TIME.release()
            raise
        self.owner.say(f"Identification started on {len(ids)} run(s).")

    def _identify_once(self, ids: list[str], robot: bool, com: bool) -> None:
        try:
            self._identify(ids, robot, com)
        finally:
            ONE_AT_A_TIME.release()

    def _identify(self, ids: list[str], robot: bool, com: bool = False) -> None:
        """Background thread: read the runs, identify, show the table."""
        try:
            read = [run_log(self.session.store, rid, f"run {i + 1}") for i, rid in enumerate(ids)]
            check_size([lg for lg, _ in read], com)
            truths = {repr(sorted(params.items())) for _, params in read}
            truth = read[0][1] if len(truths) == 1 and not robot else None
            result = identify(Gathered([lg for lg, _ in read], truth), robot_log=robot, com=com)
        except (IdentifyInputError, ValueError) as exc:
            self._failed(str(exc))
            return
        except Exception as exc:
            log.exception("identification failed")
            self._failed(f"{type(exc).__name__}: {exc}")
            return
        self.show(result)

    def show(self, result: dict[str, Any]) -> None:
        """An identification's result: its table, its diagnostics, and "use" only if they did not fail."""
        with self.owner.lock:
            self.result = result
            self.table_md.content = parameter_table(result)
            passed, checks = diagnostics(result)
            self.diagnostics_md.content, self.diagnostics_md.visible = diagnostics_text(passed, checks), True
            self.use.visible = passed is not False  # no "use" for a model whose diagnostics fail
            self.use.disabled = passed is False or not model_overlay(result)
            if passed is False:
                self.owner.say("Identification done, but its diagnostics failed: the model is not offered for use.",
                               error=True)
            else:
                self.owner.say("Identification done." if model_overlay(result)
                               else "Identification done: nothing the CTP's model could use was identified.")

    def _failed(self, message: str) -> None:
        with self.owner.lock:
            self.error = message
            self.table_md.content = f"❗ {message}"
            self.owner.say(f"Identification refused: {message}", error=True)

    def _usable(self) -> dict[str, Any]:
        if self.result is None:
            raise InputError("no identification yet: pick runs and press Identify")
        if diagnostics(self.result)[0] is False:
            raise InputError("the identification's diagnostics failed: its model is not used")
        overlay = model_overlay(self.result)
        if not overlay:
            raise InputError("the identification gave no parameter the model could use")
        return overlay

    def _hide_diff(self) -> None:
        self.diff_md.visible = self.confirm.visible = False

    def _on_use(self) -> None:
        """Show what using the model would change; the confirm button applies it."""
        overlay = self._usable()
        self.diff_md.content = ("**What changes** (the CTP's model only; the simulated robot stays as it is; "
                                "the session is reset):\n\n" + diff_table(self.session.scenario, overlay))
        self.diff_md.visible = self.confirm.visible = True
        self.owner.say("Check what changes below, then press 'Confirm: use this model'.")

    def _on_confirm(self) -> None:
        overlay = self._usable()
        self._hide_diff()
        self.session.set_model_params(overlay)
        self.owner.refresh()
        kind = self.session.scenario.controller.kind
        note = "" if kind.startswith("ctp") else " It takes effect with a CTP controller (the session runs PD)."
        self.owner.say(f"The CTP's model now uses the identified {', '.join(sorted(overlay))}; the session is reset.{note}")


def add_identify_panel(owner: PanelOwner, gui: Any) -> IdentifyPanel:
    """Build the "Identify model" folder into ``gui`` (inside the tab's main panel)."""
    return IdentifyPanel(owner, gui)

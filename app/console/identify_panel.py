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
from typing import TYPE_CHECKING, Any

import viser

from app.console.background import BackgroundWork
from app.console.forms import InputError
from app.lab.identification import Gathered, IdentifyInputError, check_size, identify, model_overlay, run_log

if TYPE_CHECKING:
    from app.console.gui import SessionGui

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


def run_label(index: int, result: dict[str, Any]) -> str:
    return f"#{index + 1} {result.get('name') or 'run'} ({result.get('status', '?')}, {result['run_id']})"


class IdentifyPanel(BackgroundWork):
    """Widgets and background identification of one tab; ``owner`` is the tab's :class:`SessionGui`."""

    def __init__(self, owner: SessionGui, gui: Any) -> None:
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
            self.use = gui.add_button("Use as the CTP model", disabled=True,
                                      hint="sets controller.model_params of this session (it is reset)")
            self.use.on_click(owner._handler(self._on_use))
        self.update_runs()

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
        with self.owner.lock:
            self.result = result
            self.table_md.content = parameter_table(result)
            self.use.disabled = not model_overlay(result)
            self.owner.say("Identification done." if model_overlay(result)
                           else "Identification done: nothing the CTP's model could use was identified.")

    def _failed(self, message: str) -> None:
        with self.owner.lock:
            self.error = message
            self.table_md.content = f"❗ {message}"
            self.owner.say(f"Identification refused: {message}", error=True)

    def _on_use(self) -> None:
        if self.result is None:
            raise InputError("no identification yet: pick runs and press Identify")
        overlay = model_overlay(self.result)
        if not overlay:
            raise InputError("the identification gave no parameter the model could use")
        self.session.set_model_params(overlay)
        self.owner.refresh()
        kind = self.session.scenario.controller.kind
        note = "" if kind.startswith("ctp") else " It takes effect with a CTP controller (the session runs PD)."
        self.owner.say(f"The CTP's model now uses the identified {', '.join(sorted(overlay))}; the session is reset.{note}")


def add_identify_panel(owner: SessionGui, gui: Any) -> IdentifyPanel:
    """Build the "Identify model" folder into ``gui`` (inside the tab's main panel)."""
    return IdentifyPanel(owner, gui)

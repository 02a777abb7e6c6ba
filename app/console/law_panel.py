"""The console's "My controller" folder: write a control law (docs/custom_law.md), check it (errors with line
and column), use it in the session, and run the session's scenario with it beside PD and CTP (ITAE per axis
side by side).

The law is checked by :func:`sim.custom_law.check_law` (nothing of it runs as Python). "Run beside PD and
CTP" runs the same scenario (reference, gains, limits, sensor, seed) three ways on a background thread of
the tab, one such comparison at a time in the console (:data:`ONE_AT_A_TIME`), each run bounded by the
scenario's duration (at most :data:`MAX_COMPARE_S` simulated seconds).
"""

from __future__ import annotations

import html
import logging
import threading
from typing import Any

import viser

from app.console.background import BackgroundWork
from app.console.forms import InputError
from app.console.panel_owner import PanelOwner
from sim.custom_law import FUNCTIONS, INPUTS, MATRICES, MODEL, SCALARS, LawError, check_law
from sim.scenario import Scenario

log = logging.getLogger(__name__)
ONE_AT_A_TIME = threading.Semaphore(1)
"""At most one three-way comparison runs in the console process (CPU-bound, outside the job queue)."""
FOLDER_TITLE = "My controller"
MAX_COMPARE_S = 60.0
"""Longest scenario "Run beside PD and CTP" runs (simulated s, three times)."""
STARTER = "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + friction*qd\n"
BESIDE = (("my law", "custom"), ("PD", "pd"), ("CTP", "ctp_wholebody"))


def names_markdown() -> str:
    """The names and functions a law can use, one line each."""
    lines = [f"* `{k}`: {v}" for k, v in {**INPUTS, **MATRICES, **SCALARS}.items()]
    lines += [f"* `{v.split(':')[0]}`: {v.split(': ', 1)[1]}" for v in MODEL.values()]
    lines.append("* functions: " + ", ".join(f"`{f}`" for f in FUNCTIONS))
    return "End with `tau = ...` (one generalized force per axis). Names:\n\n" + "\n".join(lines)


def error_markdown(exc: LawError) -> str:
    where = f"line {exc.line}, column {exc.column}: " if exc.line else ""
    return f"❗ {where}{exc.message}"


def comparison_html(axes: tuple[str, ...], rows: list[tuple[str, str, dict[str, Any]]]) -> str:
    """A table: one row per axis, the ITAE of each law side by side (and each run's status)."""
    head = "<tr><th style='text-align:left'>axis</th>" + "".join(f"<th>{html.escape(n)} ITAE</th>" for n, _, _ in rows)
    head += "</tr>"
    body = []
    for a in axes:
        cells = []
        for _, status, metrics in rows:
            itae = metrics.get(a, {}).get("itae") if status == "finished" else None
            cells.append(f"<td>{itae:.4g}</td>" if isinstance(itae, float) else f"<td>{html.escape(status)}</td>")
        body.append(f"<tr><td>{html.escape(a)}</td>{''.join(cells)}</tr>")
    style = "font-size:0.85em;border-collapse:collapse;width:100%"
    return (f"<table style='{style}' border='1' cellpadding='3'>{head}{''.join(body)}</table>"
            "<p style='font-size:0.75em;opacity:0.7'>The same scenario, gains, limits and sensor for the three; "
            "ITAE in rad·s² (m·s² for the base's path), lower is better.</p>")


class LawPanel(BackgroundWork):
    """Widgets of one tab's "My controller" folder; ``owner`` is the tab (:class:`~app.console.panel_owner.PanelOwner`)."""

    def __init__(self, owner: PanelOwner, gui: Any) -> None:
        self.owner = owner
        self.session = owner.session
        self.rows: list[tuple[str, str, dict[str, Any]]] = []
        with gui.add_folder(FOLDER_TITLE, expand_by_default=False) as self.folder:
            self.code = gui.add_text("Law", STARTER, multiline=True, hint="assignments ending in tau = ...")
            self.error_md = gui.add_markdown("", visible=False)
            self.check = gui.add_button("Check", color="gray")
            self.check.on_click(owner._handler(self._on_check, guarded=False))
            self.use = gui.add_button("Use in this session", icon=viser.Icon.CHECK,
                                      hint="controller kind 'custom' from the next control period")
            self.use.on_click(owner._handler(self._on_use))
            self.beside = gui.add_button("Run beside PD and CTP", icon=viser.Icon.PLAYER_PLAY,
                                         hint="the session's scenario three ways, ITAE side by side")
            self.beside.on_click(owner._handler(self._on_beside, guarded=False))
            self.table = gui.add_html("", visible=False)
            with gui.add_folder("Names and functions", expand_by_default=False):
                gui.add_markdown(names_markdown())

    def law(self) -> str:
        """The field's law, checked for the session's model (error shown, InputError, when refused)."""
        text = str(self.code.value)
        try:
            check_law(text, len(self.session.scenario.axes()))
        except LawError as exc:
            self.error_md.content = error_markdown(exc)
            self.error_md.visible = True
            raise InputError(f"law: {exc}") from None
        self.error_md.visible = False
        return text

    def _on_check(self) -> None:
        self.law()
        self.owner.say("The law passes every check.")

    def _on_use(self) -> None:
        self.session.set_controller("custom", self.law())
        self.owner.refresh()
        self.owner.say("The session now runs your law.")

    def scenarios(self, law: str) -> list[tuple[str, Scenario]]:
        """The session's scenario with the law, PD and CTP as its controller (InputError when too long)."""
        base = self.session.scenario
        if base.timing.duration > MAX_COMPARE_S:
            raise InputError(f"the scenario lasts {base.timing.duration:g} s; the comparison runs at most "
                             f"{MAX_COMPARE_S:g} s")
        data = base.model_dump()
        out = []
        for label, kind in BESIDE:
            data["controller"] = {**data["controller"], "kind": kind, "law": law if kind == "custom" else None}
            out.append((label, Scenario.model_validate(data)))
        return out

    def _on_beside(self) -> None:
        if self.running:
            raise InputError("a comparison is already running in this tab; wait for it to finish")
        runs = self.scenarios(self.law())
        if not ONE_AT_A_TIME.acquire(blocking=False):
            raise InputError("another tab is running a comparison right now; try again in a few seconds")
        try:
            self._start(self._compare_once, (runs,), f"mmlab-law-{self.session.id}")
        except BaseException:
            ONE_AT_A_TIME.release()
            raise
        self.owner.say("Running your law, PD and CTP…")

    def _compare_once(self, runs: list[tuple[str, Scenario]]) -> None:
        try:
            self.compare(runs)
        finally:
            ONE_AT_A_TIME.release()

    def compare(self, runs: list[tuple[str, Scenario]]) -> None:
        """Run the three scenarios and show their ITAE (called on the background thread)."""
        from sim.simulation import run_scenario

        try:
            rows = []
            for label, sc in runs:
                trace = run_scenario(sc)
                rows.append((label, trace.status, trace.metrics()["axes"] if trace.status == "finished" else {}))
        except Exception as exc:
            log.exception("law comparison failed")
            with self.owner.lock:
                self.owner.say(f"The comparison failed ({type(exc).__name__}: {exc})", error=True)
            return
        with self.owner.lock:
            self.rows = rows
            self.table.content = comparison_html(runs[0][1].axes(), rows)
            self.table.visible = True
            self.owner.say("Comparison done: ITAE side by side below the buttons.")


def add_law_panel(owner: PanelOwner, gui: Any) -> LawPanel:
    """Build the "My controller" folder into ``gui`` (inside the tab's main panel)."""
    return LawPanel(owner, gui)

"""Torque per actuator, as the session's snapshot reports it: commanded (``actuator_commanded``), and
applied with a saturation mark where the snapshot carries them (``applied_torque``, ``saturated``: one
value per actuator; the simulator does, the robots take no torque).

Redrawn only when a value shown changes (0.01 N·m), at the console's plot rate."""

from __future__ import annotations

import html
from typing import Any

from robot.model.axes import ACTUATORS

ACTUATOR_LABEL = {"tau_r": "right wheels", "tau_l": "left wheels", "tau1": "waist (τ1)", "tau2": "shoulder (τ2)",
                  "tau3": "elbow (τ3)"}


def torque_html(model: str, snap: dict[str, Any]) -> str:
    """A table: actuator, commanded N·m, and applied N·m with ⚠ where it saturates (when reported)."""
    names = ACTUATORS[model]
    commanded = list(snap.get("actuator_commanded") or snap.get("actuator") or [])
    applied = snap.get("applied_torque")
    saturated = snap.get("saturated")
    if len(commanded) != len(names):
        return "<p style='font-size:0.85em;opacity:0.7'>No torques yet: press Run.</p>"
    has_applied = applied is not None and len(applied) == len(names)
    head = "<tr><th style='text-align:left'>actuator</th><th>commanded (N·m)</th>"
    head += "<th>applied (N·m)</th></tr>" if has_applied else "</tr>"
    rows = []
    for i, name in enumerate(names):
        cells = f"<td>{html.escape(ACTUATOR_LABEL.get(name, name))}</td><td>{commanded[i]:+.2f}</td>"
        if has_applied:
            mark = " <b style='color:#c92a2a'>⚠ saturated</b>" if saturated is not None and bool(saturated[i]) else ""
            cells += f"<td>{float(applied[i]):+.2f}{mark}</td>"
        rows.append(f"<tr>{cells}</tr>")
    note = ("" if has_applied else "<p style='font-size:0.75em;opacity:0.7'>Applied torque and saturation appear here "
            "once the simulation models actuator limits; until then the motors apply what is commanded.</p>")
    style = "font-size:0.85em;border-collapse:collapse;width:100%"
    return f"<table style='{style}' border='1' cellpadding='3'>{head}{''.join(rows)}</table>{note}"


class TorquePanel:
    """The "Torques" tab's table, redrawn when what it shows changes."""

    def __init__(self, gui: Any) -> None:
        self.html = gui.add_html(torque_html("mobile_manipulator", {}))
        self._shown = ""

    def update(self, model: str, snap: dict[str, Any]) -> None:
        text = torque_html(model, snap)
        if text != self._shown:
            self.html.content = text
            self._shown = text

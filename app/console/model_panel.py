"""The console's "Model error and actuator limits" folder: the model CTP believes in (``model_scale``,
``model_params``: the plant keeps the true robot) and the actuators' saturation (``torque_limits`` per
actuator in N·m, or the robot's own peak torques, ``robot_torque_limits``), as labs 3 and 4 ask.

Applying loads the session's scenario with the new controller fields (the run restarts from its
initial state); values are checked before anything changes, refusals go to the tab's message line
naming the field. Nothing is computed here: the simulator reads these fields.
"""

from __future__ import annotations

import math
from typing import Any

import yaml
from pydantic import ValidationError

from app.console.forms import InputError
from app.console.panel_owner import PanelOwner
from app.console.torque_panel import ACTUATOR_LABEL
from robot.model.axes import ACTUATORS
from robot.params import load_params
from sim.build import robot_torque_limits
from sim.scenario import ControllerSpec, describe_validation_error

FOLDER_TITLE = "Model error and actuator limits"
MAX_LIMIT = 1.0e4
"""Largest torque limit the folder takes (N·m); 0 means none."""
NOTE = ("CTP's own model: its masses, inertias and friction times the **model scale** (1 = perfect), and "
        "single parameters it gets wrong (`arm.m3 = 1.5; base.mass = 20`). The robot itself is unchanged. "
        "**Torque limits** saturate each actuator (N·m, 0 = none). Apply restarts the run.")


def parse_model_params(text: str) -> dict[str, Any]:
    """``"arm.m3 = 1.5; arm.friction = [0.5, 0.5, 0.5]"`` (``;`` or new lines) -> ``{"arm.m3": 1.5, ...}``;
    keys and values are checked against the robot's parameter file (InputError naming the key)."""
    out: dict[str, Any] = {}
    for part in text.replace("\n", ";").split(";"):
        if not part.strip():
            continue
        key, sep, value = part.partition("=")
        key = key.strip()
        if not sep or not key:
            raise InputError(f"model parameters: '{part.strip()}' is not 'name = value' (e.g. arm.m3 = 1.5)")
        try:
            out[key] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise InputError(f"model parameters: {key}: '{value.strip()}' is not a number or a list") from None
    try:
        load_params(out)
    except KeyError as exc:
        raise InputError(f"model parameters: {exc.args[0] if exc.args else exc!s}") from None
    except ValidationError as exc:
        raise InputError(f"model parameters: {describe_validation_error(exc)}") from None
    return out


def format_model_params(params: dict[str, Any]) -> str:
    return "; ".join(f"{k} = {v}" for k, v in params.items())


def controller_with(spec: ControllerSpec, scale: float, params: dict[str, Any], limits: dict[str, float],
                    robot_limits: bool) -> ControllerSpec:
    """``spec`` with the CTP model's scale and parameters and the torque limits (0 = no limit) replaced."""
    if not (math.isfinite(scale) and 0.0 < scale <= 10.0):
        raise InputError(f"model scale: {scale:g} is not in (0, 10]")
    for name, value in limits.items():
        if not (math.isfinite(value) and 0.0 <= value <= MAX_LIMIT):
            raise InputError(f"torque limit {ACTUATOR_LABEL.get(name, name)}: {value:g} N·m is not in [0, {MAX_LIMIT:g}]")
    data = spec.model_dump()
    data.update(model_scale=float(scale), model_params=dict(params), robot_torque_limits=bool(robot_limits),
                torque_limits={a: float(v) for a, v in limits.items() if v > 0.0})
    try:
        return ControllerSpec.model_validate(data)
    except ValidationError as exc:
        raise InputError(describe_validation_error(exc)) from None


def _robot_limits_hint() -> str:
    """The params file's limits, as the checkbox's hint (N·m)."""
    p = load_params()
    return f"Katana {' / '.join(f'{v:g}' for v in p.arm.torque_limits)} N·m, Pioneer {p.base.torque_limit:g} N·m per side"


class ModelLimitsFolder:
    """One tab's folder; ``owner`` is the tab (:class:`~app.console.panel_owner.PanelOwner`: its handler, message line, refresh)."""

    def __init__(self, owner: PanelOwner, gui: Any) -> None:
        self.owner = owner
        with gui.add_folder(FOLDER_TITLE, expand_by_default=False):
            gui.add_markdown(NOTE)
            self.scale = gui.add_number("Model scale", 1.0, min=0.05, max=10.0, step=0.05,
                                        hint="CTP's masses, inertias and friction x this (1.2 = 20 % too heavy)")
            self.params = gui.add_text("Model parameters", "", hint="dotted keys of the params file, seen only by CTP")
            self.robot_limits = gui.add_checkbox("Robot's own torque limits", False,
                                                 hint=_robot_limits_hint())
            self.limits = {a: gui.add_number(f"Limit {ACTUATOR_LABEL[a]} (N·m)", 0.0, min=0.0, max=MAX_LIMIT, step=0.1,
                                             hint="0 = no limit (or the robot's, when ticked)")
                           for a in ACTUATORS["mobile_manipulator"]}
            self.apply = gui.add_button("Apply model and limits")
        self.apply.on_click(owner._handler(self._on_apply))
        self.robot_limits.on_update(owner._handler(self._on_robot_limits, guarded=False))

    def _robot_limits(self) -> dict[str, float]:
        """The robot's own peak torque per actuator of the current model (N·m, params file)."""
        sc = self.owner.session.scenario
        return robot_torque_limits(sc.model, load_params(sc.params))

    def _on_robot_limits(self) -> None:
        """Ticked: the empty limit fields show the robot's own limits; unticked: those go back to 0 (none)."""
        robot = self._robot_limits()
        with self.owner.quietly():
            for name, number in self.limits.items():
                own = robot.get(name)
                if own is None:
                    continue
                if self.robot_limits.value and float(number.value) == 0.0:
                    number.value = own
                elif not self.robot_limits.value and float(number.value) == own:
                    number.value = 0.0

    def refresh(self) -> None:
        """Show the session's values (the caller keeps callbacks quiet)."""
        sc = self.owner.session.scenario
        spec = sc.controller
        self.scale.value = float(spec.model_scale)
        self.params.value = format_model_params(spec.model_params)
        self.robot_limits.value = bool(spec.robot_torque_limits)
        used = set(ACTUATORS[sc.model])
        robot = robot_torque_limits(sc.model, load_params(sc.params)) if spec.robot_torque_limits else {}
        for name, number in self.limits.items():
            number.visible = name in used
            number.value = float(spec.torque_limits.get(name, robot.get(name, 0.0)))  # what saturates it

    def _on_apply(self) -> None:
        session = self.owner.session
        if session.test_name is not None:
            raise InputError("a thesis check is loaded (its own scenario): Reset first, then apply a model or limits")
        sc = session.scenario
        used = ACTUATORS[sc.model]
        limits = {a: float(self.limits[a].value) for a in used}
        robot = self._robot_limits() if self.robot_limits.value else {}
        limits = {a: v for a, v in limits.items() if v != robot.get(a)}  # the robot's own: not an override
        spec = controller_with(sc.controller, float(self.scale.value), parse_model_params(str(self.params.value)),
                               limits, bool(self.robot_limits.value))
        session.load(sc.model_copy(update={"controller": spec}))
        self.owner.refresh()
        own = robot_torque_limits(sc.model, load_params(sc.params)) if spec.robot_torque_limits else {}
        effective = {a: spec.torque_limits.get(a, own.get(a)) for a in used}
        saturated = ", ".join(f"{ACTUATOR_LABEL[a]} {v:g}" + (" (the robot's)" if a not in spec.torque_limits else "")
                              for a, v in effective.items() if v is not None) or "none"
        self.owner.say(f"Applied: model scale {spec.model_scale:g}"
                       + (f", {format_model_params(spec.model_params)}" if spec.model_params else "")
                       + f"; torque limits (N·m): {saturated}. The run starts again from rest.")


def add_model_folder(owner: PanelOwner, gui: Any) -> ModelLimitsFolder:
    """Build the folder into ``gui`` (inside the tab's main panel)."""
    return ModelLimitsFolder(owner, gui)

"""The console's choice of base dynamics and the slipping base's check (thesis future work 2).

:class:`BaseModelControls` is a dropdown, "No side slip" (the thesis's unicycle) or "Slipping
skid-steer" (``base_model: slip``: the wheels slide sideways under the Coulomb law of the
parameter file; the controllers keep the no-slip model), that sets the session's next run through
``set_base_model``. :func:`add_slip_checks` puts the slip base's checks (v10) beside the nine.
"""

from __future__ import annotations

from typing import Any

from app.console.forms import InputError
from experiments.validation import SLIP_TESTS

BASE_MODEL_LABEL = {"no_slip": "No side slip (thesis)", "slip": "Slipping skid-steer"}
"""Dropdown label per ``Scenario.base_model``."""
BASE_MODEL_NOTE = ("*The next run's base. Slipping: the wheels slide sideways (Coulomb friction, μ and the slip "
                   "speed from the parameter file), so turning needs the torque to overcome it; the CTPs still use "
                   "the no-slip model, as a real controller would.*")


def base_model_value(label: str) -> str:
    """``no_slip`` / ``slip`` of a dropdown label."""
    for name, text in BASE_MODEL_LABEL.items():
        if text == label:
            return name
    raise InputError(f"base model: unknown choice '{label}'")


def add_slip_checks(owner: Any, gui: Any) -> None:
    """A button per slip-base check, registered in ``owner.test_buttons`` (call inside the checks' folder)."""
    for test in SLIP_TESTS:
        button = gui.add_button(test.title, hint=f"loads and runs {test.name} (on the slipping base)")
        button.on_click(owner._handler(lambda name=test.name: owner._on_test(name)))
        owner.test_buttons[test.name] = button


class BaseModelControls:
    """The base-model dropdown of one tab (``owner`` is its :class:`~app.console.gui.SessionGui`)."""

    def __init__(self, owner: Any, gui: Any) -> None:
        self.owner = owner
        with gui.add_folder("Base model (wheel slip)", expand_by_default=False):
            self.dropdown = gui.add_dropdown("Base", tuple(BASE_MODEL_LABEL.values()),
                                             initial_value=BASE_MODEL_LABEL["no_slip"])
            self.note = gui.add_markdown(BASE_MODEL_NOTE)
        self.dropdown.on_update(owner._handler(self._on_change))
        self._shown: tuple[str, bool] = (BASE_MODEL_LABEL["no_slip"], True)

    def _on_change(self) -> None:
        name = base_model_value(self.dropdown.value)
        session = self.owner.session
        session.set_base_model(name)
        self.owner.say(session.snapshot()["message"] or f"Base model: {BASE_MODEL_LABEL[name]}.")

    def refresh(self) -> None:
        """Show the session's base model (call with the owner's callbacks quiet); hidden for the arm alone.
        Only a change is sent to the browser: a refresh follows every change of the session."""
        snap = self.owner.session.snapshot()
        shown = (BASE_MODEL_LABEL[snap["base_model"]], snap["model"] != "arm")
        if shown == self._shown:
            return
        self._shown = shown
        self.dropdown.value = shown[0]
        self.dropdown.visible = self.note.visible = shown[1]

"""The console's "Model error and actuator limits" folder, through the console's session layer (on the
sessions directly and over a pipe): it sets the CTP's model scale and parameters and the torque
limits, the applied torque then stays within its limit while the command goes past it, bad values are
refused naming the field with nothing changed, and a change made elsewhere shows in the folder."""

from __future__ import annotations

import numpy as np
import pytest

from app.console.tabs import ClientState
from app.lab.session import LiveSession
from tests.app.support.polling import wait_for
from tests.app.test_console import click, lab, session, tab  # noqa: F401  (fixtures)


def test_model_error_and_limits_reach_the_session(tab: ClientState, session: LiveSession) -> None:  # noqa: F811
    gui = tab.gui
    folder = gui.model_folder
    gui.controller.value = "CTP whole-body"
    folder.scale.value = 1.2
    folder.params.value = "arm.m3 = 0.5"
    folder.limits["tau2"].value = 3.0
    click(folder.apply)
    assert "Applied: model scale 1.2, arm.m3 = 0.5; torque limits (N·m): shoulder (τ2) 3" in gui.message_md.content
    spec = session.scenario.controller
    assert spec.kind == "ctp_wholebody" and spec.model_scale == 1.2 and spec.model_params == {"arm.m3": 0.5}
    assert spec.torque_limits == {"tau2": 3.0} and not spec.robot_torque_limits

    # The limit acts on the plant: a 0.5 rad shoulder step at 1 s asks more than 3 N·m, the motor gives 3.
    session.advance_now(1.002)  # two control periods into the step: CTP asks 1.2 M Kp e, about 11 N·m
    snap = session.snapshot()
    i = 3  # tau_r, tau_l, tau1, tau2, tau3
    assert abs(snap["actuator_commanded"][i]) > 3.0
    assert abs(snap["applied_torque"][i]) == pytest.approx(3.0) and snap["saturated"][i]
    assert not any(np.asarray(snap["saturated"])[[0, 1, 2, 4]])


def test_the_robots_own_limits_and_clearing_them(tab: ClientState, session: LiveSession) -> None:  # noqa: F811
    folder = tab.gui.model_folder
    folder.robot_limits.value = True
    click(folder.apply)
    assert session.scenario.controller.robot_torque_limits and session.scenario.controller.torque_limits == {}
    folder.robot_limits.value = False
    folder.scale.value = 1.0
    click(folder.apply)
    spec = session.scenario.controller
    assert not spec.robot_torque_limits and spec.model_scale == 1.0 and spec.model_params == {}


@pytest.mark.parametrize(("field", "value", "named"), [
    ("params", "arm.bogus = 1", "unknown parameter 'arm.bogus'"),
    ("params", "arm.m3 = -1", "arm.m3"),
    ("params", "arm.m3 1.5", "is not 'name = value'"),
    ("scale", 0.0, "model scale: 0 is not in (0, 10]"),
    ("limit", -2.0, "torque limit shoulder (τ2): -2 N·m"),
])
def test_bad_values_are_refused_naming_the_field(tab: ClientState, session: LiveSession,  # noqa: F811
                                                 field: str, value: object, named: str) -> None:
    folder = tab.gui.model_folder
    before = session.scenario.model_dump_json()
    widget = folder.limits["tau2"] if field == "limit" else getattr(folder, field)
    widget.value = value  # from Python viser skips the widget's own min/max, as a crafted message could
    click(folder.apply)
    assert tab.gui.message_md.content.startswith("❗") or "Refused" in tab.gui.message_md.content
    assert named in tab.gui.message_md.content
    assert session.scenario.model_dump_json() == before


def test_a_change_made_elsewhere_shows_in_the_folder(tab: ClientState, session: LiveSession) -> None:  # noqa: F811
    sc = session.scenario
    spec = sc.controller.model_copy(update={"model_scale": 0.8, "torque_limits": {"tau3": 1.5}})
    session.load(sc.model_copy(update={"controller": spec}))  # as PUT /sessions/{id}/scenario does
    folder = tab.gui.model_folder
    wait_for(lambda: folder.scale.value == 0.8, what="the folder to show the new scale")
    assert folder.limits["tau3"].value == 1.5 and folder.limits["tau2"].value == 0.0


def test_a_loaded_check_is_not_changed(tab: ClientState, session: LiveSession) -> None:  # noqa: F811
    session.start_test("v4_base_forward")
    wait_for(lambda: tab.gui.seen_version == session.version, what="the tab to see the check")
    click(tab.gui.model_folder.apply)
    assert "Reset first" in tab.gui.message_md.content and session.test_name == "v4_base_forward"


def test_a_frozen_tab_changes_nothing(tab: ClientState, session: LiveSession) -> None:  # noqa: F811
    from app.console.gui import FROZEN_MESSAGE

    tab.gui.apply_class({"frozen": True})
    folder = tab.gui.model_folder
    folder.scale.value = 1.2
    click(folder.apply)
    assert tab.gui.freeze_md.visible and FROZEN_MESSAGE in tab.gui.freeze_md.content
    assert "Refused" in tab.gui.message_md.content and folder.apply.label in tab.gui.message_md.content
    assert session.scenario.controller.model_scale == 1.0

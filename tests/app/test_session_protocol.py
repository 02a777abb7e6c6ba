"""The two session types keep one interface, and the console's pipe carries exactly that interface."""

from __future__ import annotations

import inspect

import pytest

from app.console.remote import SessionBridge
from app.lab.protocol import SESSION_ACTIONS, SESSION_VALUES, SIMULATOR, LabSession, SessionError
from app.lab.robot_session import RobotSession, robots_policy
from app.lab.session import LiveSession, SessionManager


@pytest.mark.parametrize("cls", [LiveSession, RobotSession])
def test_both_sessions_have_every_method_of_the_interface_with_its_parameters(cls: type) -> None:
    for name in SESSION_ACTIONS:
        wanted = list(inspect.signature(getattr(LabSession, name)).parameters)
        assert list(inspect.signature(getattr(cls, name)).parameters) == wanted, f"{cls.__name__}.{name}"


def test_the_pipe_carries_the_interface_and_nothing_else() -> None:
    assert {"set_gains", "run", "snapshot"} <= SESSION_ACTIONS and {"scenario", "version"} <= SESSION_VALUES
    manager = SessionManager(max_sessions=1)
    try:
        bridge = SessionBridge(manager)
        sid = bridge.handle("manager", "create", (), {"owner": "student"})
        assert bridge.handle(sid, "version", (), {}) == manager.get(sid).version
        bridge.handle(sid, "set_gains", ({"waist": {"kp": 50.0, "kd": 5.0}},), {})
        assert manager.get(sid).scenario.controller.gains["waist"].kp == 50.0
        for name in ("tick", "advance_now", "secret", "lock", "_finish"):  # the lab's, not the console's
            with pytest.raises(AttributeError):
                bridge.handle(sid, name, (), {})
    finally:
        manager.stop()


def test_the_robots_policy_refuses_what_the_simulator_allows() -> None:
    robots = robots_policy(25.0)
    assert robots.real_time_only and not robots.disturbances and not SIMULATOR.real_time_only
    with pytest.raises(SessionError, match="real time"):
        robots.refuse("speed")
    assert robots.gain_units("pd") == ("1/s", "-") and robots.gain_units("ctp_decoupled") == ("1/s²", "1/s")
    from sim.scenario import Gains

    with pytest.raises(SessionError, match="waist: Kp = 500"):  # far beyond what a 25 Hz loop holds
        robots.check_gains("pd", {"waist": Gains(kp=500.0, kd=0.0)})
    robots.check_gains("pd", {"waist": Gains(kp=3.0, kd=0.3)})  # the robots' own defaults hold
    SIMULATOR.check_gains("pd", {"waist": Gains(kp=500.0, kd=0.0)})

"""The two session types keep one interface, and the console's pipe carries exactly that interface."""

from __future__ import annotations

import inspect

import pytest

from app.console.remote import SessionBridge
from app.lab.plants.robot_plant import robots_policy
from app.lab.protocol import SESSION_ACTIONS, SESSION_VALUES, SIMULATOR, LabSession, SessionError
from app.lab.robot_session import RobotSession
from app.lab.session import LiveSession
from app.lab.session_manager import SessionManager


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


def test_one_session_class_drives_both_plants_and_each_plant_has_the_whole_plant_protocol() -> None:
    from app.lab.plants.robot_plant import RobotPlant
    from app.lab.plants.sim_plant import SimPlant
    from app.lab.protocol import Plant

    assert issubclass(RobotSession, LiveSession)
    shared = {n for n, v in vars(LiveSession).items() if callable(v) and not n.startswith("__")}
    assert not shared & set(vars(RobotSession)) - {"__init__"}, "the robots' session overrides no shared method"
    wanted = {n for n, v in vars(Plant).items() if callable(v) and not n.startswith("_")} | set(Plant.__annotations__)
    plant = SimPlant()
    plant.reset(LiveSession("s", "x").scenario, "ready")
    for cls, obj in ((SimPlant, plant), (RobotPlant, RobotPlant(_FakeRobots([]), 25.0, "session:s"))):
        missing = {n for n in wanted if not hasattr(obj, n)}
        assert not missing, f"{cls.__name__} lacks {sorted(missing)}"


class _FakeLoop:
    """A robots' loop that has finished a run of given samples (t, error on one axis)."""

    def __init__(self, rows: list[tuple[float, float]]) -> None:
        self.rows, self.running, self.status, self.fault = rows, False, "finished", None

    def chunk(self, start: int) -> dict:
        import numpy as np

        rows = self.rows[start:]
        t = np.array([r[0] for r in rows])
        e = np.array([[r[1]] for r in rows])
        zeros = np.zeros((len(rows), 1))
        return {"t": t, "y": np.hstack((zeros, zeros)), "r": e, "rd": zeros, "pm": zeros, "tau": zeros, "u": zeros}


class _FakeRobots:
    def __init__(self, rows: list[tuple[float, float]]) -> None:
        self.backend = _FakeLoop(rows)


def test_the_robot_plant_joins_its_chunks_so_the_running_itae_is_the_integral_of_t_times_the_error() -> None:
    from app.lab.plants.robot_plant import RobotPlant
    from app.lab.run_record import LiveView, RunRecord

    rows = [(0.04 * k, 1.0) for k in range(51)]  # e = 1 on [0, 2] s: ITAE = int t dt = 2 (trapezoid exact)
    robots = _FakeRobots(rows[:20])
    plant = RobotPlant(robots, 25.0, "session:s")
    plant._active = True
    view, record = LiveView(("waist",), plant.plot_rows, 50.0, 10), RunRecord()
    robots.backend.running = True
    for upto in (20, 37, 51):  # the loop's samples arrive in three reads
        robots.backend.rows = rows[:upto]
        robots.backend.running = upto < 51
        chunk, ended = plant.advance(0.0, 1.0, None)
        record.add(chunk)
        view.add(chunk)
    assert ended == "finished" and plant.t == pytest.approx(2.0)
    assert view.itae[0] == pytest.approx(2.0, rel=1e-12)
    assert record.n == 51 and list(record.samples()["t"]) == [r[0] for r in rows]
    assert view.plot.count == 51  # every 25 Hz sample is a plot row (below the plots' 50 Hz)

"""RobotLoop in wall-clock time against both emulators in a child process (pty, real baud rates).

The same checks as in tests/sim/plants/test_robot_loop.py, on the real clock: the loop
holds its rate and reaches the target, and an e-stop acts within one period. A
virtual machine can stall a process for ~0.2 s, which the 200 ms limits cannot
tell from a fault: these run with ``make test-realtime`` (a failure retried twice).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest

from robot.hardware.arcos import Command
from robot.hardware.connect import open_drivers
from robot.hardware.katana_protocol import MotorFlag
from robot.hardware.motion_sim import EmulatorProcess
from robot.hardware.safety import SafetyLimits
from sim.plants.robot_gains import hardware_controller
from sim.plants.robot_loop import RobotLoop
from sim.scenario import Scenario

pytestmark = [pytest.mark.realtime, pytest.mark.flaky(reruns=2, reruns_delay=1)]

START = (0.0, 1.0, -1.5)
PERIOD = 1.0 / 25.0
TOLERANT = SafetyLimits(late_periods=12)
"""The watchdog is checked in simulated time; here a stalled machine must not end the run."""


def move(kind: str, duration: float) -> Scenario:
    """Arm START -> (0.4, 0.6, -1.0), base 0.3 m and 0.3 rad, min-jerk over 1.5 s from t = 0.3 s."""
    ref = {"kind": "min_jerk", "t0": 0.3, "duration": 1.5}
    return Scenario.model_validate({
        "model": "mobile_manipulator", "controller": hardware_controller(kind).model_dump(),
        "reference": {"waist": {**ref, "target": 0.4}, "shoulder": {**ref, "target": 0.6}, "elbow": {**ref, "target": -1.0},
                      "base_linear": {**ref, "target": 0.3}, "base_angular": {**ref, "target": 0.3}},
        "timing": {"duration": duration, "rate_hz": 25.0}})


@pytest.fixture(scope="module")
def robots() -> Iterator[EmulatorProcess]:
    emu = EmulatorProcess(arm=START)
    yield emu
    emu.stop()


@pytest.fixture
def backend_factory(robots: EmulatorProcess) -> Iterator:
    made: list[RobotLoop] = []

    def make(kind: str, duration: float) -> RobotLoop:
        robots.restore_link("arm")
        robots.restore_link("base")
        robots.place(START)
        time.sleep(0.3)
        arm, base = open_drivers(robots.arm_url, robots.base_url, base_baud=9600)
        backend = RobotLoop(move(kind, duration), arm=arm, base=base, limits=TOLERANT)
        backend.connect()
        made.append(backend)
        return backend

    yield make
    for b in made:
        b.close()


def test_run_reaches_the_target_in_real_time(backend_factory, robots: EmulatorProcess) -> None:
    backend = backend_factory("pd", 3.5)
    trace = backend.run()
    assert backend.status == "finished", backend.fault
    assert backend.loop_stats()["rate_hz"] > 20.0
    truth = robots.state()
    assert np.allclose(truth["arm"], [0.4, 0.6, -1.0], atol=0.05)
    x, y, phi = truth["pose"]
    assert math.isclose(phi, 0.3, abs_tol=0.03)
    assert math.isclose(math.hypot(x, y), 0.3, abs_tol=0.04)
    assert trace.t.size > 0.8 * 3.5 * 25


def test_estop_acts_within_one_period_in_real_time(backend_factory, robots: EmulatorProcess) -> None:
    backend = backend_factory("pd", 4.0)
    backend.start()
    time.sleep(1.0)
    t_call = time.monotonic()
    backend.estop()
    assert time.monotonic() - t_call < PERIOD
    time.sleep(0.6)
    estops = [t for t, n, _ in robots.received("base") if n == Command.ESTOP and t >= t_call]
    assert estops and estops[0] - t_call < PERIOD
    freezes = {r[1]: t for t, r in robots.received("arm") if t >= t_call and r[:1] == b"C" and r[2] == MotorFlag.FREEZE}
    assert set(freezes) == {1, 2, 3} and max(freezes.values()) - t_call < PERIOD
    assert backend.status == "estopped"

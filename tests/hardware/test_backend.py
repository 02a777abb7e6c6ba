"""HardwareBackend against both emulators (a child process, pty, real baud rates, the project's dynamics)."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest

from robot.hardware.arcos import Command
from robot.hardware.backend import HardwareBackend, hardware_controller, open_drivers
from robot.hardware.katana_protocol import MotorFlag
from robot.hardware.motion_sim import EmulatorProcess
from robot.hardware.safety import HardwareBusyError, HardwareLock, SafetyLimits
from sim.scenario import Scenario

START = (0.0, 1.0, -1.5)
PERIOD = 1.0 / 25.0


@pytest.fixture(scope="module")
def robots() -> Iterator[EmulatorProcess]:
    emu = EmulatorProcess(arm=START)
    yield emu
    emu.stop()


# These tests run the backend in real time against emulators at the real baud rates; a virtual
# machine can stall a process for ~0.2 s (a bare 10 ms sleep loop shows it), which the 200 ms link
# and watchdog limits under test cannot tell from a real fault. They run with `make test-realtime`,
# a failure retried twice.
pytestmark = [pytest.mark.realtime, pytest.mark.flaky(reruns=2, reruns_delay=1)]

TOLERANT = SafetyLimits(late_periods=12)
"""For the tests not about the watchdog: a virtual machine can stall a process for ~0.2 s."""


@pytest.fixture
def backend_factory(robots: EmulatorProcess) -> Iterator:
    made: list[HardwareBackend] = []

    def make(scenario: Scenario, limits: SafetyLimits = TOLERANT) -> HardwareBackend:
        robots.restore_link("arm")
        robots.restore_link("base")
        robots.place(START)
        time.sleep(0.3)
        arm, base = open_drivers(robots.arm_url, robots.base_url, base_baud=9600)
        backend = HardwareBackend(scenario, arm=arm, base=base, limits=limits)
        backend.connect()
        made.append(backend)
        return backend

    yield make
    for b in made:
        b.close()


def move(kind: str, duration: float = 3.5) -> Scenario:
    """Arm START -> (0.4, 0.6, -1.0), base 0.3 m and 0.3 rad, min-jerk over 1.5 s from t = 0.3 s."""
    ref = {"kind": "min_jerk", "t0": 0.3, "duration": 1.5}
    return Scenario.model_validate({
        "model": "mobile_manipulator", "controller": hardware_controller(kind).model_dump(),
        "reference": {"waist": {**ref, "target": 0.4}, "shoulder": {**ref, "target": 0.6}, "elbow": {**ref, "target": -1.0},
                      "base_linear": {**ref, "target": 0.3}, "base_angular": {**ref, "target": 0.3}},
        "timing": {"duration": duration, "rate_hz": 25.0}})


@pytest.mark.parametrize("kind", ["pd", "ctp_decoupled"])
def test_run_reaches_the_target(backend_factory, robots: EmulatorProcess, kind: str) -> None:
    backend = backend_factory(move(kind))
    trace = backend.run()
    assert backend.status == "finished", backend.fault
    assert backend.loop_stats()["rate_hz"] > 20.0
    truth = robots.state()
    assert np.allclose(truth["arm"], [0.4, 0.6, -1.0], atol=0.05)
    x, y, phi = truth["pose"]
    assert math.isclose(phi, 0.3, abs_tol=0.03)
    assert math.isclose(math.hypot(x, y), 0.3, abs_tol=0.04)  # the path bends, its length is 0.3 m
    final = trace.position[-1]
    assert np.allclose(final[2:], [0.4, 0.6, -1.0], atol=0.05)
    assert trace.t.size > 0.8 * 3.5 * 25
    assert trace.metrics()["axes"]["waist"]["itae"] > 0.0


def test_estop_stops_the_base_and_freezes_the_arm_within_one_period(backend_factory, robots: EmulatorProcess) -> None:
    backend = backend_factory(move("pd", duration=4.0))
    backend.start()
    time.sleep(1.0)  # mid-move
    t_call = time.monotonic()
    backend.estop()
    t_done = time.monotonic()
    assert t_done - t_call < PERIOD
    time.sleep(0.6)
    estops = [t for t, n, _ in robots.received("base") if n == Command.ESTOP and t >= t_call]
    assert estops and estops[0] - t_call < PERIOD
    requests = [(t, r) for t, r in robots.received("arm") if t >= t_call and r[:1] == b"C"]
    freezes = {r[1]: t for t, r in requests if r[2] == MotorFlag.FREEZE}
    assert set(freezes) == {1, 2, 3}
    assert max(freezes.values()) - t_call < PERIOD
    assert not [r for t, r in requests if r[2] == MotorFlag.ON and t > min(freezes.values())]
    a = robots.state()
    time.sleep(0.4)
    b = robots.state()
    assert np.max(np.abs(np.subtract(a["arm"], b["arm"]))) < 0.01  # frozen
    assert abs(b["base_velocity"][0]) < 0.02 and abs(b["base_velocity"][1]) < 0.05
    assert backend.status == "estopped"
    assert backend.wait(1.0)
    assert len(backend.trace().t) > 10


def test_link_cut_stops_and_faults_within_200_ms_and_keeps_the_trace(backend_factory, robots: EmulatorProcess) -> None:
    backend = backend_factory(move("ctp_decoupled", duration=4.0))
    t_start = time.monotonic()
    backend.start()
    time.sleep(1.0)
    t_cut = time.monotonic()
    robots.drop_link("arm")
    while backend.status == "running" and time.monotonic() - t_cut < 1.0:
        time.sleep(0.005)
    t_fault = time.monotonic()
    assert backend.status == "faulted"
    assert backend.fault is not None and backend.fault.kind == "link_lost"
    assert t_fault - t_cut < 0.2
    time.sleep(0.1)
    stops = [t for t, n, _ in robots.received("base") if n == Command.STOP and t >= t_cut]
    assert stops and stops[0] - t_cut < 0.2
    trace = backend.trace()
    assert trace.status == "faulted" and trace.info["fault"]["kind"] == "link_lost"
    # the trace so far is kept: it reaches the cut and ends at the fault
    assert t_cut - t_start - 0.3 < trace.t[-1] <= t_fault - t_start
    robots.restore_link("arm")


def test_watchdog_stops_a_late_loop(backend_factory, robots: EmulatorProcess) -> None:
    backend = backend_factory(move("pd", duration=3.0), SafetyLimits())
    original = backend._reference

    def slow(t: float):
        if t > 0.5:
            time.sleep(0.5)  # the loop stalls (e.g. a GC pause or a hung computation)
        return original(t)

    backend._reference = slow  # type: ignore[method-assign]
    t0 = time.monotonic()
    backend.start()
    backend.wait(3.0)
    assert backend.fault is not None and backend.fault.kind == "watchdog"
    stops = [t for t, n, _ in robots.received("base") if n == Command.STOP and t >= t0]
    assert stops and stops[0] - t0 < 0.5 + 0.04 + SafetyLimits().late_periods * PERIOD + 0.1


def test_the_lock_has_one_holder_and_takeover_needs_the_instructor() -> None:
    lock = HardwareLock()
    lock.claim("session:a")
    lock.claim("session:a")
    with pytest.raises(HardwareBusyError):
        lock.claim("session:b")
    lock.claim("instructor", instructor=True)
    assert lock.holder == "instructor"
    assert not lock.release("session:a")
    assert lock.release("instructor") and lock.holder is None


def test_limits_come_from_the_katana_configuration() -> None:
    lim = SafetyLimits()
    # fact sheet (Katana 300 config): waist -173.35..173.35, shoulder -18.75..124.25, elbow -127.3..122.7 deg
    expected = [(-173.35, 173.35), (-18.75, 124.25), (-127.3, 122.7)]
    for (lo, hi), (elo, ehi) in zip(lim.joint_range, expected, strict=True):
        assert math.isclose(math.degrees(lo), elo, abs_tol=0.01) and math.isclose(math.degrees(hi), ehi, abs_tol=0.01)
    clipped = lim.clip_joint_targets(np.radians([200.0, -40.0, 0.0]))
    assert math.degrees(clipped[0]) < 173.35 and math.degrees(clipped[1]) > -18.75
    assert lim.clip_base(2.0, -5.0) == (lim.base_speed, -lim.base_turn_rate)

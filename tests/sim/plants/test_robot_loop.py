"""RobotLoop against both emulators in simulated time (the project's dynamics behind them).

The loop, its watchdog, the drivers, the emulators and the serial lines (``sim://``
links timing every byte at the real baud rates) all run on one SimClock: the clock
waits for every thread, so the 200 ms link limit, the watchdog's N late periods and
the e-stop's one period are checked exactly in the clock's time, whatever the machine
does. ``tests/sim/plants/test_robot_loop_realtime.py`` runs a few of the same checks in
wall-clock time (``make test-realtime``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from robot.hardware.arcos import Command
from robot.hardware.clock import SimClock
from robot.hardware.connect import open_drivers
from robot.hardware.katana_protocol import MotorFlag
from robot.hardware.motion_sim import EmulatedRobots
from robot.hardware.safety import HardwareBusyError, HardwareLock, SafetyLimits
from sim.plants.robot_gains import hardware_controller
from sim.plants.robot_loop import RobotLoop
from sim.scenario import Scenario

SIMULATED_TIME = True
"""Deterministic: not retried (see conftest)."""
START = (0.0, 1.0, -1.5)
PERIOD = 1.0 / 25.0


def move(kind: str, duration: float = 3.5) -> Scenario:
    """Arm START -> (0.4, 0.6, -1.0), base 0.3 m and 0.3 rad, min-jerk over 1.5 s from t = 0.3 s."""
    ref = {"kind": "min_jerk", "t0": 0.3, "duration": 1.5}
    return Scenario.model_validate({
        "model": "mobile_manipulator", "controller": hardware_controller(kind).model_dump(),
        "reference": {"waist": {**ref, "target": 0.4}, "shoulder": {**ref, "target": 0.6}, "elbow": {**ref, "target": -1.0},
                      "base_linear": {**ref, "target": 0.3}, "base_angular": {**ref, "target": 0.3}},
        "timing": {"duration": duration, "rate_hz": 25.0}})


@pytest.fixture
def backend_factory(sim_robots: EmulatedRobots) -> Iterator[Callable[..., RobotLoop]]:
    made: list[RobotLoop] = []

    def make(scenario: Scenario, limits: SafetyLimits | None = None) -> RobotLoop:
        arm, base = open_drivers(sim_robots.arm_url, sim_robots.base_url, base_baud=9600)
        backend = RobotLoop(scenario, arm=arm, base=base, limits=limits)
        backend.connect()
        made.append(backend)
        return backend

    yield make
    for b in made:
        b.close()


def clock_of(robots: EmulatedRobots) -> SimClock:
    assert isinstance(robots.clock, SimClock)
    return robots.clock


def base_commands(robots: EmulatedRobots, number: int, since: float) -> list[float]:
    """Clock times at which the Pioneer received command ``number`` at or after ``since``."""
    return [t for t, c in list(robots.base.commands) if c.number == number and t >= since]


def arm_requests(robots: EmulatedRobots, since: float) -> list[tuple[float, bytes]]:
    """(clock time, request bytes) the Katana received at or after ``since``."""
    return [(t, r) for t, r in list(robots.arm.requests) if t >= since]


def freezes(robots: EmulatedRobots, since: float) -> dict[int, float]:
    """Motor -> first clock time of a FREEZE ('C m 8') at or after ``since``."""
    out: dict[int, float] = {}
    for t, r in arm_requests(robots, since):
        if r[:1] == b"C" and r[2] == MotorFlag.FREEZE:
            out.setdefault(r[1], t)
    return out


@pytest.mark.parametrize("kind", ["pd", "ctp_decoupled", "ctp_wholebody"])
def test_run_reaches_the_target_at_the_loop_rate(backend_factory, sim_robots: EmulatedRobots, kind: str) -> None:
    backend = backend_factory(move(kind))
    trace = backend.run()
    assert backend.status == "finished", backend.fault
    stats = backend.loop_stats()
    assert stats["rate_hz"] == pytest.approx(25.0, abs=0.1) and stats["overruns"] == 0
    assert trace.t.size == pytest.approx(3.5 * 25, abs=2)
    assert 0.0 < trace.t[0] < 0.25 * PERIOD  # after the run's first measurement
    assert np.allclose(np.diff(trace.t[1:]), PERIOD, atol=1e-9)  # then on the period's grid, exactly in the clock's time
    assert sim_robots.plant.arm_angles == pytest.approx([0.4, 0.6, -1.0], abs=0.05)
    pose = sim_robots.plant.base_state
    assert math.isclose(pose.theta, 0.3, abs_tol=0.03)
    assert math.isclose(math.hypot(pose.x, pose.y), 0.3, abs_tol=0.04)  # the path bends, its length is 0.3 m
    assert np.allclose(trace.position[-1, 2:], [0.4, 0.6, -1.0], atol=0.05)
    assert trace.metrics()["axes"]["waist"]["itae"] > 0.0


def test_the_same_run_gives_the_same_trace() -> None:
    """Simulated time does not depend on how the machine schedules the threads."""
    traces = []
    for _ in range(2):
        clock = SimClock(limit=600.0, stall_timeout=60.0)
        robots = EmulatedRobots(arm=START, transport="sim", clock=clock).start()
        try:
            arm, base = open_drivers(robots.arm_url, robots.base_url, base_baud=9600)
            backend = RobotLoop(move("pd", duration=1.5), arm=arm, base=base)
            backend.connect()
            traces.append(backend.run())
            backend.close()
        finally:
            robots.stop()
            clock.detach()
    a, b = traces
    assert a.t.size == b.t.size and np.array_equal(a.t, b.t)
    assert np.allclose(a.position, b.position, atol=1e-9, rtol=0.0)


@pytest.mark.parametrize("phase", [0.0, 0.011, 0.023, 0.034])
def test_estop_stops_the_base_and_freezes_the_arm_within_one_period(backend_factory, sim_robots: EmulatedRobots,
                                                                     phase: float) -> None:
    clock = clock_of(sim_robots)
    backend = backend_factory(move("pd", duration=4.0))
    backend.start()
    clock.sleep(1.0 + phase)  # mid-move, at several points of the loop's period
    moving = sim_robots.plant.base_state
    assert abs(moving.v) > 0.05 or abs(moving.omega) > 0.05
    t_call = clock.now()
    backend.estop()
    assert clock.now() - t_call < PERIOD  # the call returns within one period
    clock.sleep(0.6)
    estops = base_commands(sim_robots, Command.ESTOP, t_call)
    assert estops and estops[0] - t_call < PERIOD
    frozen = freezes(sim_robots, t_call)
    assert set(frozen) == {1, 2, 3}
    assert max(frozen.values()) - t_call < PERIOD
    later_on = [r for t, r in arm_requests(sim_robots, min(frozen.values())) if r[:1] == b"C" and r[2] == MotorFlag.ON]
    assert not later_on  # no new target after the freeze
    # the arm's servos brake within their acceleration limit and hold the last measured pose
    clock.sleep(1.0)
    a = sim_robots.plant.arm_angles
    clock.sleep(0.4)
    b = sim_robots.plant.arm_angles
    assert np.max(np.abs(a - b)) < 1e-3
    assert backend._last_q_arm is not None  # held at the last measured pose, less the servo's sag under gravity
    assert np.max(np.abs(b - backend._last_q_arm)) < 0.02
    s = sim_robots.plant.base_state
    assert abs(s.v) < 0.01 and abs(s.omega) < 0.01
    assert backend.status == "estopped" and backend.fault is not None and backend.fault.kind == "estop"
    assert backend.wait(1.0)
    assert len(backend.trace().t) >= 25


@pytest.mark.parametrize("phase", [0.0, 0.009, 0.021, 0.033])
def test_arm_link_cut_stops_and_faults_within_200_ms_and_keeps_the_trace(backend_factory, sim_robots: EmulatedRobots,
                                                                         phase: float) -> None:
    clock = clock_of(sim_robots)
    backend = backend_factory(move("ctp_decoupled", duration=4.0))
    t_start = clock.now()
    backend.start()
    clock.sleep(1.0 + phase)
    t_cut = clock.now()
    sim_robots.arm.drop_link()
    assert clock.wait_for(lambda: backend.status != "running", 1.0)
    fault = backend.fault
    assert backend.status == "faulted" and fault is not None and fault.kind == "link_lost"
    assert fault.at is not None and fault.at - t_cut < 0.2
    clock.sleep(0.1)
    stops = base_commands(sim_robots, Command.STOP, t_cut)
    assert stops and stops[0] - t_cut < 0.2
    assert not [t for t in base_commands(sim_robots, Command.VEL, stops[0])]  # nothing drives the base after the stop
    trace = backend.trace()
    assert trace.status == "faulted" and trace.info["fault"]["kind"] == "link_lost"
    # the trace so far is kept: it reaches the cut and ends before the fault
    assert t_cut - t_start - PERIOD - 0.02 < trace.t[-1] <= fault.at - t_start
    clock.sleep(1.0)
    s = sim_robots.plant.base_state
    assert abs(s.v) < 0.01 and abs(s.omega) < 0.01


def test_base_link_cut_faults_and_freezes_the_arm_within_200_ms(backend_factory, sim_robots: EmulatedRobots) -> None:
    clock = clock_of(sim_robots)
    backend = backend_factory(move("pd", duration=4.0))
    backend.start()
    clock.sleep(1.0)
    t_cut = clock.now()
    sim_robots.base.drop_link()
    assert clock.wait_for(lambda: backend.status != "running", 1.0)
    fault = backend.fault
    assert fault is not None and fault.kind == "link_lost" and "Pioneer" in fault.message
    assert fault.at is not None and fault.at - t_cut < 0.2  # the driver declares the link lost after 180 ms of silence
    clock.sleep(0.1)
    frozen = freezes(sim_robots, t_cut)
    assert set(frozen) == {1, 2, 3} and max(frozen.values()) - t_cut < 0.2
    # nothing reaches a base whose cable is cut: its own firmware watchdog (2 s) stops the wheels
    clock.sleep(2.5)
    assert sim_robots.base.watchdog_tripped
    s = sim_robots.plant.base_state
    assert abs(s.v) < 0.01 and abs(s.omega) < 0.01
    assert backend.trace().status == "faulted"


def _hang(backend: RobotLoop, clock: SimClock, after: float, seconds: float) -> dict[str, Any]:
    """Make the loop's computation take ``seconds`` of clock time once, in the first period after ``after`` s."""
    original = backend._reference
    seen: dict[str, Any] = {}

    def slow(t: float) -> Any:
        if t > after and not seen:
            seen.update(beat=backend._beat, start=clock.now())
            clock.sleep(seconds)  # a hung computation (or a long GC pause) inside the loop
        return original(t)

    backend._reference = slow  # type: ignore[method-assign]
    return seen


def test_watchdog_stops_a_hung_loop_after_n_late_periods(backend_factory, sim_robots: EmulatedRobots) -> None:
    clock = clock_of(sim_robots)
    limits = SafetyLimits()
    backend = backend_factory(move("pd", duration=3.0), limits)
    hang = _hang(backend, clock, 0.5, 0.5)
    backend.start()
    assert backend.wait(3.0)
    fault = backend.fault
    assert fault is not None and fault.kind == "watchdog" and fault.at is not None
    late = fault.at - hang["beat"]
    limit = limits.late_periods * PERIOD
    assert limit < late <= limit + 0.5 * PERIOD + 1e-9  # checked every half period
    assert fault.at < hang["start"] + 0.5  # while the loop still hangs
    stops = base_commands(sim_robots, Command.STOP, hang["start"])
    assert stops and 0.0 <= stops[0] - fault.at < 0.01
    frozen = freezes(sim_robots, hang["start"])
    assert set(frozen) == {1, 2, 3} and max(frozen.values()) - fault.at < 0.02
    assert backend.trace().status == "faulted"


def test_a_short_stall_is_an_overrun_not_a_fault(backend_factory, sim_robots: EmulatedRobots) -> None:
    clock = clock_of(sim_robots)
    backend = backend_factory(move("pd", duration=2.0), SafetyLimits())
    hang = _hang(backend, clock, 0.5, 0.1)  # 2.5 periods: late, but fewer than late_periods
    trace = backend.run()
    assert backend.status == "finished" and backend.fault is None
    assert backend.overruns >= 1
    t0 = hang["start"] - hang["start"] % PERIOD
    gap = np.diff(trace.t)
    assert 0.1 < gap.max() < 0.1 + 2 * PERIOD  # the stalled period (and the catch-up one)
    after = trace.t[trace.t > t0 + 0.1 + 3 * PERIOD]
    assert after.size > 10 and np.allclose(np.diff(after), PERIOD, atol=1e-9)  # back on the grid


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

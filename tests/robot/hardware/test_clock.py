"""SimClock and SimLink: simulated time that waits for every thread, and a serial line timed in it."""

from __future__ import annotations

import threading
import time

import pytest

from robot.hardware.clock import REAL_CLOCK, SimClock, SimClockError
from robot.hardware.simlink import SimLink, open_port, port_clock

SIMULATED_TIME = True
"""Deterministic: not retried (see conftest)."""


@pytest.fixture
def sim_clock():
    c = SimClock(stall_timeout=20.0)
    yield c
    c.detach()


def test_sleep_moves_time_exactly_and_threads_interleave_by_clock_time(sim_clock: SimClock) -> None:
    clock = sim_clock
    log: list[tuple[str, float]] = []

    def worker(name: str, period: float, n: int) -> None:
        for _ in range(n):
            clock.sleep(period)
            log.append((name, clock.now()))

    a = clock.thread(lambda: worker("a", 0.03, 4), "a")
    b = clock.thread(lambda: worker("b", 0.05, 3), "b")
    a.start()
    b.start()
    a.join()
    b.join()
    assert [t for _, t in log] == sorted(t for _, t in log)
    assert [(n, round(t, 9)) for n, t in log] == [("a", 0.03), ("b", 0.05), ("a", 0.06), ("a", 0.09), ("b", 0.1),
                                                  ("a", 0.12), ("b", 0.15)]
    assert clock.now() == pytest.approx(0.15)


def test_time_stands_still_while_a_thread_computes(sim_clock: SimClock) -> None:
    clock = sim_clock
    """A thread that is busy (or stalled by the machine) holds the clock: others do not see time pass."""
    woke: list[float] = []
    sleeper = clock.thread(lambda: (clock.sleep(0.01), woke.append(clock.now())), "sleeper")
    sleeper.start()
    time.sleep(0.3)  # the test thread takes part and is busy for 0.3 s of real time
    assert not woke and clock.now() == 0.0
    clock.sleep(0.02)
    sleeper.join()
    assert woke == [pytest.approx(0.01)] and clock.now() == pytest.approx(0.02)


def test_events_locks_and_conditions_wait_in_clock_time(sim_clock: SimClock) -> None:
    clock = sim_clock
    event = clock.event()
    assert not event.wait(0.5)
    assert clock.now() == pytest.approx(0.5)
    lock = clock.lock()
    cond = clock.condition()
    seen: list[float] = []

    def holder() -> None:
        with lock:
            clock.sleep(0.2)
        clock.sleep(0.1)
        with cond:
            cond.notify_all()
        event.set()

    t = clock.thread(holder, "holder")
    t.start()
    clock.sleep(0.01)
    assert not lock.acquire(timeout=0.05)  # held for 0.2 s
    assert clock.now() == pytest.approx(0.56)
    assert lock.acquire(timeout=1.0)
    seen.append(clock.now())
    lock.release()
    with cond:
        assert cond.wait(1.0)
        seen.append(clock.now())
    assert event.wait(1.0)
    t.join()
    assert seen == [pytest.approx(0.7), pytest.approx(0.8)]


def test_a_reentrant_lock_and_a_timed_join(sim_clock: SimClock) -> None:
    clock = sim_clock
    r = clock.rlock()
    with r, r:
        pass
    long = clock.thread(lambda: clock.sleep(5.0), "long")
    long.start()
    long.join(1.0)
    assert long.is_alive() and clock.now() == pytest.approx(1.0)
    long.join()
    assert not long.is_alive() and clock.now() == pytest.approx(5.0)


def test_a_deadlock_is_reported_not_hung(sim_clock: SimClock) -> None:
    clock = sim_clock
    event = clock.event()
    with pytest.raises(SimClockError, match="deadlock"):
        event.wait()


def test_a_long_wait_is_no_stall_while_the_others_go_on() -> None:
    """A loaded machine: the run takes longer in real time than ``stall_timeout``; one thread waits through it."""
    c = SimClock(stall_timeout=0.3)
    try:
        event = c.event()
        got: list[bool] = []
        waiter = c.thread(lambda: got.append(event.wait()), "waiter")
        waiter.start()
        for _ in range(20):  # 1 s of real time, 0.2 s of clock time
            c.sleep(0.01)
            time.sleep(0.05)
        event.set()
        waiter.join()
        assert got == [True] and c.now() == pytest.approx(0.2)
    finally:
        c.detach()


def test_a_thread_blocked_outside_the_clock_is_reported() -> None:
    c = SimClock(stall_timeout=0.3)
    outside = threading.Event()
    blocked = c.thread(lambda: outside.wait(5.0), "blocked")  # takes part, but blocks on a plain Event
    try:
        blocked.start()
        with pytest.raises(SimClockError, match=r"nothing moved for 0\.3 s"):
            c.sleep(1.0)
    finally:
        outside.set()
        c.detach()


def test_the_time_limit_stops_a_runaway_wait() -> None:
    c = SimClock(limit=10.0)
    try:
        with pytest.raises(SimClockError, match="time limit"):
            c.sleep(11.0)
    finally:
        c.detach()


def test_threads_outside_the_clock_wait_in_its_time_but_do_not_hold_it(sim_clock: SimClock) -> None:
    clock = sim_clock
    got: list[float] = []
    outsider = threading.Thread(target=lambda: got.append((clock.sleep(0.25), clock.now())[1]))
    outsider.start()
    time.sleep(0.05)
    clock.sleep(1.0)  # time runs on without waiting for the outsider
    outsider.join(5.0)
    assert not outsider.is_alive() and len(got) == 1 and got[0] >= 0.25
    assert clock.now() == pytest.approx(1.0)


def test_simlink_times_bytes_at_the_baud_rate(sim_clock: SimClock) -> None:
    clock = sim_clock
    link = SimLink(clock, baud=9600)
    try:
        assert port_clock(link.url) is clock and port_clock("/dev/ttyS0") is REAL_CLOCK
        host = open_port(link.url, baudrate=9600, timeout=0.5)
        host.write(b"0123456789")  # 10 bytes x 10 bits at 9600 baud = 10.4 ms on the wire
        got = link.read(1.0)
        assert got == b"0123456789" and clock.now() == pytest.approx(100 / 9600)
        link.write(b"ab")
        link.write(b"cd")  # queued behind the first chunk
        t0 = clock.now()
        assert host.read(3) == b"abc"
        assert clock.now() - t0 == pytest.approx(40 / 9600)
        t1 = clock.now()
        assert host.in_waiting == 1 and host.read(5) == b"d"  # the rest, after the 0.5 s timeout
        assert clock.now() - t1 == pytest.approx(0.5)
        host.baudrate = 38400
        t2 = clock.now()
        link.write(b"x" * 38)
        assert host.read(38) == b"x" * 38 and clock.now() - t2 == pytest.approx(380 / 38400)
        host.close()
    finally:
        link.close()
    with pytest.raises(Exception, match="no simulated link"):
        open_port(link.url, baudrate=9600, timeout=0.1)

"""Clocks of the hardware loop, the drivers and the emulators: real time, or simulated time.

Everything time-dependent in :mod:`robot.hardware` reads a :class:`Clock`: ``now()``
and ``sleep()`` (s), and the synchronisation objects it makes (events, locks,
conditions, threads), so that one object decides what "waiting 40 ms" means.

* :data:`REAL_CLOCK` (:class:`RealClock`): ``time.monotonic`` and the
  :mod:`threading` module; what the robots run on.
* :class:`SimClock`: virtual time shared by the threads it makes (and the
  threads that :meth:`SimClock.attach`). It stands still while any of them
  runs and, when all of them wait on it, jumps to the earliest time at which
  one of them is due (a timeout, a sleep's end, a byte's arrival on a
  :class:`~robot.hardware.simlink.SimLink`). A run's timing then depends only
  on the code and the simulated wire: a process stalled by the machine takes
  longer in real time, but not in the clock's time.

Rules for code that runs on a SimClock: block only through the clock (its
sleep, events, locks, conditions, thread joins, and SimLink reads); a plain
``threading`` lock is fine where its holder never waits on the clock while
holding it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, Protocol


class EventLike(Protocol):
    """What :class:`threading.Event` offers and the loop uses."""

    def is_set(self) -> bool: ...

    def set(self) -> None: ...

    def clear(self) -> None: ...

    def wait(self, timeout: float | None = None) -> bool: ...


class LockLike(Protocol):
    """A lock usable in ``with`` and with ``acquire(timeout=...)``."""

    def acquire(self, blocking: bool = True, timeout: float = -1) -> bool: ...

    def release(self) -> None: ...

    def __enter__(self) -> Any: ...

    def __exit__(self, *exc: object) -> Any: ...


class ConditionLike(LockLike, Protocol):
    """A condition variable (``wait`` with a timeout in s, ``notify``, ``notify_all``)."""

    def wait(self, timeout: float | None = None) -> bool: ...

    def notify(self, n: int = 1) -> None: ...

    def notify_all(self) -> None: ...


class Clock(Protocol):
    """Time (s, monotonic) and the synchronisation objects that wait in it."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...

    def event(self) -> EventLike: ...

    def lock(self) -> LockLike: ...

    def rlock(self) -> LockLike: ...

    def condition(self, lock: LockLike | None = None) -> ConditionLike: ...

    def thread(self, target: Callable[[], object], name: str, daemon: bool = True) -> threading.Thread: ...


class RealClock:
    """Wall-clock time: ``time.monotonic`` and the :mod:`threading` primitives."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)

    def event(self) -> EventLike:
        return threading.Event()

    def lock(self) -> LockLike:
        return threading.Lock()

    def rlock(self) -> LockLike:
        return threading.RLock()

    def condition(self, lock: LockLike | None = None) -> ConditionLike:
        return threading.Condition(lock)  # type: ignore[arg-type]

    def thread(self, target: Callable[[], object], name: str, daemon: bool = True) -> threading.Thread:
        return threading.Thread(target=target, name=name, daemon=daemon)

    def __repr__(self) -> str:
        return "RealClock()"


REAL_CLOCK = RealClock()
"""The clock of the real robots (and of everything not told otherwise)."""


class SimClockError(RuntimeError):
    """The simulated clock cannot go on: every thread waits for another, the time limit is
    reached, or nothing moved for ``stall_timeout`` s of real time."""


class _Waiter:
    __slots__ = ("cond", "deadline", "hint", "member", "ready", "result")

    def __init__(self, cond: threading.Condition, deadline: float | None, ready: Callable[[], bool] | None,
                 hint: Callable[[], float | None] | None, member: bool) -> None:
        self.cond = cond
        self.deadline = deadline
        self.ready = ready
        self.hint = hint
        self.member = member
        self.result: bool | None = None


class SimClock:
    """Virtual time for tests and dry runs (see the module docstring).

    Args:
        start: the clock's time at creation, s.
        limit: raise :class:`SimClockError` in every waiting thread rather than pass this time (s).
        stall_timeout: raise it when nothing moved (no clock time passed, no thread began or ended
            a wait) for this long in real time (a thread blocked outside the clock), s. A thread may
            wait longer than that, in real time, while others go on.
        attach: the creating thread takes part (time waits for it whenever it is not waiting itself).

    Threads made by :meth:`thread` take part from ``start()`` until they end. Threads that do
    not take part may wait on the clock too; time does not wait for them.
    """

    def __init__(self, start: float = 0.0, *, limit: float | None = None, stall_timeout: float = 120.0,
                 attach: bool = True) -> None:
        self._mutex = threading.Lock()
        self._t = float(start)
        self.limit = limit
        self.stall_timeout = stall_timeout
        self._members: set[int] = set()
        self._starting = 0
        self._waiters: list[_Waiter] = []
        self._error: str | None = None
        self._moved = time.monotonic()
        """real time of the last progress: time advanced, or a wait began or ended"""
        if attach:
            self.attach()

    def __repr__(self) -> str:
        return f"SimClock(t={self._t:.6f}, threads={len(self._members)})"

    # ----- membership ---------------------------------------------------------------
    def attach(self) -> None:
        """The calling thread takes part: time waits for it whenever it is not waiting on the clock."""
        with self._mutex:
            self._members.add(threading.get_ident())

    def detach(self) -> None:
        """The calling thread stops taking part."""
        with self._mutex:
            self._members.discard(threading.get_ident())
            self._settle()

    # ----- time ---------------------------------------------------------------------------
    def now(self) -> float:
        return self._t

    def sleep(self, seconds: float) -> None:
        with self._mutex:
            self._wait(None, max(0.0, seconds))

    def wait_for(self, ready: Callable[[], bool], timeout: float | None = None) -> bool:
        """Wait until ``ready()`` (evaluated under the clock's lock: keep it cheap) or ``timeout`` s."""
        with self._mutex:
            return self._wait(ready, timeout)

    def advance(self, seconds: float) -> None:
        """Let ``seconds`` of clock time pass (the calling thread sleeps)."""
        self.sleep(seconds)

    # ----- objects -----------------------------------------------------------------------
    def event(self) -> EventLike:
        return _SimEvent(self)

    def lock(self) -> LockLike:
        return _SimLock(self, reentrant=False)

    def rlock(self) -> LockLike:
        return _SimLock(self, reentrant=True)

    def condition(self, lock: LockLike | None = None) -> ConditionLike:
        if lock is not None and not isinstance(lock, _SimLock):
            raise TypeError("a SimClock condition needs a lock made by the same clock")
        return _SimCondition(self, lock)

    def thread(self, target: Callable[[], object], name: str, daemon: bool = True) -> threading.Thread:
        return _SimThread(self, target, name, daemon)

    # ----- the scheduler (self._mutex held) -----------------------------------------------
    def _wait(self, ready: Callable[[], bool] | None, timeout: float | None,
              hint: Callable[[], float | None] | None = None) -> bool:
        """Block the calling thread until ``ready()`` (True) or ``timeout`` s of clock time (False).

        ``hint()``: the earliest clock time at which ``ready()`` can turn true by itself (data in
        flight), or None.
        """
        if self._error is not None:
            raise SimClockError(self._error)
        if ready is not None and ready():
            return True
        if timeout is not None and timeout <= 0.0:
            return False
        deadline = None if timeout is None else self._t + timeout
        w = _Waiter(threading.Condition(self._mutex), deadline, ready, hint, threading.get_ident() in self._members)
        self._waiters.append(w)
        self._moved = time.monotonic()
        self._settle()
        while w.result is None and self._error is None:
            left = self._moved + self.stall_timeout - time.monotonic()
            if left <= 0.0:
                self._fail(f"nothing moved for {self.stall_timeout:g} s of real time at t = {self._t:.6f} s "
                           "(something blocks outside the clock)")
                break
            w.cond.wait(left)
        if w.result is None:
            if w in self._waiters:
                self._waiters.remove(w)
            raise SimClockError(self._error or "simulated clock stopped")
        return w.result

    def _release(self, w: _Waiter, result: bool) -> None:
        self._moved = time.monotonic()
        w.result = result
        self._waiters.remove(w)
        w.cond.notify()

    def _settle(self) -> None:
        """Wake the waiters that are due; when every member waits, move time to the next due one."""
        while True:
            now = self._t
            for w in list(self._waiters):
                if w.ready is not None and w.ready():
                    self._release(w, True)
                elif w.deadline is not None and w.deadline <= now:
                    self._release(w, False)
            if self._starting or sum(w.member for w in self._waiters) < len(self._members) or not self._waiters:
                return
            due = [w.deadline for w in self._waiters if w.deadline is not None]
            for w in self._waiters:
                h = w.hint() if w.hint is not None else None
                if h is not None:
                    due.append(h)
            due = [d for d in due if d > now]
            if not due:
                self._fail(f"deadlock at t = {now:.6f} s: every thread waits and nothing is due")
                return
            nxt = min(due)
            if self.limit is not None and nxt > self.limit:
                self._fail(f"time limit {self.limit:g} s reached")
                return
            self._t = nxt
            self._moved = time.monotonic()

    def _fail(self, message: str) -> None:
        if self._error is None:
            self._error = message
        for w in list(self._waiters):
            self._waiters.remove(w)
            w.cond.notify()

    def _thread_starting(self, delta: int) -> None:
        with self._mutex:
            self._starting += delta
            if delta < 0:
                self._settle()

    def _thread_entered(self) -> None:
        with self._mutex:
            self._starting -= 1
            self._members.add(threading.get_ident())

    def _thread_exited(self, thread: _SimThread) -> None:
        with self._mutex:
            self._members.discard(threading.get_ident())
            thread._finished = True
            self._settle()


class _SimEvent:
    def __init__(self, clock: SimClock) -> None:
        self._clock = clock
        self._flag = False

    def is_set(self) -> bool:
        return self._flag

    def set(self) -> None:
        with self._clock._mutex:
            self._flag = True
            self._clock._settle()

    def clear(self) -> None:
        with self._clock._mutex:
            self._flag = False

    def wait(self, timeout: float | None = None) -> bool:
        with self._clock._mutex:
            return self._clock._wait(lambda: self._flag, timeout)


class _SimLock:
    def __init__(self, clock: SimClock, reentrant: bool) -> None:
        self._clock = clock
        self._reentrant = reentrant
        self._owner: int | None = None
        self._count = 0

    def acquire(self, blocking: bool = True, timeout: float = -1) -> bool:
        me = threading.get_ident()
        clock = self._clock
        with clock._mutex:
            if self._owner == me:
                if not self._reentrant:
                    raise RuntimeError("a SimClock lock acquired twice by the same thread")
                self._count += 1
                return True
            deadline = None if timeout is None or timeout < 0 else clock._t + timeout
            while self._owner is not None:
                left = None if deadline is None else deadline - clock._t
                if not blocking or (left is not None and left <= 0.0):
                    return False
                clock._wait(lambda: self._owner is None, left)
            self._owner, self._count = me, 1
            return True

    def release(self) -> None:
        with self._clock._mutex:
            if self._owner != threading.get_ident():
                raise RuntimeError("release of a SimClock lock not held by this thread")
            self._count -= 1
            if self._count == 0:
                self._owner = None
                self._clock._settle()

    def locked(self) -> bool:
        return self._owner is not None

    def __enter__(self) -> bool:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


class _Token:
    __slots__ = ("notified",)

    def __init__(self) -> None:
        self.notified = False


class _SimCondition:
    def __init__(self, clock: SimClock, lock: _SimLock | None) -> None:
        self._clock = clock
        self._lock = lock if lock is not None else _SimLock(clock, reentrant=True)
        self._tokens: list[_Token] = []

    def acquire(self, blocking: bool = True, timeout: float = -1) -> bool:
        return self._lock.acquire(blocking, timeout)

    def release(self) -> None:
        self._lock.release()

    def __enter__(self) -> bool:
        return self._lock.acquire()

    def __exit__(self, *exc: object) -> None:
        self._lock.release()

    def wait(self, timeout: float | None = None) -> bool:
        me = threading.get_ident()
        clock, lock = self._clock, self._lock
        with clock._mutex:
            if lock._owner != me:
                raise RuntimeError("wait on a SimClock condition whose lock this thread does not hold")
            saved = lock._count
            lock._owner, lock._count = None, 0
            token = _Token()
            self._tokens.append(token)
            clock._settle()
            try:
                return clock._wait(lambda: token.notified, timeout)
            finally:
                if token in self._tokens:
                    self._tokens.remove(token)
                while lock._owner is not None:
                    clock._wait(lambda: lock._owner is None, None)
                lock._owner, lock._count = me, saved

    def notify(self, n: int = 1) -> None:
        with self._clock._mutex:
            for token in self._tokens[:n]:
                token.notified = True
            del self._tokens[:n]
            self._clock._settle()

    def notify_all(self) -> None:
        self.notify(len(self._tokens))


class _SimThread(threading.Thread):
    """A thread that takes part in a SimClock from ``start()`` to its end; ``join`` waits in clock time."""

    def __init__(self, clock: SimClock, target: Callable[[], object], name: str, daemon: bool) -> None:
        super().__init__(target=target, name=name, daemon=daemon)
        self._clock = clock
        self._finished = False

    def start(self) -> None:
        self._clock._thread_starting(+1)
        try:
            super().start()
        except BaseException:
            self._clock._thread_starting(-1)
            raise

    def run(self) -> None:
        self._clock._thread_entered()
        try:
            super().run()
        finally:
            self._clock._thread_exited(self)

    def is_alive(self) -> bool:
        return not self._finished and super().is_alive()

    def join(self, timeout: float | None = None) -> None:
        if self is threading.current_thread():
            raise RuntimeError("cannot join the current thread")
        if self.ident is None:
            raise RuntimeError("cannot join a thread before it is started")
        if self._clock.wait_for(lambda: self._finished, timeout):
            super().join(self._clock.stall_timeout)

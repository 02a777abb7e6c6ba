"""Compile (or load from numba's disk cache) every simulation entry point before it is first needed.

A cold cache costs tens of seconds per entry point; a request that triggered that compile would hang for as
long. :class:`Warmup` runs one tiny case through each entry point (:data:`ORDER`): in worker processes, one per
core, which write numba's disk cache (``MMLAB_CACHE_DIR``, shared by every process), then here, where each is
loaded from that cache as soon as its worker is done. Runs that need an entry point still being compiled wait
for it (:mod:`sim.kernel.readiness`) instead of compiling it a second time. With a warm cache the whole warm-up
takes a few seconds.

The order puts first what the first request most likely needs (the discrete loop: the default timing). Its
two halves, the control law and the plant (:data:`PARTS`), are compiled first in two workers at once, then the
loop, which loads them from the cache; the worker that finishes its half first goes on to the one-axis batches
(no code shared with the whole-robot loops). The continuous loops and the custom-law loop come after and load
the same halves. On this 2-core machine (load 4-6 from other work) a cold ``mmlab serve`` answered its first
1 s arm run after 31.5 s (``bench/cold_start.py``).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, as_completed, wait

import numpy as np

from sim.kernel import readiness
from sim.scenario import ReferenceSpec, Scenario

TINY: dict[str, dict[str, object]] = {
    readiness.DISCRETE: {"control": "discrete"},
    readiness.CONTINUOUS_RADAU: {"control": "continuous", "integrator": "radau"},
    readiness.CONTINUOUS_ROS2: {"control": "continuous", "integrator": "ros2"},
}
"""The timing of each whole-robot entry point's tiny case (10 ms of the arm)."""

ORDER = (readiness.DISCRETE, readiness.AXIS_BATCH_DISCRETE, readiness.AXIS_BATCH_CONTINUOUS,
         readiness.CONTINUOUS_RADAU, readiness.DISCRETE_CUSTOM_LAW, readiness.CONTINUOUS_ROS2,
         readiness.CONTROL_FROM_PYTHON)
"""The entry points in the order they are compiled (see the module's docstring)."""


def _run(timing: dict[str, object], controller: dict[str, object] | None = None) -> None:
    from sim.simulation import run_scenario

    run_scenario(Scenario.model_validate({"name": "warm-up", "model": "arm", "timing": {"duration": 0.01, **timing},
                                          "controller": controller or {}}))


def _batch(control: str) -> None:
    from sim.batch import AxisTuningProblem, evaluate_gains

    problem = AxisTuningProblem("arm", "elbow", "pd", ReferenceSpec(kind="step", target=0.1), duration=0.01,
                                control=control)
    evaluate_gains(problem, np.array([10.0]), np.array([1.0]))


def entry_points() -> dict[str, Callable[[], None]]:
    """Name -> a call that runs that entry point once (tiny), in :data:`ORDER`."""
    calls: dict[str, Callable[[], None]] = {name: (lambda t=timing: _run(t)) for name, timing in TINY.items()}
    calls[readiness.AXIS_BATCH_CONTINUOUS] = lambda: _batch("continuous")
    calls[readiness.AXIS_BATCH_DISCRETE] = lambda: _batch("discrete")
    calls[readiness.DISCRETE_CUSTOM_LAW] = lambda: _run({"control": "discrete"}, {"kind": "custom", "law": "tau = kp*e"})
    calls[readiness.CONTROL_FROM_PYTHON] = _law_from_python
    return {name: calls[name] for name in ORDER}


def _law_from_python() -> None:
    """:func:`sim.kernel.control_call.control_once` (the hardware loop's law, a custom run's agreement with
    the built-in laws) with a custom law and with the built-in ones."""
    from sim.custom_law.agreement import law_agreement
    from sim.simulation import run_scenario

    scenario = Scenario.model_validate({"name": "warm-up", "model": "arm", "timing": {"duration": 0.01},
                                        "controller": {"kind": "custom", "law": "tau = kp*e"}})
    law_agreement(scenario, run_scenario(scenario), samples=2)


BACKGROUND_NICENESS = 10
"""Scheduling niceness of a worker compiling anything but the first entry point: when the cores are busy, the
compile the first request waits for goes first."""


def _compile_in_worker(name: str) -> float:
    """Run entry point ``name`` once in a worker process (compiling it into the disk cache); seconds taken."""
    if name != ORDER[0] and hasattr(os, "setpriority"):
        os.setpriority(os.PRIO_PROCESS, 0, BACKGROUND_NICENESS)
    started = time.perf_counter()
    entry_points()[name]()
    return time.perf_counter() - started


CONTROL_PART = "the discrete loop's control law"
PLANT_PART = "the discrete loop's plant"
PARTS = (CONTROL_PART, PLANT_PART)
"""The two halves of the discrete loop's compile, compiled into the disk cache in two workers at once before
the loop itself (which then loads them): the loop's compile alone took their sum."""


def _compile_part_in_worker(name: str) -> float:
    """Compile part ``name`` of :data:`PARTS` for the discrete loop's argument types; seconds taken."""
    from numba import types as nt

    from sim.kernel.control_law import control_step
    from sim.kernel.plant import plant_rate, plant_rate_closed_kind

    started = time.perf_counter()
    vector, matrix, stack = nt.float64[::1], nt.float64[:, ::1], nt.float64[:, :, ::1]
    if name == CONTROL_PART:  # control_step(law None, needs, cfg, tree1, ws1, tree2, ws2, sig, t, rows, mats)
        control_step.compile((nt.none, nt.int64, vector, vector, vector, vector, vector, matrix, nt.float64, matrix, stack))
    else:
        plant_rate.compile((vector, vector))
        plant_rate_closed_kind.compile((vector, vector, nt.int64))
    return time.perf_counter() - started


def _end_with_parent(parent: int) -> None:
    """Worker start-up: end this worker when the process that started it dies (a server killed mid-compile
    leaves no compile running on its own; Linux, ``PR_SET_PDEATHSIG``; elsewhere the pool's own shutdown)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # it died before the call above
        os._exit(1)


def default_workers() -> int:
    """Worker processes for a warm-up: one per core this process may use (1: compile here, in turn)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, len(ORDER)))


class Warmup:
    """Every entry point compiled and loaded, in :data:`ORDER`, on a thread of its own.

    ``report`` gets one line per entry point as it becomes ready (its compile and load seconds, how many are
    ready, seconds since the start). ``workers``: compile processes (1: compile in this process, in turn).
    :attr:`seconds` maps each name to the seconds from the start until it was ready here.
    """

    def __init__(self, report: Callable[[str], None] | None = None, workers: int | None = None) -> None:
        self.report = report or (lambda line: None)
        self.workers = default_workers() if workers is None else max(1, workers)
        self.seconds: dict[str, float] = {}
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="kernel-warmup", daemon=True)
        self._started = 0.0

    def start(self) -> Warmup:
        """Begin compiling; runs needing an entry point not ready yet wait for it from now on."""
        readiness.begin(list(ORDER))
        self._started = time.perf_counter()
        self._thread.start()
        return self

    def join(self, timeout: float | None = None) -> dict[str, float]:
        """Wait for the warm-up to end (re-raises its error); :attr:`seconds`."""
        self._thread.join(timeout)
        if self.error is not None:
            raise self.error
        return self.seconds

    @property
    def done(self) -> bool:
        return self._started > 0.0 and not self._thread.is_alive()

    def _ready(self, name: str, compile_s: float | None, load_s: float) -> None:
        self.seconds[name] = time.perf_counter() - self._started
        how = f"compiled in {compile_s:.1f} s, loaded in {load_s:.1f} s" if compile_s is not None else f"{load_s:.1f} s"
        self.report(f"{name} ready ({how}; {len(self.seconds)}/{len(ORDER)}, {self.seconds[name]:.0f} s since start)")

    def _load(self, name: str, compile_s: float | None) -> None:
        """Run ``name`` here: from the disk cache once its worker is done (or compiled here, in turn). Runs
        waiting for it go on first: they load it too (numba's compiler lock makes one of them do it)."""
        readiness.mark_ready(name)
        started = time.perf_counter()
        entry_points()[name]()
        self._ready(name, compile_s, time.perf_counter() - started)

    def _submit_after_parts(self, pool: ProcessPoolExecutor) -> dict[Future[float], str]:
        """Compile :data:`PARTS` in two workers, then every entry point, the first as soon as its control law
        is in the cache (a worker that finished the plant part meanwhile takes the next entry point)."""
        futures: dict[Future[float], str] = {}
        parts = {pool.submit(_compile_part_in_worker, part): part for part in PARTS}
        rest = list(ORDER[1:])
        waiting = set(parts)
        while waiting:
            done, waiting = wait(waiting, return_when=FIRST_COMPLETED)
            for future in done:
                part = parts[future]
                try:
                    self.report(f"{part} compiled in {future.result():.1f} s ({time.perf_counter() - self._started:.0f} s since start)")
                except Exception as exc:  # the loop compiles it itself
                    self.report(f"{part}: the compile worker failed ({type(exc).__name__}: {exc})")
                if part == CONTROL_PART:
                    for name in (ORDER[0], *rest):
                        futures[pool.submit(_compile_in_worker, name)] = name
                    rest = []
                elif rest:
                    name = rest.pop(0)
                    futures[pool.submit(_compile_in_worker, name)] = name
        return futures

    def _run(self) -> None:
        try:
            if self.workers == 1:
                for name in ORDER:
                    self._load(name, None)
                return
            with ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                     initializer=_end_with_parent, initargs=(os.getpid(),)) as pool:
                futures = self._submit_after_parts(pool)
                for future in as_completed(futures):
                    name = futures[future]
                    try:
                        compile_s = future.result()
                    except Exception as exc:  # a worker that died: compile it here instead
                        self.report(f"{name}: the compile worker failed ({type(exc).__name__}: {exc}); compiling here")
                        compile_s = None
                    self._load(name, compile_s)
        except BaseException as exc:  # kept for join(); the waiting runs are released below
            self.error = exc
            self.report(f"warm-up failed: {type(exc).__name__}: {exc}")
        finally:
            for name in ORDER:
                readiness.mark_ready(name)


def compile_kernel(report: Callable[[str], None] | None = None, workers: int | None = None) -> dict[str, float]:
    """Every entry point compiled and loaded (blocking); seconds from the start until each was ready."""
    return Warmup(report, workers).start().join()

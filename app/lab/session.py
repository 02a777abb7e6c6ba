"""Live sessions: a Scenario executed at a real-time pace, changed while it runs.

A :class:`LiveSession` owns the simulator as its plant (policy
:data:`~app.lab.protocol.SIMULATOR`: every change allowed; the robots are the other plant,
:class:`~app.lab.robot_session.RobotSession`, with the same interface
:class:`~app.lab.protocol.LabSession`), the session's current
configuration (a :class:`~sim.scenario.Scenario`), a rolling window for the
live plots and the full-rate record of the current run. When a run reaches
its duration it becomes a Trace, is checked (validation tests) and stored.
Views (console, REST) only call these methods and read :meth:`snapshot`;
nothing here computes physics.

:class:`SessionManager` creates sessions (with a cap), frees idle ones, and
ticks every running session from one thread.
"""

from __future__ import annotations

import logging
import queue
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from app.lab import heap
from app.lab.cpu_share import fair_shares, smoothed
from app.lab.protocol import SIMULATOR, SessionError, merged_gains
from app.lab.store import RunStore, StoreError
from sim.axes import AXES
from sim.metrics import axis_metrics, itae_increment
from sim.scenario import ControllerSpec, DisturbanceSpec, Gains, ReferenceSpec, Scenario, SensorSpec
from sim.simulation import Simulation, trace_from_samples
from sim.trace import Trace

log = logging.getLogger("mmlab.sessions")

LIVE_RATE_HZ = 1000.0
PLOT_RATE_HZ = 50.0
PLOT_WINDOW_S = 10.0
MAX_RUN_S = 300.0
TRAIL_POINTS = 400
SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0)
MAX_BACKLOG_S = 1.0
"""Simulated seconds a session held back by its CPU share may fall behind and still catch up; beyond, it
just runs slower than real time."""

Status = Literal["ready", "running", "paused", "finished", "diverged"]


def default_scenario() -> Scenario:
    """The console's starting point: whole robot, PD with gains a 1 kHz discrete
    loop holds over the arm's working range (the thesis's are far too stiff
    for it), steps on every axis."""
    return Scenario.model_validate({
        "name": "live",
        "model": "mobile_manipulator",
        "controller": {"kind": "pd", "gains": {
            "base_linear": {"kp": 40.0, "kd": 68.0}, "base_angular": {"kp": 880.0, "kd": 72.0},
            "waist": {"kp": 100.0, "kd": 10.0}, "shoulder": {"kp": 100.0, "kd": 5.0}, "elbow": {"kp": 50.0, "kd": 2.0}}},
        "reference": {
            "base_linear": {"kind": "step", "target": 1.0}, "base_angular": {"kind": "step", "target": 0.5},
            "waist": {"kind": "step", "target": 0.5}, "shoulder": {"kind": "step", "target": 0.5},
            "elbow": {"kind": "step", "target": -0.5}},
        "timing": {"duration": 20.0, "control": "discrete", "rate_hz": LIVE_RATE_HZ},
    })


class RunRecord:
    """Full-rate samples of the current run in fixed-size blocks (no per-chunk
    Python objects, so a long run does not load the garbage collector, and no
    array is ever copied to grow, so a tick never stalls on a long run's record)."""

    KEYS = ("t", "y", "r", "rd", "pm", "tau", "u")
    BLOCK_ROWS = 8192
    """Rows per block (8.2 s at 1 kHz)."""

    def __init__(self) -> None:
        self._blocks: list[dict[str, np.ndarray]] = []
        self.n = 0
        self.events: list[dict[str, Any]] = []

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        """Append a chunk; a later chunk's first row repeats the previous end and is skipped."""
        rows = {k: chunk[k][1:] if self.n else chunk[k] for k in self.KEYS}
        m = rows["t"].shape[0]
        done = 0
        while done < m:
            index, used = divmod(self.n, self.BLOCK_ROWS)
            if index == len(self._blocks):
                self._blocks.append({k: np.empty((self.BLOCK_ROWS, *v.shape[1:])) for k, v in rows.items()})
            take = min(m - done, self.BLOCK_ROWS - used)
            for k, v in rows.items():
                self._blocks[index][k][used : used + take] = v[done : done + take]
            done += take
            self.n += take

    def samples(self) -> dict[str, np.ndarray]:
        """The recorded samples (copies)."""
        return {k: np.concatenate([b[k] for b in self._blocks])[: self.n] for k in self.KEYS}


class PlotRing:
    """The last ``capacity`` rows of the live plots in one preallocated array."""

    def __init__(self, capacity: int, width: int) -> None:
        self._rows = np.zeros((capacity, width))
        self._next = 0
        self.count = 0

    def append(self, row: np.ndarray) -> None:
        self._rows[self._next] = row
        self._next = (self._next + 1) % self._rows.shape[0]
        self.count = min(self.count + 1, self._rows.shape[0])

    def window(self) -> np.ndarray:
        """The rows, oldest first (a copy)."""
        if self.count < self._rows.shape[0]:
            return self._rows[: self.count].copy()
        return np.concatenate((self._rows[self._next :], self._rows[: self._next]))


class LiveSession:
    """One student's (or script's) robot: configuration, simulation, live data."""

    policy = SIMULATOR
    """What the simulator allows: everything."""
    actions_block = False
    """Its actions never wait on I/O (all in memory, well under a millisecond): the API may run them
    on its event loop."""

    def __init__(self, session_id: str, secret: str, store: RunStore | None = None, scenario: Scenario | None = None,
                 owner: str = "student", writer: RunWriter | None = None) -> None:
        self.id = session_id
        self.writer = writer
        self._save_inline = False
        self.secret = secret
        self.owner = owner
        self.store = store
        self.lock = threading.RLock()
        self.created = time.time()
        self.last_active = time.time()
        self.version = 0
        self.speed = 1.0
        self.test_name: str | None = None
        self.results: list[dict[str, Any]] = []
        self.message = ""
        self._due = 0.0
        self._behind = 0.0
        """Simulated s given up beyond ``MAX_BACKLOG_S`` (counted in ``lag``: how far behind real time the run is)."""
        self.lag = 0.0
        self.throttled = False
        """Whether the last tick was held to the session's CPU share (it runs slower than real time)."""
        self.client: str | None = None
        """Who opened it over REST (per-client caps), None for a console tab."""
        self.fresh_version: int | None = None
        """Its version when opened: still the same means never used (freed sooner)."""
        self._on_finish: list[Callable[[LiveSession, dict[str, Any]], None]] = []
        self.load(scenario or default_scenario())

    # ----- configuration ------------------------------------------------
    def load(self, scenario: Scenario, test_name: str | None = None) -> None:
        """Replace the configuration and reset to its initial state."""
        with self.lock:
            if scenario.timing.duration > MAX_RUN_S:
                raise SessionError(f"timing.duration: a live run lasts at most {MAX_RUN_S:.0f} s")
            self.scenario = scenario
            self.test_name = test_name
            self.reset()

    def reset(self) -> None:
        """Back to the initial state of the current configuration; nothing runs."""
        with self.lock:
            self.sim = Simulation(self.scenario)
            self.status: Status = "ready"
            self.record = RunRecord()
            n = len(self.axes)
            self._plot = PlotRing(int(PLOT_WINDOW_S * PLOT_RATE_HZ), 1 + 4 * n)
            self._trail: deque[tuple[float, float]] = deque(maxlen=TRAIL_POINTS)
            self._itae = np.zeros(n)
            self._last_sample: dict[str, np.ndarray] | None = None
            self._plot_next = 0.0
            self._due = 0.0
            self._behind = 0.0
            self.lag = 0.0
            first = self.sim.advance(0)
            self._ingest(first)
            self._touch()

    @property
    def axes(self) -> tuple[str, ...]:
        return AXES[self.scenario.model]

    @property
    def t(self) -> float:
        """Run time of the simulator, s."""
        return float(self.sim.t)

    def _touch(self) -> None:
        self.version += 1
        self.last_active = time.time()

    def _update_scenario(self, **changes: Any) -> None:
        data = self.scenario.model_dump()
        data.update(changes)
        self.scenario = Scenario.model_validate(data)

    def set_controller(self, kind: str) -> None:
        """Switch controller kind from the next control period on."""
        with self.lock:
            spec = ControllerSpec.model_validate({**self.scenario.controller.model_dump(), "kind": kind})
            self._update_scenario(controller=spec.model_dump())
            self.sim.set_controller(self.scenario.controller)
            self._event("controller", controller=kind)
            self._touch()

    def set_gains(self, gains: dict[str, Gains | dict[str, float]]) -> None:
        """Change gains of some axes (validated; unknown axes refused)."""
        with self.lock:
            parsed, controller = merged_gains(self.scenario, self.axes, gains)
            self._update_scenario(controller=controller)
            for a, g in parsed.items():
                self.sim.set_gains(a, g.kp, g.kd)
            self._event("gains", gains={a: g.model_dump() for a, g in parsed.items()})
            self._touch()

    def set_reference(self, axis: str, spec: ReferenceSpec) -> None:
        """Replace one axis's reference (its times are run times, s)."""
        with self.lock:
            if axis not in self.axes:
                raise SessionError(f"reference: unknown axis '{axis}' for model '{self.scenario.model}'")
            refs = {a: r.model_dump() for a, r in self.scenario.reference.items()}
            refs[axis] = spec.model_dump()
            self._update_scenario(reference=refs)
            self.sim.set_reference(axis, spec)
            self._event("reference", axis=axis, spec=spec.model_dump())
            self._touch()

    def set_sensor(self, spec: SensorSpec) -> None:
        """Switch sensors (ideal / encoder with noise counts) from the next sample on."""
        with self.lock:
            self._update_scenario(sensor=spec.model_dump())
            self.sim.set_sensor(self.scenario.sensor)
            self._event("sensor", spec=spec.model_dump())
            self._touch()

    def set_speed(self, speed: float) -> None:
        """Simulated seconds per wall second (0.25 to 4)."""
        if not (isinstance(speed, int | float) and 0.25 <= float(speed) <= 4.0):
            raise SessionError("speed: must be between 0.25 and 4 (times real time)")
        with self.lock:
            self.speed = float(speed)
            self._touch()

    def apply_disturbance(self, spec: DisturbanceSpec, start_in: float = 0.0) -> DisturbanceSpec:
        """Add a pulse starting ``start_in`` s from now; its [t0, t1) is shifted to run time."""
        if not (isinstance(start_in, int | float) and 0.0 <= float(start_in) <= MAX_RUN_S):
            raise SessionError(f"start_in: a pulse starts between now (0) and {MAX_RUN_S:.0f} s from now, not {start_in!r} s")
        with self.lock:
            width = spec.t1 - spec.t0
            t0 = self.sim.t + float(start_in)
            placed = DisturbanceSpec.model_validate({**spec.model_dump(), "t0": t0, "t1": t0 + width})
            check = Scenario.model_validate({**self.scenario.model_dump(), "disturbances": [placed.model_dump()],
                                             "timing": {**self.scenario.timing.model_dump(), "duration": max(
                                                 self.scenario.timing.duration, t0 + width + 1.0)}})
            del check
            self.sim.set_disturbances([*self.sim.disturbances, placed])
            self._event("disturbance", spec=placed.model_dump())
            self._touch()
            return placed

    # ----- running ------------------------------------------------------
    def run(self) -> None:
        """Start or resume."""
        with self.lock:
            if self.status in ("finished", "diverged"):
                raise SessionError(f"the run has {self.status}; reset the session to run again")
            self.status = "running"
            self._touch()

    def pause(self) -> None:
        with self.lock:
            if self.status == "running":
                self.status = "paused"
                self._touch()

    def on_finish(self, callback: Callable[[LiveSession, dict[str, Any]], None]) -> None:
        """Call ``callback(session, result)`` whenever a run ends."""
        self._on_finish.append(callback)

    def tick(self, wall_dt: float, max_steps: int | None = None) -> None:
        """Advance by ``wall_dt * speed`` simulated seconds (called by the manager), at most ``max_steps``
        periods (the session's CPU share): what is left stays due, up to ``MAX_BACKLOG_S``; the lag counts
        all of it (how far the run is behind real time, in wall s).

        A run that ends here is saved from the session's :class:`RunWriter`
        when it has one, so a slow or locked store does not hold up the
        manager's other sessions (:meth:`advance_now` saves before it returns)."""
        with self.lock:
            if self.status != "running":
                return
            dt = self.sim.dt
            self._due += wall_dt * self.speed
            remaining = self.scenario.timing.n_steps - self.sim.step_index
            n = min(int(self._due / dt + 1e-9), remaining)
            self.throttled = max_steps is not None and n > max_steps
            if self.throttled:
                n = max_steps
            if n > 0:
                self._due -= n * dt
                chunk = self.sim.advance(n)
                self._ingest(chunk)
            if self._due > MAX_BACKLOG_S:  # beyond catching up: the session runs slower than real time
                self._behind += self._due - MAX_BACKLOG_S
                self._due = MAX_BACKLOG_S
            self.lag = (max(0.0, self._due - dt) + self._behind) / max(self.speed, 1e-9)
            if self.sim.status != "running":
                self._finish("diverged")
            elif self.sim.step_index >= self.scenario.timing.n_steps:
                self._finish("finished")

    def advance_now(self, seconds: float) -> None:
        """Run ``seconds`` of simulated time at once (scripts and tests)."""
        with self.lock:
            if self.status in ("finished", "diverged"):
                raise SessionError(f"the run has {self.status}; reset the session first")
            previous = self.status
            self.status = "running"
            self._save_inline = True
            try:
                self.tick(seconds / self.speed)
            finally:
                self._save_inline = False
            if self.status == "running":
                self.status = previous if previous != "ready" else "paused"

    def _ingest(self, chunk: dict[str, np.ndarray]) -> None:
        if chunk["t"].size == 0:
            return
        self.record.add(chunk)
        nv = len(self.axes)
        t = chunk["t"]
        y = chunk["y"]
        err = chunk["r"] - y[:, :nv]
        self._itae += itae_increment(t, err)  # a later chunk's first row repeats the previous end
        # decimated plot window: [t, pos(nv), ref(nv), err(nv), itae(nv)] (itae at the chunk end)
        step = 1.0 / PLOT_RATE_HZ
        idx = np.flatnonzero(t >= self._plot_next - 1e-12)
        if idx.size:
            picks = [idx[0]]
            for i in idx[1:]:
                if t[i] >= t[picks[-1]] + step - 1e-12:
                    picks.append(i)
            for i in picks:
                self._plot.append(np.concatenate(([t[i]], y[i, :nv], chunk["r"][i], err[i], self._itae)))
            self._plot_next = float(t[picks[-1]]) + step
        if "base_linear" in self.axes:
            xy = y[-1, 2 * nv : 2 * nv + 2]
            if not self._trail or np.hypot(xy[0] - self._trail[-1][0], xy[1] - self._trail[-1][1]) > 0.01:
                self._trail.append((float(xy[0]), float(xy[1])))
        self._last_sample = {k: v[-1] for k, v in chunk.items()}

    def _event(self, kind: str, **data: Any) -> None:
        self.record.events.append({"t": float(self.sim.t), "kind": kind, **data})

    def _finish(self, status: str) -> None:
        self.status = "diverged" if status == "diverged" else "finished"
        samples = self.record.samples()
        trace = trace_from_samples(self.scenario, samples, "diverged" if status == "diverged" else "finished",
                                   self.sim.t_fail, 0.0)
        result = self._result(trace)
        self.message = f"run {self.status}" + (f" at t = {self.sim.t_fail:.3f} s" if self.sim.t_fail is not None else "")
        self.results.append(result)
        events = list(self.record.events)
        if self.store is not None and self.writer is not None and not self._save_inline:
            self.writer.submit(lambda: self._save(trace, events, result))
        else:
            self._save(trace, events, result)

    def _save(self, trace: Trace, events: list[dict[str, Any]], result: dict[str, Any]) -> None:
        """Store the finished run (its id goes into ``result``), then tell the on_finish callbacks."""
        run_id, problem = None, ""
        if self.store is not None:
            try:
                run_id = self.store.add(trace, self.id, events)
            except StoreError as exc:
                problem = f"; not saved: {exc}"
                log.warning("session %s: run %r not saved: %s", self.id, trace.scenario.name, exc)
        with self.lock:
            result["run_id"] = run_id
            self.message += problem
            self._touch()
        for cb in list(self._on_finish):
            cb(self, result)

    def _result(self, trace: Trace) -> dict[str, Any]:
        metrics = {a: axis_metrics(trace.t, trace.position[:, i], trace.reference[:, i]) for i, a in enumerate(trace.axes)}
        result: dict[str, Any] = {
            "name": self.test_name or self.scenario.name, "status": trace.status, "t_fail": trace.t_fail,
            "controller": self.scenario.controller.kind,
            "gains": {a: g.model_dump() for a, g in self.scenario.controller.gains.items()},
            "metrics": metrics, "run_id": None,
        }
        if self.test_name:
            from experiments.validation import get_test

            checks, numbers = get_test(self.test_name).check(trace, self.sim.params)
            result["test"] = {"passed": trace.status == "finished" and all(c.passed for c in checks),
                              "numbers": numbers, "checks": [c.as_dict() for c in checks]}
        return result

    def start_test(self, name: str) -> None:
        """Load one of the thesis's validation tests and run it live."""
        from experiments.validation import get_test

        try:
            test = get_test(name)
        except KeyError as exc:
            raise SessionError(str(exc).strip("'\"")) from None
        with self.lock:
            self.load(test.scenario(), test_name=name)
            self.run()

    # ----- views --------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """Everything a view shows, as plain numbers (SI, radians)."""
        with self.lock:
            last = self._last_sample
            nv = len(self.axes)
            y = last["y"] if last is not None else np.zeros(2 * nv)
            pos = y[:nv]
            xy = y[2 * nv : 2 * nv + 2] if y.shape[0] > 2 * nv else np.zeros(2)
            ref = last["r"] if last is not None else np.zeros(nv)
            active = [d.model_dump() for d in self.sim.disturbances if d.t0 <= self.sim.t < d.t1]
            return {
                "id": self.id, "status": self.status, "t": float(self.sim.t), "duration": self.scenario.timing.duration,
                "model": self.scenario.model, "axes": list(self.axes), "speed": self.speed, "lag": self.lag,
                "throttled": self.throttled,
                "position": pos.tolist(), "velocity": y[nv : 2 * nv].tolist(), "reference": ref.tolist(),
                "base_xy": xy.tolist(), "measured": (last["pm"] if last is not None else pos).tolist(),
                "actuator": (last["u"] if last is not None else np.zeros(0)).tolist(),
                "generalized_force": (last["tau"] if last is not None else np.zeros(nv)).tolist(),
                "itae": self._itae.tolist(), "active_disturbances": active, "test": self.test_name,
                "controller": self.scenario.controller.kind, "version": self.version, "message": self.message,
                "trail": list(self._trail),
            }

    def plot_window(self) -> np.ndarray:
        """Rolling window (rows: t, positions, references, errors, running ITAE)."""
        with self.lock:
            return self._plot.window()

    def current_trace(self) -> Trace:
        """The run so far as a Trace (for downloads)."""
        with self.lock:
            return trace_from_samples(self.scenario, self.record.samples(), self.status, self.sim.t_fail, 0.0)

    def stability(self) -> dict[str, Any]:
        """Will the discrete loop hold the current gains? :func:`sim.stability.discrete_loop_stability`
        linearised at the current configuration; not applicable to continuous control or no controller."""
        from sim.stability import discrete_loop_stability

        with self.lock:
            kind = self.scenario.controller.kind
            timing = self.scenario.timing
            out: dict[str, Any] = {"controller": kind, "control": timing.control, "rate_hz": timing.rate_hz,
                                   "applicable": False, "stable": None, "spectral_radius": None}
            if kind == "none":
                return {**out, "message": "no feedback controller: nothing to check"}
            if timing.control == "continuous":
                return {**out, "message": "continuous control: the controller runs inside the integrator, no discrete-loop limit"}
            nv = len(self.axes)
            y = self.sim.y.copy()
            q0 = np.concatenate((y[2 * nv : 2 * nv + 2], y[1:nv])) if "base_linear" in self.axes else y[:nv]
            if not np.all(np.isfinite(q0)):
                return {**out, "message": f"the run has {self.status} (the state is not finite): reset the session first"}
            kp, kd = self.sim.ctrl.kp.copy(), self.sim.ctrl.kd.copy()
            model, dt, encoder = self.sim.model, self.sim.dt, self.scenario.sensor.kind == "encoder"
        report = discrete_loop_stability(model, q0, kp, kd, dt, "pd" if kind == "pd" else "ctp", encoder)
        return {**out, "applicable": True, "stable": report.stable, "spectral_radius": report.spectral_radius,
                "message": report.message()}


class RunWriter:
    """Saves finished runs from its own thread, in the order they finished."""

    def __init__(self) -> None:
        self._queue: queue.Queue[Callable[[], None]] = queue.Queue()
        self._thread = threading.Thread(target=self._loop, name="mmlab-run-writer", daemon=True)
        self._thread.start()

    def submit(self, job: Callable[[], None]) -> None:
        self._queue.put(job)

    def _loop(self) -> None:
        while True:
            job = self._queue.get()
            try:
                job()
            except Exception:  # a failed save is reported by the job itself; never stop the writer
                log.exception("saving a finished run failed")

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until what was queued so far is saved (False on timeout)."""
        done = threading.Event()
        self._queue.put(done.set)
        return done.wait(timeout)


class SessionLimitError(SessionError):
    """No room for another session."""


class SessionManager:
    """Creates, finds and frees sessions; ticks the running ones from one thread."""

    def __init__(self, store: RunStore | None = None, max_sessions: int = 12, idle_timeout: float = 1800.0,
                 tick_hz: float = 100.0, *, max_per_client: int | None = None, instructor_slots: int = 0,
                 fresh_timeout: float | None = None, cpu_share: float = 1.0) -> None:
        self.store = store
        self.max_sessions = max_sessions
        self.idle_timeout = idle_timeout
        self.tick_hz = tick_hz
        self.max_per_client = max_per_client
        """Sessions one REST client may hold (None: no cap; the instructor has none)."""
        self.instructor_slots = min(instructor_slots, max_sessions)
        """Places of ``max_sessions`` only the instructor may take."""
        self.fresh_timeout = fresh_timeout
        """A REST session never changed since it was opened is freed after this many s (None: idle_timeout)."""
        self.cpu_share = cpu_share
        """Share of the tick thread's time the running sessions may compute, split fairly between them."""
        self._cost: dict[str, float] = {}
        self._clock = time.perf_counter
        """What a session's tick costs is read on: wall time, so a machine that gives the tick thread less than
        a core (other processes, the GIL) shows as dearer steps and the budget holds in real time."""
        self._building_by: dict[str, int] = {}
        self._sessions: dict[str, LiveSession] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._writer = RunWriter()
        self._building = 0
        self.max_lag = 0.0

    def create(self, scenario: Scenario | None = None, owner: str = "student", client: str | None = None,
               instructor: bool = False) -> LiveSession:
        """A new session; its place is reserved under the lock and it is built outside it (the first
        build of a model takes ~0.4 s, and :meth:`get` runs on the API's event loop).

        ``client`` (a REST caller) is held to ``max_per_client``; only the ``instructor`` may take the last
        ``instructor_slots`` places."""
        with self._lock:
            self._reap_locked()
            self._check_room_locked(client, instructor)
            self._building += 1
            if client is not None:
                self._building_by[client] = self._building_by.get(client, 0) + 1
        session = None
        try:
            session = LiveSession(secrets.token_hex(6), secrets.token_urlsafe(18), self.store, scenario, owner,
                                  self._writer)
            session.client = client
            session.fresh_version = session.version
        finally:
            with self._lock:
                self._building -= 1
                if client is not None:
                    self._building_by[client] -= 1
                    if not self._building_by[client]:
                        del self._building_by[client]
                if session is not None:
                    self._sessions[session.id] = session
        heap.settle()
        return session

    def _check_room_locked(self, client: str | None, instructor: bool) -> None:
        taken = len(self._sessions) + self._building
        if taken >= self.max_sessions:
            raise SessionLimitError(f"the lab is full: {self.max_sessions} sessions are open; close one or try again later")
        if not instructor and taken >= self.max_sessions - self.instructor_slots:
            raise SessionLimitError(f"the lab is full: {taken} sessions are open and the last {self.instructor_slots} "
                                    "place(s) are kept for the instructor; close one or try again later")
        if client is not None and not instructor and self.max_per_client is not None:
            mine = sum(s.client == client for s in self._sessions.values()) + self._building_by.get(client, 0)
            if mine >= self.max_per_client:
                raise SessionLimitError(f"you already have {mine} sessions open (the limit per client is "
                                        f"{self.max_per_client}); close one (DELETE /sessions/{{id}})")

    def get(self, session_id: str) -> LiveSession | None:
        with self._lock:
            return self._sessions.get(session_id)

    def frames(self, wanted: list[tuple[LiveSession, bool]]) -> list[tuple[bool, dict[str, Any], np.ndarray | None]]:
        """What views draw of sessions each frame: for each (session, plots), (still managed here, its
        snapshot, its plot window when ``plots``)."""
        return [(self.get(s.id) is not None, s.snapshot(), s.plot_window() if plots else None) for s, plots in wanted]

    def list(self) -> list[LiveSession]:
        with self._lock:
            return list(self._sessions.values())

    def delete(self, session_id: str) -> bool:
        with self._lock:
            gone = self._sessions.pop(session_id, None) is not None
        if gone:
            heap.released()
        return gone

    def replace(self, session: Any) -> bool:
        """Put ``session`` where the session with its id is (e.g. the same session on the robots); False if gone."""
        with self._lock:
            if session.id not in self._sessions:
                return False
            self._sessions[session.id] = session
            return True

    def _reap_locked(self) -> None:
        now = time.time()
        fresh = self.idle_timeout if self.fresh_timeout is None else min(self.fresh_timeout, self.idle_timeout)
        for sid, s in list(self._sessions.items()):
            never_used = getattr(s, "client", None) is not None and s.version == getattr(s, "fresh_version", None)
            if now - s.last_active > (fresh if never_used else self.idle_timeout):
                del self._sessions[sid]
                self._cost.pop(sid, None)
                heap.released()

    def start(self) -> None:
        """Start the tick thread."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="mmlab-sessions", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop ticking and save the runs that have finished."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._writer.flush()

    def _tick_all(self, wall_dt: float) -> None:
        """Tick every session once; the running simulated ones share ``cpu_share * wall_dt`` s of compute
        (:func:`~app.lab.cpu_share.fair_shares` over what each one's due time costs at its measured cost)."""
        sessions = self.list()
        budgeted = [s for s in sessions if isinstance(s, LiveSession) and s.status == "running"]
        demands = [self._cost.get(s.id, 0.0) * (s._due + wall_dt * s.speed) for s in budgeted]
        shares = fair_shares(demands, self.cpu_share * wall_dt)
        held = {s.id: share for s, share, demand in zip(budgeted, shares, demands, strict=True) if demand > share * (1 + 1e-9)}
        for s in sessions:
            cost = self._cost.get(s.id)
            max_steps = None
            if s.id in held and cost:  # only a session asking more than its share is held to it
                max_steps = max(1, int(held[s.id] / cost / s.sim.dt))
            t_sim, t_wall = s.t, self._clock()
            try:
                if max_steps is None:
                    s.tick(wall_dt)
                else:
                    s.tick(wall_dt, max_steps)
            except Exception as exc:  # a broken session must not stop the others
                with s.lock:
                    s.status = "paused"
                    s.message = f"stopped: {type(exc).__name__}: {exc}"
            advanced = s.t - t_sim
            if isinstance(s, LiveSession) and s.status == "running" and advanced > 0:
                self._cost[s.id] = smoothed(cost, (self._clock() - t_wall) / advanced)
            self.max_lag = max(self.max_lag, s.lag)

    def _loop(self) -> None:
        period = 1.0 / self.tick_hz
        last = time.perf_counter()
        reap_at = time.time() + 60.0
        compact_at = time.time() + 5.0
        while not self._stop.is_set():
            now = time.perf_counter()
            wall_dt = min(now - last, 0.25)
            last = now
            self._tick_all(wall_dt)
            if time.time() > reap_at:
                with self._lock:
                    self._reap_locked()
                reap_at = time.time() + min(60.0, (self.fresh_timeout or 240.0) / 4)
            if time.time() > compact_at:
                if not any(s.status == "running" for s in self.list()):
                    heap.compact()  # a full collection only while no session runs
                compact_at = time.time() + 5.0
            self._stop.wait(max(0.0, period - (time.perf_counter() - now)))

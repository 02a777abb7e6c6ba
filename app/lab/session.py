"""Live sessions: a Scenario executed at a real-time pace, changed while it runs.

:class:`LiveSession` is the one session class. It owns a plant (:class:`~app.lab.protocol.Plant`:
the simulator, :class:`~app.lab.plants.sim_plant.SimPlant`, or the robots,
:class:`~app.lab.plants.robot_plant.RobotPlant`) and the plant's policy, the session's current
configuration (a :class:`~sim.scenario.Scenario`), a rolling window for the live plots and the
full-rate record of the current run. Changes go through the policy to the plant; when a run ends
the plant gives its Trace, which is checked (validation tests) and stored. Views (console, REST)
only call the methods of :class:`~app.lab.protocol.LabSession` and read :meth:`snapshot`; nothing
here computes physics.

:class:`~app.lab.session_manager.SessionManager` creates sessions (with a cap), frees idle ones, and
ticks every running session from one thread.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from pydantic import ValidationError

from app.lab.labs import run_config
from app.lab.plants.sim_plant import PLOT_RATE_HZ, SimPlant
from app.lab.protocol import MAX_RUN_S, Plant, SessionError, merged_gains
from app.lab.run_record import LiveView, RunRecord, RunWriter
from app.lab.store import RunStore
from experiments.store_errors import StoreError
from robot.model.axes import ACTUATORS, AXES
from sim.build import base_model_of
from sim.metrics import axis_metrics
from sim.scenario import DisturbanceSpec, Gains, ReferenceSpec, Scenario, SensorSpec
from sim.simulation import Simulation
from sim.trace import Trace

__all__ = ["LIVE_RATE_HZ", "SPEEDS", "TRAIL_POINTS", "LiveSession", "default_scenario"]

log = logging.getLogger("mmlab.sessions")

LIVE_RATE_HZ = 1000.0
TRAIL_POINTS = 400
SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0)

BASE_MODELS = ("no_slip", "slip")
"""The base dynamics a session can run (``Scenario.base_model``)."""

Status = Literal["ready", "running", "paused", "finished", "diverged", "stopped", "faulted", "estopped"]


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


class LiveSession:
    """One student's (or script's) robot: configuration, plant, live data.

    Parameters
    ----------
    session_id : str
        The session's id (in its URLs).
    secret : str
        What a client sends (``X-Session-Secret``) to change the session.
    store : RunStore or None
        Where its finished runs are saved; None: not saved.
    scenario : Scenario or None
        Its first configuration; None: :func:`default_scenario`.
    owner : str
        Who opened it: ``"student"`` (the default, a console tab), ``"api"`` (a REST client) or ``"instructor"``.
    writer : RunWriter or None
        Saves runs off the tick thread; None: saved inline.
    plant : Plant or None
        What the session drives; None: the simulator.
    """

    def __init__(self, session_id: str, secret: str, store: RunStore | None = None, scenario: Scenario | None = None,
                 owner: str = "student", writer: RunWriter | None = None, plant: Plant | None = None) -> None:
        self.plant: Plant = plant if plant is not None else SimPlant()
        self.policy = self.plant.policy
        """What the plant allows."""
        self.actions_block = self.plant.actions_block
        """Whether its actions may wait on I/O (the API then runs them in worker threads, never on its event loop)."""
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
        self.lag = 0.0
        self.status: Status = "ready"
        self._refresh_pending = False
        self._on_finish: list[Callable[[LiveSession, dict[str, Any]], None]] = []
        self.client: str | None = None
        """Who opened it over REST (per-client caps), None for a console tab."""
        self.fresh_version: int | None = None
        """Its version when opened: still the same means never used (freed sooner)."""
        self._student: Scenario | None = None
        """The configuration a check replaced; Reset brings it back."""
        self._base_model: tuple[Scenario | None, str] = (None, "no_slip")
        self.lab_step: dict[str, Any] | None = None
        """The guided-lab step loaded last (``lab``, ``step``): a run started from now on is that step's."""
        self._run_lab_step: dict[str, Any] | None = None
        self.load(scenario or default_scenario())

    # ----- configuration ------------------------------------------------
    def load(self, scenario: Scenario, test_name: str | None = None) -> None:
        """Replace the configuration and reset to its initial state."""
        with self.lock:
            if scenario.timing.duration > MAX_RUN_S:
                raise SessionError(f"timing.duration: a live run lasts at most {MAX_RUN_S:.0f} s")
            scenario = self.plant.prepare(scenario, test_name, self.status == "running")
            self._end_current()
            self.scenario = scenario
            self.test_name = test_name
            self._student = None
            self._restart()

    def reset(self) -> None:
        """Back to the initial state; nothing runs (a run on the robots is stopped and stored; after a
        fault or an e-stop they are reconnected). A loaded check is unloaded and the configuration it
        replaced (controller, gains, references) comes back."""
        with self.lock:
            self._end_current()
            if self.test_name is not None and self._student is not None:
                self.scenario, self.test_name, self._student = self._student, None, None
            self._restart()

    def _end_current(self) -> None:
        """Stop a running run; a simulated run left before its end stays in the results as
        "interrupted" (not stored); on the robots the halted run is stored as usual."""
        if self.status == "running":
            self.pause()
        if self.status == "paused" and self.t > 0.0:
            trace = self.plant.current_trace(self.scenario, self.record.samples(), "interrupted")
            result = self._result(trace, check=False)
            result["status"] = "interrupted"
            self.results.append(result)

    def _restart(self) -> None:
        with self.lock:
            status, message = self.plant.reset(self.scenario, self.status)
            self.status = status
            self.message = ""
            if message is not None:
                self.message = message
            self.record = RunRecord()
            self.view = LiveView(self.axes, self.plant.plot_rows, PLOT_RATE_HZ, TRAIL_POINTS)
            self.lag = 0.0
            first = self.plant.first()
            if first is not None:
                self._ingest(first)
            self._touch()

    @property
    def axes(self) -> tuple[str, ...]:
        return AXES[self.scenario.model]

    @property
    def throttled(self) -> bool:
        """Whether the last tick was held to the session's CPU share (it runs slower than real time)."""
        return bool(getattr(self.plant, "throttled", False))

    @property
    def t(self) -> float:
        """Run time of the last sample, s."""
        return float(self.plant.t)

    @property
    def t_fail(self) -> float | None:
        return self.plant.t_fail

    @property
    def sim(self) -> Simulation:
        """The simulator (a session on the simulator only)."""
        return self.plant.sim  # type: ignore[attr-defined]

    def _touch(self, refresh_views: bool = False) -> None:
        self.version += 1
        self.last_active = time.time()
        if refresh_views:
            self._refresh_pending = True

    def _update_scenario(self, **changes: Any) -> None:
        data = self.scenario.model_dump()
        data.update(changes)
        self.scenario = Scenario.model_validate(data)

    def stored_runs(self) -> list[dict[str, Any]]:
        """The session's ended runs that are in the run store, oldest first: index (in ``results``), name,
        status and run id."""
        with self.lock:
            return [{"index": i, "name": r.get("name"), "status": r.get("status"), "run_id": r["run_id"]}
                    for i, r in enumerate(self.results) if r.get("run_id")]

    def mark_lab_step(self, lab: str, step: int) -> None:
        """A guided lab's step was loaded: the runs started from now on are that step's (``result["lab_step"]``)."""
        with self.lock:
            self.lab_step = {"lab": str(lab), "step": int(step)}
            self._touch()

    def _begin_run(self) -> None:
        """A run starts from its initial state: it belongs to the lab step loaded now."""
        self._run_lab_step = None if self.lab_step is None else dict(self.lab_step)
        if self._run_lab_step is not None:
            self._event("lab_step", **self._run_lab_step)

    def set_model_params(self, params: dict[str, Any]) -> None:
        """Use ``params`` (dotted keys into the params file, e.g. an identified overlay) as the CTP's model,
        ``controller.model_params``; the session is reset to its initial state with it (a model is built once
        per run). The plant (the simulated robot) is unchanged."""
        with self.lock:
            if self.test_name is not None:
                raise SessionError(f"a model check ({self.test_name}) is loaded: Reset unloads it, then use the model")
            data = self.scenario.model_dump()
            data["controller"]["model_params"] = dict(params)
            try:
                scenario = Scenario.model_validate(data)
            except ValidationError as exc:
                raise SessionError(exc.errors()[0]["msg"]) from None
            self.load(scenario)
            self._event("model_params", keys=sorted(params))

    def set_controller(self, kind: str, law: str | None = None) -> None:
        """Switch controller kind from the next control period on (on the robots a change of family,
        PD <-> CTP, loads that family's hardware gains); ``law``: the text of a ``custom`` law
        (docs/custom_law.md), refused with SessionError naming its line and column."""
        with self.lock:
            if (kind == "custom") != (law is not None):
                raise SessionError("law: give a law exactly when the kind is 'custom'")
            spec, note = self.plant.controller_for(self.scenario, kind)
            try:
                self._update_scenario(controller={**spec.model_dump(), "law": law})
            except ValidationError as exc:
                raise SessionError(exc.errors()[0]["msg"].removeprefix("Value error, ")) from None
            self.plant.set_controller(self.scenario.controller)
            self._event("controller", controller=kind)
            if note:
                self.message = note
            self._touch(refresh_views=bool(note))

    def set_gains(self, gains: dict[str, Gains | dict[str, float]]) -> None:
        """Change gains of some axes (validated; unknown axes refused, and gains the plant's loop cannot hold)."""
        with self.lock:
            parsed, controller = merged_gains(self.scenario, self.axes, gains)
            self.policy.check_gains(self.scenario.controller.kind, parsed)
            self._update_scenario(controller=controller)
            for a, g in parsed.items():
                self.plant.set_gains(a, g.kp, g.kd)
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
            self.plant.set_reference(axis, spec)
            self._event("reference", axis=axis, spec=spec.model_dump())
            self._touch()

    def set_sensor(self, spec: SensorSpec) -> None:
        """Switch sensors (ideal / encoder with noise counts) from the next sample on."""
        if not self.policy.sensor_changes:
            self.policy.refuse("sensor")
        with self.lock:
            self._update_scenario(sensor=spec.model_dump())
            self.plant.set_sensor(self.scenario.sensor)
            self._event("sensor", spec=spec.model_dump())
            self._touch()

    def set_speed(self, speed: float) -> None:
        """Simulated seconds per wall second (0.25 to 4)."""
        if self.policy.real_time_only:
            if speed != 1.0:
                self.policy.refuse("speed")
            return
        if not (isinstance(speed, int | float) and 0.25 <= float(speed) <= 4.0):
            raise SessionError("speed: must be between 0.25 and 4 (times real time)")
        with self.lock:
            self.speed = float(speed)
            self._touch()

    def apply_disturbance(self, spec: DisturbanceSpec, start_in: float = 0.0) -> DisturbanceSpec:
        """Add a pulse starting ``start_in`` s from now; its [t0, t1) is shifted to run time."""
        if not self.policy.disturbances:
            self.policy.refuse("disturbances")
        if not (isinstance(start_in, int | float) and 0.0 <= float(start_in) <= MAX_RUN_S):
            raise SessionError(f"start_in: a pulse starts between now (0) and {MAX_RUN_S:.0f} s from now, not {start_in!r} s")
        with self.lock:
            width = spec.t1 - spec.t0
            t0 = self.plant.t + float(start_in)
            placed = DisturbanceSpec.model_validate({**spec.model_dump(), "t0": t0, "t1": t0 + width})
            check = Scenario.model_validate({**self.scenario.model_dump(), "disturbances": [placed.model_dump()],
                                             "timing": {**self.scenario.timing.model_dump(), "duration": max(
                                                 self.scenario.timing.duration, t0 + width + 1.0)}})
            del check
            self.plant.set_disturbances([*self.plant.disturbances, placed])
            self._event("disturbance", spec=placed.model_dump())
            self._touch()
            return placed

    # ----- running ------------------------------------------------------
    def run(self) -> None:
        """Start or resume (on the robots: start a run from where they stand)."""
        with self.lock:
            if self.status in self.plant.ended:
                raise SessionError(f"the run has {'been ' if self.status == 'stopped' else ''}{self.status}; "
                                   "reset the session to run again")
            if self.status != "running":
                if self.status == "ready":
                    self._begin_run()
                self.message = ""
                note = self.plant.start(self.scenario)
                if note:
                    self.message = note
            self.status = "running"
            self._touch()

    def pause(self) -> None:
        """Pause; on the robots stop the run (base stopped, arm frozen; it ends, reset to run again)."""
        with self.lock:
            if self.status != "running":
                return
            if self.plant.halt():
                self._collect(0.0)
            else:
                self.status = "paused"
                self.message = ""
                self._touch()

    def on_finish(self, callback: Callable[[LiveSession, dict[str, Any]], None]) -> None:
        """Call ``callback(session, result)`` whenever a run ends."""
        self._on_finish.append(callback)

    def tick(self, wall_dt: float, max_steps: int | None = None) -> None:
        """Advance by ``wall_dt * speed`` simulated seconds (called by the manager), at most ``max_steps``
        control periods (the session's CPU share; the rest stays due, see the simulator plant).

        A run that ends here is saved from the session's :class:`RunWriter`
        when it has one, so a slow or locked store does not hold up the
        manager's other sessions (:meth:`advance_now` saves before it returns)."""
        with self.lock:
            if self._refresh_pending:
                self._refresh_pending = False
                self.version += 1
            if self.status != "running":
                return
            self._collect(wall_dt, max_steps)

    def _collect(self, wall_dt: float, max_steps: int | None = None) -> None:
        """The plant's new samples after ``wall_dt`` wall seconds; when its run has ended, the result."""
        chunk, ended = self.plant.advance(wall_dt, self.speed, self.scenario, max_steps)
        if chunk is not None:
            self._ingest(chunk)
        self.lag = self.plant.lag
        if ended is not None:
            self._finish(ended)

    def advance_now(self, seconds: float) -> None:
        """Run ``seconds`` of simulated time at once (scripts and tests)."""
        if self.policy.real_time_only:
            self.policy.refuse("advance")
        with self.lock:
            if self.status in ("finished", "diverged"):
                raise SessionError(f"the run has {self.status}; reset the session first")
            previous = self.status
            if previous == "ready":
                self._begin_run()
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
        self.view.add(chunk)

    def _event(self, kind: str, **data: Any) -> None:
        self.record.events.append({"t": float(self.plant.t), "kind": kind, **data})

    def _finish(self, status: str) -> None:
        self.status = status  # type: ignore[assignment]
        trace = self.plant.finish(self.scenario, self.record.samples(), status)
        self.message = self.plant.end_message(status)
        result = self._result(trace)
        self.results.append(result)
        events = list(self.record.events)
        if result.get("test"):  # the verdict goes with the stored run (GET /runs/{id} shows it)
            events.append({"t": float(self.t), "kind": "check", "name": self.test_name, **result["test"]})
        if self.store is not None and self.writer is not None and not self._save_inline:
            self.writer.submit(lambda: self._save(trace, events, result))
        else:
            self._save(trace, events, result)

    def _save(self, trace: Trace, events: list[dict[str, Any]], result: dict[str, Any]) -> None:
        """Store the finished run (its id goes into ``result``), then tell the on_finish callbacks."""
        run_id, problem = None, ""
        if self.store is not None and trace.t.size:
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
            try:
                cb(self, result)
            except Exception:
                log.exception("on_finish callback failed")

    def _result(self, trace: Trace, check: bool = True) -> dict[str, Any]:
        metrics = ({a: axis_metrics(trace.t, trace.position[:, i], trace.reference[:, i]) for i, a in enumerate(trace.axes)}
                   if trace.t.size >= 2 else {})
        result: dict[str, Any] = {
            "name": self.test_name or self.scenario.name, "status": self.status, "t_fail": trace.t_fail,
            "controller": self.scenario.controller.kind,
            "gains": {a: g.model_dump() for a, g in self.scenario.controller.gains.items()},
            "metrics": metrics, "run_id": None, **self.plant.result_extra(),
            "lab_step": self._run_lab_step, "setup": run_config(self.scenario, self.test_name),
        }
        if self.scenario.controller.kind == "custom":
            result["law"] = self.scenario.controller.law  # which law the student ran (the class view shows it)
            if trace.t.size >= 2:  # how far its torque is from the built-in laws' on the run's states (lab 5)
                from sim.custom_law.agreement import law_agreement

                result["law_agreement"] = law_agreement(self.scenario, trace)
        if self.test_name and check:
            from experiments.validation import get_test

            checks, numbers = get_test(self.test_name).check(trace, self.plant.params)  # type: ignore[attr-defined]
            result["test"] = {"passed": trace.status == "finished" and all(c.passed for c in checks),
                              "numbers": numbers, "checks": [c.as_dict() for c in checks]}
        return result

    def start_test(self, name: str) -> None:
        """Load one of the thesis's validation tests and run it live."""
        from experiments.validation import get_test

        if not self.policy.model_checks:
            self.policy.refuse("model_checks")
        try:
            test = get_test(name)
        except KeyError as exc:
            raise SessionError(str(exc).strip("'\"")) from None
        with self.lock:
            student = self._student if self.test_name is not None else self.scenario
            self.load(test.scenario(), test_name=name)
            self._student = student
            self.run()

    def set_base_model(self, name: str) -> None:
        """Base dynamics of the session's next run: ``no_slip`` (the thesis's unicycle) or ``slip`` (the
        skid-steer with lateral tyre sliding; the controllers keep the no-slip model). Before a run it
        applies at once; during or after one, from the next Reset; with a check loaded, to the
        configuration Reset brings back (the check keeps its own)."""
        if not self.policy.base_models:
            self.policy.refuse("base_model")
        if name not in BASE_MODELS:
            raise SessionError(f"base_model: must be one of {', '.join(BASE_MODELS)}, not {name!r}")
        with self.lock:
            target = self._student if self.test_name is not None and self._student is not None else self.scenario
            if name == "slip" and target.model == "arm":
                raise SessionError("base_model: 'slip' needs a model with a base (base or mobile_manipulator), not 'arm'")
            changed = Scenario.model_validate({**target.model_dump(), "base_model": name})
            if target is self._student:
                self._student = changed
                self.message = "base model set for your configuration: Reset unloads the check and uses it"
            else:
                self.scenario = changed
                if self.status == "ready" and self.t == 0.0:
                    self._restart()
                else:
                    self.message = f"base model '{name}' applies from the next run: Reset to start it"
            self._event("base_model", base_model=name)
            self._touch(refresh_views=True)

    @property
    def base_model(self) -> str:
        """The base dynamics of the current configuration (``no_slip`` or ``slip``)."""
        scenario, name = self._base_model
        if scenario is not self.scenario:
            scenario, name = self._base_model = (self.scenario, base_model_of(self.scenario))
        return name

    # ----- views --------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """Everything a view shows, as plain numbers (SI, radians); on the robots also ``hardware``:
        holder, fault, loop."""
        with self.lock:
            nv = len(self.axes)
            last = self.view.last
            if last is not None:
                y = last["y"]
                pos, vel, ref = y[:nv], y[nv : 2 * nv], last["r"]
                xy = y[2 * nv : 2 * nv + 2] if y.shape[0] > 2 * nv else np.zeros(2)
                measured, actuator, force = last["pm"], last["u"], last["tau"]
            else:  # the robots before their first sample: where the scenario starts
                init = self.scenario.initial.positions
                pos = np.array([init.get(a, 0.0) for a in self.axes])
                vel, ref = np.zeros(nv), pos.copy()
                xy = np.array([self.scenario.initial.x, self.scenario.initial.y])
                measured, actuator, force = pos, np.zeros(len(ACTUATORS[self.scenario.model])), np.zeros(nv)
            t = self.t
            active = [d.model_dump() for d in self.plant.disturbances if d.t0 <= t < d.t1]
            return {
                "id": self.id, "status": self.status, "t": t, "duration": self.scenario.timing.duration,
                "model": self.scenario.model, "axes": list(self.axes), "speed": self.speed, "lag": self.lag,
                "throttled": self.throttled,
                "position": np.asarray(pos).tolist(), "velocity": np.asarray(vel).tolist(),
                "reference": np.asarray(ref).tolist(), "base_xy": np.asarray(xy).tolist(),
                "measured": np.asarray(measured).tolist(), "actuator": np.asarray(actuator).tolist(),
                "generalized_force": np.asarray(force).tolist(), "itae": self.view.itae.tolist(),
                "active_disturbances": active, "test": self.test_name,
                "controller": self.scenario.controller.kind, "base_model": self.base_model,
                "version": self.version, "message": self.message,
                **_torques(last, actuator),
                "trail": list(self.view.trail), **self.plant.snapshot_extra(self.status, self.scenario),
            }

    def plot_window(self) -> np.ndarray:
        """Rolling window (rows: t, positions, references, errors, running ITAE)."""
        with self.lock:
            return self.view.plot.window()

    def current_trace(self) -> Trace:
        """The run so far (or, on the robots, the last run) as a Trace (for downloads)."""
        with self.lock:
            return self.plant.current_trace(self.scenario, self.record.samples(), self.status)

    def stability(self) -> dict[str, Any]:
        """Will the plant's loop hold the current gains? On the simulator
        :func:`sim.stability.discrete_loop_stability` linearised at the current configuration (not
        applicable to continuous control or no controller); on the robots
        :func:`~sim.plants.robot_gains.hardware_loop_radius`."""
        with self.lock:
            return self.plant.stability(self.scenario, self.status)


def _torques(last: dict[str, np.ndarray] | None, applied: np.ndarray) -> dict[str, list[Any]]:
    """What the controller commanded of each actuator, what it applied (N*m) and whether it saturated;
    empty where the plant does not report commanded torques (the robots)."""
    if last is None or "uc" not in last:
        return {"actuator_commanded": []}
    commanded = np.asarray(last["uc"], dtype=float)
    applied = np.asarray(applied, dtype=float)
    return {"actuator_commanded": commanded.tolist(), "applied_torque": applied.tolist(),
            "saturated": (np.abs(commanded) > np.abs(applied) * (1.0 + 1e-9) + 1e-12).tolist()}

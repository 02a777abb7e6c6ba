"""RobotLoop: a Scenario's controller run on the Katana and the Pioneer.

The same Scenario that drives the simulator drives the robots: references,
controller kind and gains, duration. A fixed-rate loop in its own thread
(default 25 Hz) per period: reads the arm once (``read_joint_angles``, one
``N 3 0``) and the base's latest SIP, computes the control law, sends one
command per robot, and records a sample in the simulator's trace layout
(:class:`sim.trace.Trace`, so :mod:`sim.metrics` applies unchanged).

Measured state: arm joint rates by the discrete derivative of the measured
angles; base heading (unwrapped) and path length ``s`` (sum of odometry
steps projected on the heading) from the SIP, its (v, omega) as the SIP
reports them (thesis 4.1.1.2). Positions are relative to where the run
starts, offset by the scenario's initial positions.

The control law is the simulator's: :func:`sim.kernel.control_call.control_once` runs the kernel's
law (built-in or a custom law, :mod:`sim.custom_law`) on the measured state, with the controller arrays
of :func:`sim.build.controller_arrays`, so the robots and the simulator command the same torque for the
same state. Neither robot takes torque, so the law's output becomes what they take:

* **CTP and custom laws** (thesis 4.1.1.2): the applied generalized forces
  ``B sat(u)`` of the law (``ctp_decoupled``: arm and base models, as on
  the thesis's hardware; ``ctp_wholebody`` and custom laws: the
  mobile-manipulator model), then the nominal model's forward dynamics
  ``a = FD(q, v, u)`` (the same split), integrated once into the base's
  (v, omega) command and twice into the arm's position target.
* **PD** as on the thesis's hardware (figs. 4.5/4.6, the outer loop of the
  nested servo of fig. 2.2): the law's output ``w = Kp e + Kd de`` is a
  velocity setpoint per axis (Kp in 1/s, Kd dimensionless): sent as
  (v, omega) to the base, integrated once into the arm's position target.
  The robots' own servos (Katana PD, Pioneer speed loop) close the inner
  loops and carry gravity.

Position targets are kept within ``target_lead`` of the measured angles and
inside the joint ranges; every command is clipped to :class:`SafetyLimits`.
Faults (a :class:`~robot.hardware.errors.HardwareError` such as
LinkLostError, a measured joint out of range, the loop late by
``late_periods`` periods, seen by a watchdog thread) stop the base, freeze
the arm, mark the backend ``faulted`` and keep the trace so far; the
Pioneer's reader thread reports a lost link at once, between periods.
:meth:`RobotLoop.estop` does the same from any thread at once.

Time comes from a :class:`~robot.hardware.clock.Clock` (the drivers' by
default: real time, or a :class:`~robot.hardware.clock.SimClock` behind
``sim://`` links, where the loop, the watchdog and the emulators share one
simulated time and the limits above hold exactly whatever the machine does).
"""

from __future__ import annotations

import contextlib
import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from robot.hardware import arcos
from robot.hardware.angles import wrap_angle
from robot.hardware.clock import REAL_CLOCK, Clock
from robot.hardware.errors import HardwareError, LinkLostError
from robot.hardware.katana import KatanaDriver
from robot.hardware.pioneer import PioneerDriver
from robot.hardware.safety import Fault, HardwareLock, SafetyLimits
from robot.model import load_model
from robot.model.axes import ACTUATORS, AXES
from robot.params import load_params
from sim.build import controller_arrays, encode_reference, model_and_tree
from sim.custom_law.compiler import compile_law
from sim.kernel.control_call import ControlSignals, control_once
from sim.kernel.signals import reference_axis
from sim.scenario import ControllerSpec, DisturbanceSpec, ReferenceSpec, Scenario, SensorSpec
from sim.simulation import trace_from_samples
from sim.trace import Trace


@dataclass(frozen=True)
class LoopConfig:
    """How the loop runs and how the robots are set up at connect."""

    rate_hz: float = 25.0
    arm_speed_counts: int | None = 180
    """Katana speed limit, counts per 10 ms (ROS driver's value); None: the KNI configuration
    file's per motor (:func:`robot.hardware.katana_protocol.katana300_6m180`), as KNI's init sets it"""
    arm_accel_counts: int | None = 2
    """Katana acceleration limit, counts per (10 ms)^2; None: the KNI configuration file's"""
    base_accel: float | None = 1.0
    """Pioneer SETA (both ways), m/s^2; None: leave the robot's FLASH values"""
    base_rot_accel: float | None = math.radians(300.0)
    """Pioneer SETRA (both ways), rad/s^2; None: leave the robot's FLASH values"""
    target_lead: float = 0.35
    """largest arm target - measured angle, rad"""


THESIS_LOOP = LoopConfig(arm_speed_counts=None, arm_accel_counts=None, base_accel=None, base_rot_accel=None)
"""The robots as the thesis drove them through KNI and ARIA (ch. 4): the Katana moves to each position
target along its own trapezoidal profile at the KNI configuration file's limits (30 counts/10 ms on
motor 1, 25 on motors 2-3, 1 count/(10 ms)^2: 0.37, 0.17, 0.19 rad/s and 1.2, 0.66, 0.77 rad/s^2), the
Pioneer ramps VEL/RVEL at its own accelerations (:data:`robot.hardware.arcos.DEFAULT_TRANS_ACCEL`,
:data:`~robot.hardware.arcos.DEFAULT_ROT_ACCEL`: 300 mm/s^2, 100 deg/s^2)."""


WHOLE_BODY_KINDS = ("ctp_wholebody", "ctp_wholebody_saturation", "custom")
"""Controller kinds whose law uses the whole robot's model (the forward dynamics then too)."""


class _ForwardModels:
    """The nominal forward-dynamics models of one scenario, split as the controller's models are.

    ``parts``: (axis slice, kind, model); kind is ``arm``, ``base`` or ``mm`` (the whole robot).
    """

    def __init__(self, scenario: Scenario, spec: ControllerSpec) -> None:
        nominal = load_params(scenario.params or None)
        if scenario.model == "mobile_manipulator" and spec.kind not in WHOLE_BODY_KINDS:
            layout = [(slice(0, 2), "base"), (slice(2, 5), "arm")]
        else:
            n = len(AXES[scenario.model])
            layout = [(slice(0, n), {"mobile_manipulator": "mm"}.get(scenario.model, scenario.model))]
        names = {"arm": "arm", "base": "base", "mm": "mobile_manipulator"}
        self.parts = [(sl, kind, load_model(names[kind], nominal)) for sl, kind in layout]


def _model_q(kind: str, p: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Model configuration of one part from the axis positions (s, phi, th1..) and the base position."""
    if kind == "arm":
        return p[-3:].copy()
    if kind == "base":
        return np.array([xy[0], xy[1], p[1]])
    return np.concatenate((xy, p[1:2], p[2:5]))


class RobotLoop:
    """Runs a Scenario's controller on the robots; exposes the simulator-like surface a session drives.

    Args:
        scenario: what to run (model ``arm`` needs ``arm``, ``base`` needs ``base``, the mobile
            manipulator both). Disturbances are ignored; sensors are the robots' own.
        arm, base: drivers (connected by :meth:`connect` if not yet).
        config: loop rate and robot set-up.
        limits: safety limits.
        lock: the hardware lock; :meth:`start` claims it for ``holder``.
        holder: id of whoever drives the robots through this backend.
        clock: the loop's time (default: the drivers' clock).
    """

    def __init__(self, scenario: Scenario, *, arm: KatanaDriver | None = None, base: PioneerDriver | None = None,
                 config: LoopConfig | None = None, limits: SafetyLimits | None = None, lock: HardwareLock | None = None,
                 holder: str = "backend", clock: Clock | None = None) -> None:
        self.arm, self.base = arm, base
        self.clock: Clock = clock or getattr(arm, "clock", None) or getattr(base, "clock", None) or REAL_CLOCK
        self.config = config or LoopConfig()
        self.limits = limits or SafetyLimits()
        self.lock = lock or HardwareLock()
        self.holder = holder
        self.dt = 1.0 / self.config.rate_hz
        self._io = self.clock.rlock()
        self._state = self.clock.rlock()
        self._fault_lock = threading.Lock()
        self._stop = self.clock.event()
        self._thread: threading.Thread | None = None
        self._watchdog: threading.Thread | None = None
        self.fault: Fault | None = None
        self.status = "ready"
        self.disturbances: list[DisturbanceSpec] = []
        self.load(scenario)

    # ----- configuration (simulator-like surface) ---------------------------
    def load(self, scenario: Scenario) -> None:
        """New scenario; resets the record (not while running)."""
        if self.running:
            raise RuntimeError("stop the run before loading another scenario")
        model = scenario.model
        if model in ("arm", "mobile_manipulator") and self.arm is None:
            raise ValueError(f"model {model!r} needs the Katana")
        if model in ("base", "mobile_manipulator") and self.base is None:
            raise ValueError(f"model {model!r} needs the Pioneer")
        self.scenario = scenario
        self.axes = AXES[model]
        self.actuators = ACTUATORS[model]
        self.params = load_params(scenario.params or None)
        self.model = load_model(model, self.params)
        self.set_controller(scenario.controller)
        self._reset_record()

    def _reset_record(self) -> None:
        with self._state:
            self.samples: list[tuple[np.ndarray, ...]] = []
            self.t = 0.0
            self.t_fail: float | None = None
            self.step_index = 0
            self.fault = None
            self.status = "ready"
            self.overruns = 0
            self.periods: list[float] = []
            self._refs: list[tuple[int, np.ndarray]] | None = None

    def set_controller(self, spec: ControllerSpec) -> None:
        """Controller kind, gains and model from the next period on (a custom law is compiled here)."""
        law = compile_law(str(spec.law), len(self.axes)) if spec.kind == "custom" else None
        _, plant = model_and_tree(self.scenario.model, self.scenario.params)
        ctrl = controller_arrays(self.scenario, plant, spec)
        models = _ForwardModels(self.scenario, spec)
        with self._state:
            self.controller_spec = spec
            self.law = law
            self._ctrl = ctrl
            self._ctrl_tuple = ctrl.as_tuple()
            self._ws = ctrl.workspaces()
            self._signals = ControlSignals(len(self.axes), len(self.actuators))
            self.kp, self.kd = ctrl.kp, ctrl.kd  # the arrays the law reads: set_gains changes them in place
            self._models = models

    def set_gains(self, axis: str, kp: float, kd: float) -> None:
        """One axis's gains, from the next period on."""
        with self._state:
            i = self.axes.index(axis)
            self.kp[i], self.kd[i] = kp, kd

    def set_reference(self, axis: str, spec: ReferenceSpec) -> None:
        """Replace one axis's reference (run times, s)."""
        with self._state:
            self.scenario = self.scenario.model_copy(update={"reference": {**self.scenario.reference, axis: spec}})
            if self._refs is not None:
                i = self.axes.index(axis)
                start = self._last_p[i] if self._last_p is not None else 0.0
                self._refs[i] = encode_reference(spec, float(start))

    def set_sensor(self, spec: SensorSpec) -> None:
        """The robots' sensors are what they are: recorded in the scenario only."""
        self.scenario = self.scenario.model_copy(update={"sensor": spec})

    def set_disturbances(self, specs: list[DisturbanceSpec]) -> None:
        """Hardware takes no simulated disturbances: refused."""
        if specs:
            raise ValueError("disturbances cannot be applied to the real robots")

    # ----- connection ---------------------------------------------------------
    def connect(self) -> None:
        """Connect the drivers (if needed), switch the arm on at its pose, set limits, enable the base."""
        cfg = self.config
        with self._io:
            if self.arm is not None:
                if self.arm.info is None:
                    self.arm.connect()
                self.arm.motors_on([jm.motor for jm in self.arm.joint_map])
                for jm in self.arm.joint_map:  # None: the configuration file's values, as KNI's init sends them
                    motor = self.arm.config(jm.motor)
                    self.arm.set_speed_limit(jm.motor, cfg.arm_speed_counts or motor.speed_limit)
                    self.arm.set_accel_limit(jm.motor, cfg.arm_accel_counts or motor.accel_limit)
            if self.base is not None:
                if not self.base.connected:
                    self.base.connect()
                if cfg.base_accel is not None or cfg.base_rot_accel is not None:
                    self.base.set_accelerations(cfg.base_accel, cfg.base_accel, cfg.base_rot_accel, cfg.base_rot_accel)
                self.base.enable_motors(True)
                self.base.wait_for_state(timeout=1.0)

    def close(self) -> None:
        """Stop the loop, stop the robots and close the drivers."""
        self.stop()
        with self._io:
            for d in (self.arm, self.base):
                if d is not None:
                    with contextlib.suppress(Exception):
                        d.close()

    # ----- running -------------------------------------------------------------
    @property
    def running(self) -> bool:
        t = self._thread
        return t is not None and t.is_alive()

    def start(self, duration: float | None = None) -> None:
        """Start a run from the robots' current state (claims the hardware lock)."""
        if self.running:
            raise RuntimeError("already running")
        self.lock.claim(self.holder)
        self._reset_record()
        self._duration = self.scenario.timing.duration if duration is None else duration
        self._stop.clear()
        self._estop = False
        self._init_run()
        self.status = "running"
        self._beat = self.clock.now()
        if self.base is not None:
            self.base.on_link_lost = self._on_base_link_lost
        self._thread = self.clock.thread(self._loop, "mmlab-hw-loop")
        self._watchdog = self.clock.thread(self._watch, "mmlab-hw-watchdog")
        self._thread.start()
        self._watchdog.start()

    def run(self, duration: float | None = None) -> Trace:
        """Start, wait for the end, return the trace."""
        self.start(duration)
        self.wait()
        return self.trace()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the loop to end; True if it did."""
        t = self._thread
        if t is not None:
            t.join(timeout)
            if t.is_alive():
                return False
        w = self._watchdog
        if w is not None:
            w.join(1.0)
        return True

    def stop(self) -> None:
        """End the run now: base stopped, arm frozen (status ``stopped`` unless it already ended)."""
        self._stop.set()
        if self.running and threading.current_thread() is not self._thread:
            self._thread.join(2.0)  # type: ignore[union-attr]
        if self.status == "running":
            self.status = "stopped"

    def estop(self) -> None:
        """Emergency stop from any thread: ESTOP to the base and FREEZE to the arm right away
        (the status reads ``estopped`` before the commands go out, so no one sees the run end otherwise)."""
        self._estop = True
        with self._fault_lock:
            if self.fault is None:
                self.fault = Fault("estop", "emergency stop", self.t, at=self.clock.now())
            self.status = "estopped"
        self._stop.set()
        if self.base is not None:
            with contextlib.suppress(HardwareError):
                self.base.estop()
        self._freeze_arm()

    # ----- the loop -------------------------------------------------------------
    def _init_run(self) -> None:
        self._last_p: np.ndarray | None = None
        self._arm_prev: tuple[float, np.ndarray] | None = None
        self._odo: tuple[float, float, float] | None = None
        self._origin: tuple[float, float, float] | None = None
        self._s = self._phi = 0.0
        self._xy = np.array([self.scenario.initial.x, self.scenario.initial.y])
        self._arm_cmd = np.zeros(3)
        self._arm_cmd_v = np.zeros(3)
        self._base_cmd = np.zeros(2)
        self._last_q_arm: np.ndarray | None = None
        self._arm_amax = self._arm_vmax = np.full(3, np.inf)
        if self.arm is not None:
            cfg = self.config
            motors = [self.arm.config(jm.motor) for jm in self.arm.joint_map]
            self._arm_amax = np.array([0.8 * m.counts_to_accel(cfg.arm_accel_counts or m.accel_limit) for m in motors])
            self._arm_vmax = np.array([0.9 * m.counts_to_speed(cfg.arm_speed_counts or m.speed_limit) for m in motors])
        self._t0 = self.clock.now()
        p, _v = self._measure(0.0)
        self._refs = [encode_reference(self.scenario.reference.get(a), float(p[i])) for i, a in enumerate(self.axes)]
        if self._last_q_arm is not None:
            self._arm_cmd = self._last_q_arm.copy()
        r, rd, rdd = self._reference(0.0)  # warm up (compiled reference, models) before the clock runs
        self._control(0.0, p, _v, r, rd, rdd)

    def _measure(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        init = self.scenario.initial.positions
        p = np.zeros(len(self.axes))
        v = np.zeros(len(self.axes))
        if self.base is not None and "base_linear" in self.axes:
            self.base.check_link()
            st = self.base.state
            if st is None:
                raise LinkLostError("no SIP from the Pioneer")
            if self._origin is None:
                self._origin = (st.x, st.y, st.theta)
                self._odo = (st.x, st.y, st.theta)
            ox, oy, oth = self._odo  # type: ignore[misc]
            if (st.x, st.y, st.theta) != (ox, oy, oth):
                dth = wrap_angle(st.theta - oth)
                mid = oth + 0.5 * dth
                ds = (st.x - ox) * math.cos(mid) + (st.y - oy) * math.sin(mid)
                self._s += ds
                self._phi += dth
                heading0 = init.get("base_angular", 0.0) - self._origin[2]
                c, s_ = math.cos(heading0), math.sin(heading0)
                dx, dy = st.x - ox, st.y - oy
                self._xy = self._xy + np.array([c * dx - s_ * dy, s_ * dx + c * dy])
                self._odo = (st.x, st.y, st.theta)
            i, j = self.axes.index("base_linear"), self.axes.index("base_angular")
            p[i] = init.get("base_linear", 0.0) + self._s
            p[j] = init.get("base_angular", 0.0) + self._phi
            v[i], v[j] = st.v, st.omega
        if self.arm is not None and "waist" in self.axes:
            with self._io:
                q = self.arm.read_joint_angles()
            now = self.clock.now()
            k = self.axes.index("waist")
            p[k:k + 3] = q
            if self._arm_prev is not None and now > self._arm_prev[0]:
                v[k:k + 3] = (q - self._arm_prev[1]) / (now - self._arm_prev[0])
            self._arm_prev = (now, q.copy())
            self._last_q_arm = q.copy()
            msg = self.limits.joint_violation(q)
            if msg is not None:
                raise _JointLimitError(msg)
        self._last_p = p
        return p, v

    def _reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = len(self.axes)
        r, rd, rdd = np.zeros(n), np.zeros(n), np.zeros(n)
        for i, (kind, row) in enumerate(self._refs or []):
            r[i], rd[i], rdd[i] = reference_axis(kind, row, t)
        return r, rd, rdd

    def _control(self, t: float, p: np.ndarray, v: np.ndarray, r: np.ndarray, rd: np.ndarray,
                 rdd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(controller output per axis, actuator torques, commanded acceleration or velocity per axis)
        at run time ``t`` (s): the kernel's law, then what the robots take (module docstring)."""
        law = self.law
        tau_app, u, uc, ok = control_once(self._ctrl_tuple, self._ws, self._signals, t, p, v, r, rd, rdd,
                                          law.function if law is not None else None,
                                          law.needs if law is not None else 0)
        if not ok:
            raise _LawError(f"the control law gave a non-finite torque (NaN or inf) at t = {t:.6g} s")
        locked = np.array([a in self.scenario.locked for a in self.axes])
        if self.controller_spec.kind == "pd":  # the law's own output, before the actuator mapping
            w = self._ctrl.B @ (uc - self._ctrl.u_open)
            w[locked] = 0.0
            return w, np.zeros(len(self.actuators)), w
        acc = np.zeros(len(self.axes))
        for sl, part, fd in self._models.parts:
            u_part = np.linalg.solve(fd.input_matrix(), tau_app[sl])
            acc[sl] = fd.forward_dynamics(_model_q(part, p, self._xy), v[sl], u_part)
        acc[locked] = 0.0
        return tau_app, u, acc

    def _command(self, p: np.ndarray, v: np.ndarray, out: np.ndarray, dt: float) -> None:
        """Turn the control output into robot commands and send them.

        CTP accelerations are clipped to what the robots' own profiles can follow
        (Katana acceleration limit, Pioneer SETA/SETRA), so the integrators never
        run ahead of the servos.
        """
        pd = self.controller_spec.kind == "pd"
        lim = self.limits
        cfg = self.config
        if "base_linear" in self.axes and self.base is not None:
            i, j = self.axes.index("base_linear"), self.axes.index("base_angular")
            if pd:
                cmd = np.array([out[i], out[j]])
            else:
                a_max = np.array([cfg.base_accel or arcos.DEFAULT_TRANS_ACCEL, cfg.base_rot_accel or arcos.DEFAULT_ROT_ACCEL])
                cmd = self._base_cmd + dt * np.clip(np.array([out[i], out[j]]), -a_max, a_max)
            self._base_cmd = np.array(lim.clip_base(float(cmd[0]), float(cmd[1])))
        if "waist" in self.axes and self.arm is not None:
            k = self.axes.index("waist")
            q_m = p[k:k + 3]
            if pd:
                self._arm_cmd_v = lim.clip_joint_rates(out[k:k + 3])
            else:
                acc = np.clip(out[k:k + 3], -self._arm_amax, self._arm_amax)
                self._arm_cmd_v = lim.clip_joint_rates(self._arm_cmd_v + dt * acc)
            self._arm_cmd_v = np.clip(self._arm_cmd_v, -self._arm_vmax, self._arm_vmax)
            lead = cfg.target_lead
            q_cmd = self._arm_cmd + dt * self._arm_cmd_v
            leashed = np.abs(q_cmd - q_m) > lead
            self._arm_cmd_v[leashed] = v[k:k + 3][leashed]
            self._arm_cmd = lim.clip_joint_targets(np.clip(q_cmd, q_m - lead, q_m + lead))
        if self._stop.is_set():
            return
        if self.base is not None and "base_linear" in self.axes:
            self.base.set_velocity(float(self._base_cmd[0]), float(self._base_cmd[1]))
        if self.arm is not None and "waist" in self.axes:
            with self._io:
                if not self._stop.is_set():
                    self.arm.set_joint_targets([float(x) for x in self._arm_cmd])

    def _record(self, t: float, p: np.ndarray, v: np.ndarray, r: np.ndarray, rd: np.ndarray,
                out: np.ndarray, u: np.ndarray) -> None:
        y = np.concatenate((p, v, self._xy)) if "base_linear" in self.axes else np.concatenate((p, v))
        with self._state:
            self.samples.append((np.array([t]), y, r, rd, p.copy(), out.copy(), u.copy()))
            self.t = t
            self.step_index = len(self.samples) - 1

    def _loop(self) -> None:
        period = self.dt
        k = 0
        last = None
        try:
            while not self._stop.is_set():
                now = self.clock.now()
                t = now - self._t0
                if t > self._duration + 1e-9:
                    break
                p, v = self._measure(t)
                with self._state:
                    r, rd, rdd = self._reference(t)
                    out, u, acc = self._control(t, p, v, r, rd, rdd)
                step = period if last is None else min(now - last, 3 * period)
                last = now
                self._command(p, v, acc if self.controller_spec.kind != "pd" else out, step)
                self._record(t, p, v, r, rd, out, u)
                self._beat = self.clock.now()
                self.periods.append(self._beat - now)
                k += 1
                target = self._t0 + k * period
                wait = target - self.clock.now()
                if wait < 0:
                    skipped = math.floor(-wait / period) + 1
                    self.overruns += 1
                    k += skipped - 1
                    wait = self._t0 + k * period - self.clock.now()
                if wait > 0:
                    self._stop.wait(wait)
        except _JointLimitError as exc:
            self._fail("joint_limit", str(exc))
            return
        except _LawError as exc:
            self._fail("law", str(exc))
            return
        except HardwareError as exc:
            self._fail("link_lost" if isinstance(exc, LinkLostError) else "error", str(exc))
            return
        except Exception as exc:  # keep the robots safe whatever broke
            self._fail("error", f"{type(exc).__name__}: {exc}")
            return
        if not self._estop and self.fault is None:  # a fault or an e-stop halted the robots already
            self._halt()
            with self._state:
                if self.status == "running":
                    self.status = "finished" if not self._stop.is_set() else "stopped"

    def _watch(self) -> None:
        limit = self.limits.late_periods * self.dt
        while self.running and not self._stop.is_set():
            if self.clock.now() - self._beat > limit:
                self._fail("watchdog", f"control loop more than {self.limits.late_periods} periods late")
                return
            self._stop.wait(0.5 * self.dt)

    def _on_base_link_lost(self, error: LinkLostError) -> None:
        """The Pioneer's reader thread saw the link go: fault now, not at the next period."""
        if self.running and not self._stop.is_set():
            self._fail("link_lost", str(error))

    def _fail(self, kind: str, message: str) -> None:
        with self._fault_lock:  # never the loop's locks: the watchdog must not wait for a stalled loop
            if self.fault is not None:
                return
            self.fault = Fault(kind, message, self.t, at=self.clock.now())
            self.t_fail = self.t
            self.status = "faulted"
        self._stop.set()
        self._halt()

    def _halt(self) -> None:
        """Stop the base and freeze the arm (each robot independently; errors swallowed)."""
        if self.base is not None:
            with contextlib.suppress(HardwareError):
                self.base.stop()
        self._freeze_arm()

    def _freeze_arm(self) -> None:
        arm = self.arm
        if arm is None:
            return
        if not self._io.acquire(timeout=0.5):
            return
        try:
            q = self._last_q_arm
            for i, jm in enumerate(arm.joint_map):
                try:
                    counts = None
                    if q is not None:
                        lo, hi = arm.config(jm.motor).encoder_range
                        counts = min(max(arm.config(jm.motor).angle_to_encoder(jm.to_kni(float(q[i]))), lo), hi)
                    arm.freeze_motor(jm.motor, counts)
                except HardwareError:
                    if arm.link_error is not None:
                        return
        finally:
            self._io.release()

    # ----- results ------------------------------------------------------------------
    def chunk(self, start: int = 0) -> dict[str, np.ndarray]:
        """Samples ``start``.. in the kernel's chunk layout (t, y, r, rd, pm, tau, u)."""
        with self._state:
            rows = self.samples[start:]
        keys = ("t", "y", "r", "rd", "pm", "tau", "u")
        if not rows:
            n, nu = len(self.axes), len(self.actuators)
            ny = 2 * n + (2 if "base_linear" in self.axes else 0)
            shapes = {"t": (0,), "y": (0, ny), "r": (0, n), "rd": (0, n), "pm": (0, n), "tau": (0, n), "u": (0, nu)}
            return {k: np.zeros(shapes[k]) for k in keys}
        out = {k: np.array([row[i] for row in rows]) for i, k in enumerate(keys)}
        out["t"] = out["t"].ravel()
        return out

    def trace(self) -> Trace:
        """The run so far (or the whole run) as a Trace."""
        status = {"running": "running", "finished": "finished"}.get(self.status, self.status)
        trace = trace_from_samples(self.scenario, self.chunk(), status, self.t_fail, 0.0)
        trace.info = {"backend": "hardware", **self.loop_stats()}
        if self.fault is not None:
            trace.info["fault"] = {"kind": self.fault.kind, "message": self.fault.message, "t": self.fault.t}
        return trace

    def loop_stats(self) -> dict[str, Any]:
        """Achieved rate, busy time per period and overruns."""
        with self._state:
            t = [s[0][0] for s in self.samples]
            busy = list(self.periods)
        rate = (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else 0.0
        return {"rate_hz": rate, "target_rate_hz": self.config.rate_hz, "samples": len(t),
                "busy_mean_s": float(np.mean(busy)) if busy else 0.0,
                "busy_max_s": float(np.max(busy)) if busy else 0.0, "overruns": self.overruns}


class _JointLimitError(HardwareError):
    """A measured joint left its range."""


class _LawError(RuntimeError):
    """The control law gave a non-finite torque."""

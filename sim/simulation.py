"""Run a Scenario: the one entry point from specification to Trace.

:class:`Simulation` keeps the compiled state of one run so it can also be
advanced in chunks (the live console) with gains, references and
disturbances changed between chunks; :func:`run_scenario` runs a scenario to
the end.
"""

from __future__ import annotations

import time

import numpy as np

from robot.model.axes import ACTUATORS, AXES
from sim.build import (
    controller_arrays,
    encode_disturbances,
    encode_references,
    initial_state,
    plant_model_and_tree,
    plant_substeps,
    sensor_memory,
    sensor_setup,
    snap_reference_times,
    snap_to_grid,
)
from sim.kernel import readiness
from sim.kernel.continuous import simulate_continuous
from sim.kernel.discrete_loop import simulate_discrete
from sim.kernel.dynamics import workspace
from sim.kernel.radau_loop import simulate_continuous_radau
from sim.kernel.samples import STATUS_DIVERGED, STATUS_LAW, STATUS_OK, STATUS_STEP_CAP
from sim.kernel.tree import with_locked_axes
from sim.radau import FINE_SUBSTEPS, GRADING, NEWTON_MAX_ITER, NEWTON_TOL, RADAU_A, RADAU_C, graded_periods
from sim.scenario import ControllerSpec, DisturbanceSpec, ReferenceSpec, Scenario, SensorSpec
from sim.trace import Trace

P_MAX = 1.0e4
"""Runaway bound on |position| (m or rad)."""
V_MAX = 1.0e4
"""Runaway bound on |velocity| (m/s or rad/s)."""

NOISE_BLOCK = 4096

STATUS_NAMES = {STATUS_OK: "finished", STATUS_DIVERGED: "diverged", 2: "diverged", STATUS_LAW: "diverged"}
"""A custom law's non-finite torque ends the run as ``diverged`` too, with :attr:`Simulation.failure` saying why."""


class Simulation:
    """The compiled, advanceable state of one scenario."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.axes = AXES[scenario.model]
        self.actuators = ACTUATORS[scenario.model]
        self.model, self.plant = plant_model_and_tree(scenario)
        self.params = self.model.params
        self.wsp = workspace(self.plant.nb, self.plant.nv)
        locked = [a in scenario.locked for a in self.axes]
        self._locked_mask = np.array(locked, dtype=bool)
        locked_plant = locked + [False] * (self.plant.nv - len(locked))  # the slip base's v_lat is never locked
        self._plant = with_locked_axes(self.plant.packed, np.array(locked_plant)) if any(locked) else self.plant.packed
        self.y = initial_state(scenario)
        self.substeps = plant_substeps(scenario)
        """RK4 sub-steps per period of the discrete loop (more than asked where spinning wheels need them)."""
        self.t = 0.0
        self.step_index = 0
        self.dt = scenario.timing.dt
        self.set_controller(scenario.controller)
        self.ref_kinds, self.ref_params = encode_references(scenario, self.y[: len(self.axes)])
        self._snap_references()
        self.set_disturbances(scenario.disturbances)
        self.sensor_mode, self.quantum = sensor_setup(scenario, self.params)
        self._noise_blocks: dict[int, np.ndarray] = {}
        self._memory = sensor_memory(scenario, self.params)
        self._stats = np.zeros(3)
        self.status = "running"
        self.t_fail: float | None = None
        self.failure: str | None = None
        """Why the run stopped early, in words (None while running or when it finished)."""

    # ----- live changes -------------------------------------------------
    def set_controller(self, spec: ControllerSpec) -> None:
        """Replace the controller (kind, gains, model) from now on."""
        self.controller_spec = spec
        self.law = None
        if spec.kind == "custom":
            from sim.custom_law.compiler import compile_law

            self.law = compile_law(str(spec.law), len(self.axes))
        self.ctrl = controller_arrays(self.scenario, self.plant, spec)
        self._ctrl_tuple = self.ctrl.as_tuple()
        self._ws1, self._ws2 = self.ctrl.workspaces()

    def set_gains(self, axis: str, kp: float, kd: float) -> None:
        """Change one axis's gains in place (takes effect at the next control period)."""
        i = self.axes.index(axis)
        self.ctrl.kp[i] = kp
        self.ctrl.kd[i] = kd

    def set_reference(self, axis: str, spec: ReferenceSpec) -> None:
        """Replace one axis's reference (times are absolute run times)."""
        from sim.build import encode_reference

        i = self.axes.index(axis)
        self.ref_kinds[i], self.ref_params[i] = encode_reference(spec, float(self.y[i]))
        self._snap_references()

    def _snap_references(self) -> None:
        snap_reference_times(self.ref_kinds, self.ref_params, self.dt)

    def set_sensor(self, spec: SensorSpec) -> None:
        """Replace the sensor model from the next sample on."""
        self.scenario = self.scenario.model_copy(update={"sensor": spec})
        self.sensor_mode, self.quantum = sensor_setup(self.scenario, self.params)
        held = 1 + 2 * len(self.axes)  # keep what the sensor holds, take the new reading's settings
        self._memory[held:] = sensor_memory(self.scenario, self.params)[held:]
        self._noise_blocks.clear()

    def set_disturbances(self, specs: list[DisturbanceSpec]) -> None:
        """Replace the list of disturbance pulses (absolute times)."""
        self.disturbances = list(specs)
        self._dist = encode_disturbances(self.model, self.scenario.model, self.disturbances)
        self._dist[:, 2:4] = snap_to_grid(self._dist[:, 2:4], self.dt)

    # ----- running ------------------------------------------------------
    def _noise_rows(self, start: int, rows: int) -> np.ndarray:
        """Noise counts of samples start..start+rows-1 (continuous mode: one more, see kernel).

        Drawn in blocks of ``NOISE_BLOCK`` samples, each from its own stream
        seeded with (seed, block), so any chunking of a run sees the same noise.
        """
        nv = len(self.axes)
        if self.sensor_mode == 0 or self.scenario.sensor.noise_counts == 0:
            return np.zeros((rows, nv))
        out = np.empty((rows, nv))
        r = 0
        while r < rows:  # block by block (the same rows as one at a time, without a Python loop per sample)
            block, offset = divmod(start + r, NOISE_BLOCK)
            if block not in self._noise_blocks:
                if len(self._noise_blocks) > 8:
                    self._noise_blocks.clear()
                n = self.scenario.sensor.noise_counts
                rng = np.random.default_rng([self.scenario.sensor.seed, block])
                self._noise_blocks[block] = rng.integers(-n, n + 1, size=(NOISE_BLOCK, nv)).astype(float)
            take = min(rows - r, NOISE_BLOCK - offset)
            out[r : r + take] = self._noise_blocks[block][offset : offset + take]
            r += take
        if self._locked_mask.any():
            out[:, self._locked_mask] = 0.0  # a locked axis is not part of the system: measured exactly
        return out

    @property
    def entry_point(self) -> str:
        """The kernel entry point this simulation runs (a name of :mod:`sim.kernel.readiness`)."""
        timing = self.scenario.timing
        if timing.control == "discrete":
            return readiness.DISCRETE if self.law is None else readiness.DISCRETE_CUSTOM_LAW
        return readiness.CONTINUOUS_RADAU if timing.integrator == "radau" else readiness.CONTINUOUS_ROS2

    def advance(self, n_steps: int, max_steps: int = 0) -> dict[str, np.ndarray]:
        """Simulate ``n_steps`` periods from the current state.

        Returns the samples at t, t + dt, ..., t + n_steps dt (n_steps + 1
        rows; the first repeats the end of the previous chunk). Stops early
        when the run diverges (``self.status`` says so).

        ``max_steps`` (> 0) bounds the adaptive ``ros2`` integrator's steps in this call (the fixed-step
        integrators' work is set by the periods and substeps): when reached, the call returns the
        samples up to the last whole period and the simulation stays ``running`` from there
        (``step_index`` says how far it got; a later call resumes exactly where one call would be).
        """
        nv, nu = len(self.axes), len(self.actuators)
        rows = n_steps + 1
        T = np.zeros(rows)
        Y = np.zeros((rows, self.y.shape[0]))
        R = np.zeros((rows, nv))
        RD = np.zeros((rows, nv))
        PM = np.zeros((rows, nv))
        TAU = np.zeros((rows, nv))
        U = np.zeros((rows, nu))
        UC = np.zeros((rows, nu))
        timing = self.scenario.timing
        if self.status not in ("running",):
            raise RuntimeError(f"the simulation has {self.status}; reset it to run again")
        readiness.wait_until_ready(self.entry_point)
        if timing.control == "discrete":
            noise = self._noise_rows(self.step_index, rows)  # row k: sample step_index + k
            args = (self._plant, self.wsp, self._ctrl_tuple, self._ws1, self._ws2, self.ref_kinds,
                    self.ref_params, self.sensor_mode, self.quantum, noise, self._dist, self.y, self.t, self.dt,
                    n_steps, self.substeps, P_MAX, V_MAX, self._memory, T, Y, R, RD, PM, TAU, U, UC)
            if self.law is None:
                status, t_fail, written = simulate_discrete(None, 0, *args)
            else:
                from sim.kernel.law_loop import simulate_discrete_law

                status, t_fail, written = simulate_discrete_law(self.law.function, self.law.needs, *args)
        elif self.law is not None:
            raise RuntimeError("a custom law runs in the discrete loop (timing.control 'discrete')")
        else:
            if self.step_index == 0:  # row 0 repeats sample 0: no difference quotient before the start
                current = self._noise_rows(0, rows)
                noise = np.vstack((current[:1], current))
            else:
                noise = self._noise_rows(self.step_index - 1, rows + 1)
            if timing.integrator == "radau":
                status, t_fail, written = simulate_continuous_radau(
                    self._plant, self.wsp, self._ctrl_tuple, self._ws1, self._ws2, self.ref_kinds,
                    self.ref_params, self.sensor_mode, self.quantum, noise, self._dist, self.y, self.t, self.dt,
                    n_steps, timing.substeps,
                    graded_periods(self.ref_kinds, self.ref_params, self._dist, self.t, self.dt, n_steps), GRADING,
                    FINE_SUBSTEPS,
                    RADAU_A, RADAU_C, NEWTON_TOL, NEWTON_MAX_ITER, P_MAX, V_MAX,
                    T, Y, R, RD, PM, TAU, U, UC, self._stats,
                )
            else:
                status, t_fail, written = simulate_continuous(
                    self._plant, self.wsp, self._ctrl_tuple, self._ws1, self._ws2, self.ref_kinds,
                    self.ref_params, self.sensor_mode, self.quantum, noise, self._dist, self.y, self.t, self.dt,
                    n_steps, timing.rtol, timing.atol, 1e-14, max_steps, P_MAX, V_MAX, T, Y, R, RD, PM, TAU, U, UC,
                    self._stats,
                )
        written = int(written)
        if status == STATUS_LAW and n_steps == 0:  # a look at the first sample: the run ends when it steps
            status = STATUS_OK
        if status == STATUS_OK:
            self.y = Y[n_steps].copy()
            self.t = float(T[n_steps])
            self.step_index += n_steps
        elif status == STATUS_STEP_CAP:
            self.y = Y[written - 1].copy()
            self.t = float(T[written - 1])
            self.step_index += written - 1
        else:
            self.status = STATUS_NAMES[int(status)]
            self.t_fail = float(t_fail)
            self.failure = (f"the control law gave a non-finite torque (NaN or inf) at t = {self.t_fail:.6g} s"
                            if status == STATUS_LAW else f"the state diverged at t = {self.t_fail:.6g} s")
        sl = slice(0, written)
        return {"t": T[sl], "y": Y[sl], "r": R[sl], "rd": RD[sl], "pm": PM[sl], "tau": TAU[sl], "u": U[sl], "uc": UC[sl]}

    def run(self) -> Trace:
        """Run the scenario from the current state to its end."""
        start = time.perf_counter()
        remaining = self.scenario.timing.n_steps - self.step_index
        out = self.advance(remaining)
        if self.status == "running":
            self.status = "finished"
        wall = time.perf_counter() - start
        trace = trace_from_samples(self.scenario, out, self.status, self.t_fail, wall, self._stats)
        if self.failure is not None:
            trace.info["failure"] = self.failure
        return trace


def trace_from_samples(scenario: Scenario, out: dict[str, np.ndarray], status: str, t_fail: float | None,
                       wall: float, stats: np.ndarray | None = None) -> Trace:
    """Assemble a :class:`Trace` from kernel sample arrays."""
    axes = AXES[scenario.model]
    nv = len(axes)
    y = out["y"]
    xy = y[:, 2 * nv : 2 * nv + 2] if y.shape[1] > 2 * nv else np.zeros((y.shape[0], 2))
    info = {}
    if stats is not None and scenario.timing.control == "continuous":
        if scenario.timing.integrator == "radau":
            info = {"steps": int(stats[0]), "newton_iterations": int(stats[1]), "jacobians": int(stats[2])}
        else:
            info = {"accepted_steps": int(stats[1]), "rejected_steps": int(stats[2])}
    return Trace(
        scenario=scenario, axes=axes, actuators=ACTUATORS[scenario.model], t=out["t"], position=y[:, :nv],
        velocity=y[:, nv : 2 * nv], base_xy=xy, reference=out["r"], reference_velocity=out["rd"],
        measured=out["pm"], generalized_force=out["tau"], actuator=out["u"], status=status, t_fail=t_fail,
        wall_time=wall, info=info, commanded=out.get("uc"),
    )


def run_scenario(scenario: Scenario) -> Trace:
    """Run ``scenario`` from its initial state to the end; never raises on divergence.

    Parameters
    ----------
    scenario : Scenario
        What to run: robot, controller, references, sensors and timing.

    Returns
    -------
    Trace
        The sampled signals and the run's ``status`` (``"diverged"`` with ``t_fail`` in s when it blew up).
    """
    return Simulation(scenario).run()

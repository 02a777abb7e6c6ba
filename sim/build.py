"""Turn a :class:`~sim.scenario.Scenario` into the kernel's arrays.

Nothing here integrates anything: it loads the models (plant and the CTP's
own, possibly wrong, model), flattens them, and encodes references,
disturbances, sensors and the controller.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from robot.model import DynamicsModel, load_model, slip_model
from robot.model.axes import ACTUATORS, AXES, BODIES
from robot.params import RobotParams, load_params, scaled_params
from sim.kernel.control_law import CTRL_CTP, CTRL_CTP_SATURATION, CTRL_OPEN, CTRL_PD
from sim.kernel.dynamics import workspace
from sim.kernel.sensors import M_SETTINGS, SENSOR_ENCODER, SENSOR_IDEAL, SENSOR_POSITION_ONLY, SENSOR_ROBOT, SENSOR_SAMPLED
from sim.kernel.signals import (
    DIST_AXIS,
    DIST_BODY,
    DIST_COLUMNS,
    REF_EXPONENTIAL,
    REF_FOURIER,
    REF_HOLD,
    REF_MINJERK,
    REF_RAMP,
    REF_STEP,
    REF_WAYPOINTS,
)
from sim.kernel.slip import pack_slip_tree, slip_rate
from sim.kernel.tree import CompiledTree, compile_tree, pack_tree
from sim.scenario import MAX_SAMPLES, ControllerSpec, DisturbanceSpec, ReferenceSpec, Scenario

REF_COLUMNS = 1 + 2 * 64
ARM_AXES = ("waist", "shoulder", "elbow")


@lru_cache(maxsize=64)
def _model_cached(name: str, params_json: str, scale: float) -> tuple[DynamicsModel, CompiledTree]:
    params = load_params(json.loads(params_json))
    if scale != 1.0:
        params = scaled_params(params, scale)
    model = load_model(name, params)
    return model, compile_tree(model)


def model_and_tree(name: str, overrides: dict[str, Any] | None = None, scale: float = 1.0) -> tuple[DynamicsModel, CompiledTree]:
    """Load (cached) a model and its compiled tree."""
    return _model_cached(name, json.dumps(overrides or {}, sort_keys=True), float(scale))


def base_model_of(scenario: Scenario) -> str:
    """``"no_slip"`` or ``"slip"``: the scenario's ``base_model``, else the parameter file's ``base.model``."""
    if scenario.model == "arm":
        return "no_slip"
    if scenario.base_model is not None:
        return scenario.base_model
    return load_params(scenario.params).base.model


def spins_wheels(scenario: Scenario) -> bool:
    """Whether the scenario's plant is the slip base with wheel spin (``base.slip_longitudinal``)."""
    return base_model_of(scenario) == "slip" and load_params(scenario.params).base.slip_longitudinal


@lru_cache(maxsize=32)
def _slip_tree_cached(name: str, params_json: str, arm_pose: tuple[float, ...]) -> CompiledTree:
    model, t = _model_cached(name, params_json, 1.0)
    tyres = slip_model(model, np.array([0.0, 0.0, 0.0, *arm_pose]))
    armature = np.append(t.armature, 0.0)
    friction = np.append(t.friction, 0.0)
    packed = pack_tree(t.parent, t.rot, t.trans, t.axis, t.mass, t.moment, t.inertia, 2, armature, friction,
                       t.gravity)
    b = model.params.base
    inertia = b.wheel_inertia if b.slip_longitudinal else 0.0
    packed = pack_slip_tree(packed, tyres.mu, tyres.v_eps, tyres.contacts, tyres.loads, inertia,
                            (b.wheel_radius_right, b.wheel_radius_left), b.track)
    return dataclasses.replace(t, has_base=2, armature=armature, friction=friction, packed=packed)


RK4_STEP_BOUND = 2.2
"""Largest h |lambda| an RK4 sub-step of the discrete loop may take on the plant's fastest mode (RK4 is stable
below 2.785 on the negative real axis: a fifth of margin for the arm moving away from the initial pose)."""


def plant_spectral_radius(tree: CompiledTree, y0: np.ndarray) -> float:
    """Largest |eigenvalue| (1/s) of the slipping plant's Jacobian at state ``y0`` with no applied force.

    Finite differences of the compiled rate (:func:`sim.kernel.slip.slip_rate`). At rest the wheels roll,
    where the friction law is steepest (``mu N / v_eps``), so the wheel-slip modes are at their fastest.
    """
    ws = workspace(tree.nb, tree.nv)
    tau = np.zeros(tree.nv - 1)
    f0 = np.empty_like(y0)
    fj = np.empty_like(y0)
    slip_rate(tree.packed, ws, y0, tau, f0)
    jac = np.empty((y0.shape[0], y0.shape[0]))
    for j in range(y0.shape[0]):
        yj = y0.copy()
        step = 1e-7 * max(1.0, abs(y0[j]))
        yj[j] += step
        slip_rate(tree.packed, ws, yj, tau, fj)
        jac[:, j] = (fj - f0) / step
    return float(np.max(np.abs(np.linalg.eigvals(jac))))


def plant_substeps(scenario: Scenario) -> int:
    """RK4 sub-steps per control period of the discrete loop: the scenario's, or more where spinning wheels
    need them (``h |lambda| <= RK4_STEP_BOUND`` at the initial state, :func:`plant_spectral_radius`)."""
    asked = scenario.timing.substeps
    if not spins_wheels(scenario):
        return asked
    _, tree = plant_model_and_tree(scenario)
    rate = plant_spectral_radius(tree, initial_state(scenario))
    return max(asked, int(np.ceil(rate * scenario.timing.dt / RK4_STEP_BOUND)))


def plant_model_and_tree(scenario: Scenario) -> tuple[DynamicsModel, CompiledTree]:
    """The plant of a scenario: the (no-slip) model, for bodies and parameters, and the kernel tree that is
    integrated, the slip base's (:mod:`sim.kernel.slip`, tyre loads at the initial arm pose) when chosen."""
    model, tree = model_and_tree(scenario.model, scenario.params)
    if base_model_of(scenario) != "slip":
        return model, tree
    pose = tuple(float(scenario.initial.positions.get(a, 0.0)) for a in AXES[scenario.model] if a in ARM_AXES)
    return model, _slip_tree_cached(scenario.model, json.dumps(scenario.params or {}, sort_keys=True), pose)


def sensor_quantum(model_name: str, params: RobotParams) -> np.ndarray:
    """One encoder count per axis: rad for joints, m of path for base_linear,
    rad of heading for base_angular (one count on one wheel)."""
    b = params.base
    r = 0.5 * (b.wheel_radius_left + b.wheel_radius_right)
    wheel = 2.0 * np.pi * r / b.encoder_counts
    per_axis = {
        "base_linear": wheel,
        "base_angular": wheel / b.track,
        "waist": 2.0 * np.pi / params.arm.encoder_counts[0],
        "shoulder": 2.0 * np.pi / params.arm.encoder_counts[1],
        "elbow": 2.0 * np.pi / params.arm.encoder_counts[2],
    }
    return np.array([per_axis[a] for a in AXES[model_name]])


def encode_reference(spec: ReferenceSpec | None, initial: float) -> tuple[int, np.ndarray]:
    """Kernel code and parameter row of one axis's reference."""
    row = np.zeros(REF_COLUMNS)
    if spec is None or spec.kind == "hold":
        row[0] = initial if spec is None or spec.start is None else spec.start
        return REF_HOLD, row
    y0 = initial if spec.start is None else spec.start
    if spec.kind == "step":
        row[:3] = (spec.t0, y0, spec.target)
        return REF_STEP, row
    if spec.kind == "exponential":
        row[:4] = (spec.t0, y0, spec.target, spec.tau)
        return REF_EXPONENTIAL, row
    if spec.kind == "ramp":
        t1 = spec.t1 if spec.t1 is not None else 1e9
        row[:4] = (spec.t0, y0, spec.rate, t1)
        return REF_RAMP, row
    if spec.kind == "min_jerk":
        row[:4] = (spec.t0, y0, spec.target, spec.duration)
        return REF_MINJERK, row
    if spec.kind == "fourier":
        n = len(spec.sine)
        row[:4] = (spec.t0, y0, 2.0 * np.pi / spec.period, n)
        row[4 : 4 + n] = spec.sine
        row[4 + n : 4 + 2 * n] = spec.cosine
        return REF_FOURIER, row
    pts = spec.waypoints
    n = len(pts)
    row[0] = n
    row[1 : 1 + n] = [p[0] for p in pts]
    row[1 + n : 1 + 2 * n] = [p[1] for p in pts]
    return REF_WAYPOINTS, row


def snap_to_grid(times: np.ndarray | float, dt: float) -> np.ndarray:
    """Times within 1e-6 of a period of a sample time become that sample time (k dt), so
    0.35 s at 1 kHz means sample 350 although 350 * 0.001 != 0.35 in floating point."""
    t = np.asarray(times, dtype=float)
    k = np.round(t / dt)
    return np.where(np.abs(t / dt - k) < 1e-6, k * dt, t)


def snap_reference_times(kinds: np.ndarray, params: np.ndarray, dt: float) -> None:
    """Snap the switching times of encoded references (step/exponential t0, ramp t0 and t1) in place."""
    for i, kind in enumerate(kinds):
        if kind in (REF_STEP, REF_EXPONENTIAL, REF_RAMP, REF_FOURIER):
            params[i, 0] = snap_to_grid(params[i, 0], dt)
        if kind == REF_RAMP:
            params[i, 3] = snap_to_grid(params[i, 3], dt)


def encode_references(scenario: Scenario, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(kinds (nv,), params (nv, REF_COLUMNS)) for every axis."""
    axes = AXES[scenario.model]
    kinds = np.zeros(len(axes), dtype=np.int64)
    params = np.zeros((len(axes), REF_COLUMNS))
    for i, a in enumerate(axes):
        kinds[i], params[i] = encode_reference(scenario.reference.get(a), float(p0[i]))
    return kinds, params


def body_com(model: DynamicsModel, body: str) -> list[float]:
    """Centre of mass of a body in its own frame (m), from the pinocchio model."""
    pm = model.pin_model
    frame = pm.frames[pm.getFrameId(body)]
    if frame.name == "base_link" and model.has_base:
        return [float(x) for x in pm.inertias[frame.parentJoint].lever]
    return [float(x) for x in (frame.placement.inverse() * pm.inertias[frame.parentJoint]).lever]


def encode_disturbances(model: DynamicsModel, model_name: str, specs: list[DisturbanceSpec]) -> np.ndarray:
    """Kernel rows for the disturbance pulses (see :mod:`sim.kernel.signals`)."""
    axes = AXES[model_name]
    bodies = BODIES[model_name]
    arm_bodies = [b for b in bodies if b != "base_link"]
    rows = np.zeros((len(specs), DIST_COLUMNS))
    for i, d in enumerate(specs):
        rows[i, 2:4] = (d.t0, d.t1)
        if d.kind == "axis":
            rows[i, 0] = DIST_AXIS
            rows[i, 1] = axes.index(str(d.axis))
            rows[i, 4] = d.magnitude
        else:
            rows[i, 0] = DIST_BODY
            rows[i, 1] = len(arm_bodies) if d.body == "base_link" else arm_bodies.index(str(d.body))
            rows[i, 4:7] = d.force
            rows[i, 7:10] = d.torque
            rows[i, 10:13] = body_com(model, str(d.body)) if d.point == "com" else d.point
    return rows


def initial_state(scenario: Scenario) -> np.ndarray:
    """Kernel state ``[p, v, (x, y)]`` from the scenario's initial block."""
    axes = AXES[scenario.model]
    p = [scenario.initial.positions.get(a, 0.0) for a in axes]
    v = [scenario.initial.velocities.get(a, 0.0) for a in axes]
    y = p + v
    if "base_linear" in axes:
        y += [scenario.initial.x, scenario.initial.y]
    if base_model_of(scenario) == "slip":
        y += [0.0]  # lateral velocity (m/s), sim.kernel.slip
    if spins_wheels(scenario):  # wheel speeds (rad/s), rolling at the initial body velocity
        b = load_params(scenario.params).base
        forward, turn = (scenario.initial.velocities.get(a, 0.0) for a in ("base_linear", "base_angular"))
        y += [(forward + 0.5 * b.track * turn) / b.wheel_radius_right,
              (forward - 0.5 * b.track * turn) / b.wheel_radius_left]
    return np.array(y, dtype=float)


@dataclass
class ControllerArrays:
    """Everything :func:`sim.kernel.control_law.control` needs, mutable in place (gains)."""

    kind: int
    kp: np.ndarray
    kd: np.ndarray
    B: np.ndarray
    Binv: np.ndarray
    u_open: np.ndarray
    u_max: np.ndarray
    tree1: CompiledTree
    off1: int
    n1: int
    tree2: CompiledTree
    off2: int
    n2: int

    def as_tuple(self) -> tuple:
        return (
            self.kind, self.kp, self.kd, self.B, self.Binv, self.u_open, self.u_max,
            self.tree1.packed, self.off1, self.n1, self.tree2.packed, self.off2, self.n2,
        )

    def workspaces(self) -> tuple[np.ndarray, np.ndarray]:
        return workspace(self.tree1.nb, self.tree1.nv), workspace(self.tree2.nb, self.tree2.nv)


def controller_arrays(scenario: Scenario, plant: CompiledTree, spec: ControllerSpec | None = None) -> ControllerArrays:
    """Encode the controller; CTP models are built from the scenario's params,
    then the controller's own overrides and scale."""
    spec = spec or scenario.controller
    axes = AXES[scenario.model]
    actuators = ACTUATORS[scenario.model]
    kp = np.array([spec.gains[a].kp if a in spec.gains else 0.0 for a in axes])
    kd = np.array([spec.gains[a].kd if a in spec.gains else 0.0 for a in axes])
    u_open = np.array([spec.open_loop_torques.get(a, 0.0) for a in actuators])
    robot = robot_torque_limits(scenario.model, load_params(scenario.params)) if spec.robot_torque_limits else {}
    u_max = np.array([spec.torque_limits.get(a, robot.get(a, np.inf)) for a in actuators])
    B = plant.input_matrix
    ctrl_overrides = {**scenario.params, **spec.model_params}
    scale = spec.model_scale
    kind = {"none": CTRL_OPEN, "pd": CTRL_PD, "ctp_wholebody_saturation": CTRL_CTP_SATURATION,
            "custom": CTRL_OPEN}.get(spec.kind, CTRL_CTP)  # a custom law replaces the built-in control
    nv = len(axes)
    _, tree1 = model_and_tree(scenario.model, ctrl_overrides, scale)
    tree2, off1, n1, off2, n2 = tree1, 0, nv, 0, 0
    if spec.kind == "ctp_decoupled" and scenario.model == "mobile_manipulator":
        _, tree1 = model_and_tree("arm", ctrl_overrides, scale)
        _, tree2 = model_and_tree("base", ctrl_overrides, scale)
        off1, n1, off2, n2 = 2, 3, 0, 2
    return ControllerArrays(kind, kp, kd, B, np.linalg.inv(B), u_open, u_max, tree1, off1, n1, tree2, off2, n2)


def robot_torque_limits(model_name: str, params: RobotParams | None = None) -> dict[str, float]:
    """Peak torque of every actuator of ``model_name`` (N*m): ``arm.torque_limits`` and
    ``base.torque_limit`` of ``params`` (default: the params file as is). The one source of every
    study's limits; there is no fallback value."""
    params = load_params() if params is None else params
    arm = dict(zip(("tau1", "tau2", "tau3"), params.arm.torque_limits, strict=True))
    per = {"tau_r": params.base.torque_limit, "tau_l": params.base.torque_limit, **arm}
    return {a: float(per[a]) for a in ACTUATORS[model_name]}


SENSOR_MODES = {"difference_quotient": SENSOR_ENCODER, "position_only": SENSOR_POSITION_ONLY,
                "sampled": SENSOR_SAMPLED, "robot": SENSOR_ROBOT}


def sensor_setup(scenario: Scenario, params: RobotParams) -> tuple[int, np.ndarray]:
    """(kernel sensor mode, one encoder count per axis)."""
    mode = SENSOR_IDEAL if scenario.sensor.kind == "ideal" else SENSOR_MODES[scenario.sensor.reading]
    return mode, sensor_quantum(scenario.model, params)


def _held_periods(rate_hz: float, sample_hz: float) -> float:
    """Control periods a sample is held (at least 1); a sensor slower than one sample per run is held all run
    (capped at :data:`sim.scenario.MAX_SAMPLES` periods, so a rate of 1e-300 Hz does not overflow)."""
    return float(max(1, round(min(rate_hz / sample_hz, MAX_SAMPLES))))


def sensor_memory(scenario: Scenario, params: RobotParams) -> np.ndarray:
    """Initial discrete sensor memory (see :func:`sim.kernel.sensors.measure_discrete`): nothing held yet,
    then the arm and base sampling periods (in control periods, at least 1), the base's reported
    velocity resolution (linear m/s, angular rad/s) and the velocity filter's cutoff (Hz, 0 = none)."""
    nv = len(AXES[scenario.model])
    memory = np.zeros(1 + 2 * nv + M_SETTINGS)
    rate = scenario.timing.rate_hz
    sensor = scenario.sensor
    arm_hz = sensor.sample_hz if (sensor.reading == "sampled" and sensor.sample_hz is not None) else params.arm.sensor_rate_hz
    b = params.base
    memory[1 + 2 * nv:] = (_held_periods(rate, arm_hz), _held_periods(rate, b.report_rate_hz),
                           b.velocity_resolution, 2.0 * b.velocity_resolution / b.track,
                           sensor.velocity_filter_hz or 0.0)
    return memory

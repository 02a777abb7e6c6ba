"""Scenario: one validated specification that fully determines a run.

GUI, REST, CLI and experiments all build Scenarios; the same Scenario (seed
included) gives the same Trace. Units are SI and radians; ``Scenario.load``
reads YAML or JSON; ``scenario_json_schema()`` publishes the schema.
"""

from __future__ import annotations

import functools
import itertools
import json
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator

from robot.model.axes import ACTUATORS, ARM_AXES, AXES, BODIES
from sim.scenario_schema import controller_extra, disturbance_extra, reference_extra, scenario_extra
from sim.strict_numbers import StrictNumbers

MAX_SAMPLES = 2_000_000
"""Largest number of trace samples a run may produce (duration x rate)."""

MAX_GAIN = 1.0e7
MAX_DURATION = 3600.0
"""Longest run, and the latest time any reference or disturbance may name (s)."""
MAX_INTEGRATOR_STEPS = 20_000_000
"""Largest number of fixed integrator steps a run may take (duration x rate_hz x substeps)."""
MIN_RTOL = 1e-10
MIN_ATOL = 1e-14
"""Tightest ROS2 tolerances: below them the error test is round-off and the adaptive step collapses."""
MAX_HARMONICS = 20
"""Most harmonics of a Fourier reference."""
MAX_LAW_TEXT = 4000
"""Longest custom control law (characters; :data:`sim.custom_law.language.MAX_TEXT`)."""

Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Vector3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
RunTime = Annotated[float, Field(ge=0.0, le=MAX_DURATION, allow_inf_nan=False)]
"""A time on the run's clock (s)."""
TimeSpan = Annotated[float, Field(gt=0.0, le=MAX_DURATION, allow_inf_nan=False)]
"""A positive length of time (s)."""


class _Spec(StrictNumbers):
    model_config = ConfigDict(extra="forbid")


class Gains(_Spec):
    """Per-axis gains: PD uses tau = kp e + kd de; CTP uses them in e'' + kd e' + kp e = 0.

    Parameters
    ----------
    kp : float
        Proportional gain, 0 to 1e7: N*m/rad for PD on a joint (N/m, N*m/rad on the base), 1/s^2 for CTP.
    kd : float
        Derivative gain, 0 to 1e7: N*m*s/rad for PD (N*s/m on the base's linear axis), 1/s for CTP.
    """

    kp: Annotated[float, Field(ge=0.0, le=MAX_GAIN, allow_inf_nan=False)] = 0.0
    kd: Annotated[float, Field(ge=0.0, le=MAX_GAIN, allow_inf_nan=False)] = 0.0


class ControllerSpec(_Spec):
    """Which controller, its gains, and the model it believes in (each field's own docstring says more).

    Parameters
    ----------
    kind : {"none", "pd", "ctp_decoupled", "ctp_wholebody", "ctp_wholebody_saturation", "custom"}
        The control law; ``none`` applies only ``open_loop_torques``.
    law : str or None
        ``custom``: the law's text, ending in ``tau = ...`` (docs/custom_law.md).
    gains : dict of str to Gains
        Gains per axis name; axes left out get zero gains.
    model_scale : float
        The CTP model's masses, inertias and friction times this factor (1 = perfect model), 0 to 10.
    model_params : dict
        Parameter overrides (dotted keys, SI) seen only by the CTP model.
    torque_limits : dict of str to float
        Saturation per actuator (N*m); missing = none (or the robot's, with ``robot_torque_limits``).
    robot_torque_limits : bool
        Saturate every actuator at the robot's peak torque from the params file.
    open_loop_torques : dict of str to float
        Constant actuator torques (N*m) added to the controller's output.
    """

    model_config = ConfigDict(extra="forbid", json_schema_extra=controller_extra)

    kind: Literal["none", "pd", "ctp_decoupled", "ctp_wholebody", "ctp_wholebody_saturation", "custom"] = "none"
    """``ctp_wholebody_saturation``: whole-body CTP that, when a wheel torque saturates, computes the arm's
    torques for the base acceleration the clipped wheels give, so the arm keeps its task (mobile
    manipulator only; identical to ``ctp_wholebody`` while no wheel saturates). ``custom``: the control law
    written in ``law`` (docs/custom_law.md), discrete control only."""
    law: str | None = Field(default=None, max_length=MAX_LAW_TEXT)
    """``custom``: the law's text, assignments ending in ``tau = ...`` (docs/custom_law.md); its model
    terms ``M``, ``h``, ``G`` and ``friction`` are the controller's model (``model_params``, ``model_scale``)."""
    gains: dict[str, Gains] = Field(default_factory=dict)
    model_scale: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)] = 1.0
    """The CTP model's masses, inertias and friction times this factor (1 = perfect model)."""
    model_params: dict[str, Any] = Field(default_factory=dict)
    """Parameter overrides seen only by the CTP model (dotted keys)."""
    torque_limits: dict[str, Positive] = Field(default_factory=dict)
    """Saturation per actuator (N*m); missing = none (or the robot's, see ``robot_torque_limits``)."""
    robot_torque_limits: bool = False
    """Saturate every actuator at the robot's peak torque from the params file
    (``arm.torque_limits``, ``base.torque_limit``); ``torque_limits`` entries override it."""
    open_loop_torques: dict[str, Finite] = Field(default_factory=dict)
    """Constant actuator torques (N*m) added to the controller's output."""


class ReferenceSpec(_Spec):
    """Reference of one axis. ``start`` defaults to the axis's initial position."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=reference_extra)

    kind: Literal["hold", "step", "exponential", "ramp", "min_jerk", "waypoints", "fourier"] = "step"
    start: Finite | None = None
    target: Finite = 1.0
    t0: RunTime = 1.0
    tau: TimeSpan = 0.1
    """Time constant of the exponential (s)."""
    duration: TimeSpan = 1.0
    """Duration of the min-jerk move (s)."""
    rate: Finite = 0.1
    """Ramp slope (unit/s), from t0 until t1."""
    t1: RunTime | None = None
    waypoints: list[tuple[RunTime, Finite]] = Field(default_factory=list, max_length=64)
    """(time s, position) pairs, times strictly increasing; min-jerk between them."""
    period: TimeSpan = 10.0
    """Fourier: base period (s) of the series."""
    sine: list[Finite] = Field(default_factory=list, max_length=MAX_HARMONICS)
    """Fourier: a_l, position amplitude of sin(l w (t - t0)) (rad or m), l = 1..L."""
    cosine: list[Finite] = Field(default_factory=list, max_length=MAX_HARMONICS)
    """Fourier: b_l, position amplitude of 1 - cos(l w (t - t0)); the series starts at ``start``."""

    @model_validator(mode="after")
    def _check(self) -> ReferenceSpec:
        if self.kind == "waypoints":
            if len(self.waypoints) < 2:
                raise ValueError("waypoints: give at least two (time, position) pairs")
            times = [w[0] for w in self.waypoints]
            if any(b <= a for a, b in itertools.pairwise(times)) or times[0] < 0:
                raise ValueError("waypoints: times must be >= 0 and strictly increasing")
        if self.kind == "fourier" and (not self.sine or len(self.sine) != len(self.cosine)):
            raise ValueError("fourier: give sine and cosine amplitudes, as many of each (at least one)")
        if self.kind == "ramp" and self.t1 is not None and self.t1 < self.t0:
            raise ValueError("t1 must not be before t0")
        return self


class DisturbanceSpec(_Spec):
    """A pulse over [t0, t1): a generalized force on an axis, or a wrench on a body."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=disturbance_extra)

    kind: Literal["axis", "body"] = "axis"
    axis: str | None = Field(default=None, validate_default=True)
    body: str | None = Field(default=None, validate_default=True)
    magnitude: Finite = 0.0
    """Axis pulse: N for base_linear, N*m otherwise."""
    force: Vector3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Body pulse: force in world axes (N)."""
    torque: Vector3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Body pulse: torque in world axes (N*m)."""
    point: Vector3 | Literal["com"] = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Body pulse: where the force acts, in the body frame (m), or ``"com"``."""
    t0: RunTime = 0.0
    t1: RunTime = 0.0

    @model_validator(mode="after")
    def _check(self) -> DisturbanceSpec:
        if self.t1 <= self.t0:
            raise ValueError("t1 must be after t0")
        return self

    @field_validator("axis", "body")
    @classmethod
    def _of_the_robot(cls, v: str | None, info: ValidationInfo) -> str | None:
        """An axis pulse names an axis of the robot, a body pulse a body (the scenario's model checks its own)."""
        kind = info.data.get("kind", "axis")
        names = AXES["mobile_manipulator"] if info.field_name == "axis" else BODIES["mobile_manipulator"]
        if kind == info.field_name and v not in names:
            what = "an axis pulse names one of the robot's axes" if kind == "axis" else "a body pulse names one of its bodies"
            raise ValueError(f"{what} ({', '.join(names)}), not {v!r}")
        return v


class InitialState(_Spec):
    """Initial axis positions/velocities by axis name (missing = 0) and base position (m)."""

    positions: dict[str, Finite] = Field(default_factory=dict)
    velocities: dict[str, Finite] = Field(default_factory=dict)
    x: Finite = 0.0
    y: Finite = 0.0


SENSOR_READINGS = ("difference_quotient", "position_only", "sampled", "robot")
"""Ways to read the thesis's 3.4 sensor error (see :class:`SensorSpec`)."""


class SensorSpec(_Spec):
    """What the controller measures.

    ``ideal``: the exact state. ``encoder``: a position error of up to
    ``noise_counts`` encoder counts (uniform integer, thesis 3.4), read one of
    four ways (``reading``):

    * ``difference_quotient`` (default): the count error also enters the
      velocity as its difference quotient over one control period. In
      continuous control the position is the true one plus the count error
      (no quantisation: the ODE needs a smooth measurement), the velocity the
      true one plus the error's difference quotient; in discrete control the
      position is quantised to whole counts plus the error and the velocity
      is the difference quotient of that.
    * ``position_only``: the error on the position only; the velocity is the
      true one (continuous or discrete; discrete quantises the position).
    * ``sampled`` (discrete only): the encoder is read at ``sample_hz`` (None =
      the arm's ``arm.sensor_rate_hz``), held in between, velocity the
      difference quotient over that period.
    * ``robot`` (discrete only): as on the thesis's robots (4.1.1.2): arm
      joints as ``sampled`` at ``arm.sensor_rate_hz``; the base's position
      from its encoders and its velocity as the robot reports it, the true
      wheel speeds rounded to ``base.velocity_resolution``, both refreshed at
      ``base.report_rate_hz``.
    """

    kind: Literal["ideal", "encoder"] = "ideal"
    noise_counts: Annotated[int, Field(ge=0, le=10_000)] = 3
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = 0
    reading: Literal["difference_quotient", "position_only", "sampled", "robot"] = "difference_quotient"
    sample_hz: Annotated[float, Field(gt=0.0, le=100_000.0, allow_inf_nan=False)] | None = None
    """``sampled`` reading: the encoder's own rate (Hz); None = ``arm.sensor_rate_hz``."""
    velocity_filter_hz: Annotated[float, Field(gt=0.0, le=100_000.0, allow_inf_nan=False)] | None = None
    """Discrete control only: the velocity's difference quotient (``difference_quotient``, ``sampled`` and the
    arm axes of ``robot``) through a first-order low-pass of this cutoff (Hz), the same estimator whatever
    the controller; None = the raw difference quotient."""


class TimingSpec(_Spec):
    """Duration and rates. ``continuous``: controller inside the ODE (as the
    thesis simulated), output every 1/rate_hz; ``discrete``: controller and
    sensors at rate_hz with zero-order hold (as on hardware)."""

    duration: Annotated[float, Field(gt=0.0, le=MAX_DURATION, allow_inf_nan=False)] = 20.0
    control: Literal["continuous", "discrete"] = "discrete"
    rate_hz: Annotated[float, Field(gt=0.0, le=100_000.0, allow_inf_nan=False)] = 1000.0
    substeps: Annotated[int, Field(ge=1, le=1000)] = 1
    """Integrator steps per period: RK4 plant steps (discrete) or Radau IIA steps (continuous)."""
    integrator: Literal["radau", "ros2"] = "radau"
    """Continuous mode: fixed-step Radau IIA (order 5) or adaptive ROS2 with error control."""
    rtol: Annotated[float, Field(ge=MIN_RTOL, le=1e-2, allow_inf_nan=False)] = 1e-7
    """ROS2 only: relative tolerance."""
    atol: Annotated[float, Field(ge=MIN_ATOL, le=1e-2, allow_inf_nan=False)] = 1e-10
    """ROS2 only: absolute tolerance."""

    @property
    def dt(self) -> float:
        """Control/output period (s)."""
        return 1.0 / self.rate_hz

    @property
    def n_steps(self) -> int:
        """Number of periods in the run."""
        return round(self.duration * self.rate_hz)

    @model_validator(mode="after")
    def _check(self) -> TimingSpec:
        if self.n_steps < 1:
            raise ValueError("duration must cover at least one control period")
        if self.n_steps + 1 > MAX_SAMPLES:
            raise ValueError(
                f"duration x rate_hz = {self.n_steps} periods, {self.n_steps + 1} samples with both ends, more than "
                f"the limit of {MAX_SAMPLES} samples; shorten the run or lower the rate"
            )
        if self.n_steps * self.substeps > MAX_INTEGRATOR_STEPS:
            raise ValueError(
                f"substeps: duration x rate_hz x substeps = {self.n_steps * self.substeps} integrator steps, "
                f"more than the limit of {MAX_INTEGRATOR_STEPS}; lower substeps or the rate, or shorten the run"
            )
        return self


class Scenario(_Spec):
    """Everything that determines a run (load one with :meth:`load`, or :func:`experiments.load_named`).

    Parameters
    ----------
    name : str
        A label for the run (at most 200 characters).
    description : str
        What the scenario shows (at most 4000 characters).
    model : {"arm", "base", "mobile_manipulator"}
        Which robot is simulated.
    base_model : {"no_slip", "slip"} or None
        Base dynamics: the thesis's unicycle or the skid-steer with lateral sliding; None: the params file's.
    params : dict
        Robot parameter overrides (dotted keys into the params file, SI).
    controller : ControllerSpec
        The controller, its gains, limits and model.
    reference : dict of str to ReferenceSpec
        Reference per axis (rad, or m for ``base_linear``; times in s); axes left out hold their initial position.
    initial : InitialState
        Initial positions (rad, m) and velocities (rad/s, m/s) by axis name (missing = 0).
    disturbances : list of DisturbanceSpec
        Force pulses on axes (N*m or N) or wrenches on bodies, at most 64.
    locked : list of str
        Axes held still (an ideal brake) and measured exactly.
    sensor : SensorSpec
        What the controller measures (ideal, or encoders with noise in counts).
    timing : TimingSpec
        Duration (s), control and output rate (Hz), integrator.
    """

    model_config = ConfigDict(extra="forbid", json_schema_extra=scenario_extra)

    name: str = Field(default="scenario", max_length=200)
    description: str = Field(default="", max_length=4000)
    model: Literal["arm", "base", "mobile_manipulator"] = "mobile_manipulator"
    base_model: Literal["no_slip", "slip"] | None = None
    """Base dynamics: ``no_slip`` (the thesis's unicycle) or ``slip`` (skid-steer with lateral tyre
    sliding; controllers keep the no-slip model); None = the parameter file's ``base.model``."""
    params: dict[str, Any] = Field(default_factory=dict)
    """Robot parameter overrides (dotted keys into the params file)."""
    controller: ControllerSpec = Field(default_factory=ControllerSpec)
    reference: dict[str, ReferenceSpec] = Field(default_factory=dict)
    """Reference per axis; axes left out hold their initial position."""
    initial: InitialState = Field(default_factory=InitialState)
    disturbances: list[DisturbanceSpec] = Field(default_factory=list, max_length=64)
    locked: list[str] = Field(default_factory=list)
    """Axes held still (an ideal brake) and measured exactly, as in the thesis's one-axis-at-a-time tuning."""
    sensor: SensorSpec = Field(default_factory=SensorSpec)
    timing: TimingSpec = Field(default_factory=TimingSpec)

    @field_validator("params")
    @classmethod
    def _params_valid(cls, v: dict[str, Any]) -> dict[str, Any]:
        from robot.params import load_params

        try:
            load_params(v)
        except KeyError as exc:
            raise ValueError(str(exc.args[0])) from None
        except ValidationError as exc:
            first = exc.errors()[0]
            raise ValueError(f"{'.'.join(str(p) for p in first['loc'])}: {first['msg']}") from None
        return v

    @model_validator(mode="after")
    def _names_exist(self) -> Scenario:
        axes = AXES[self.model]
        actuators = ACTUATORS[self.model]
        bodies = BODIES[self.model]

        def check(names: Any, allowed: tuple[str, ...], what: str, where: str) -> None:
            for n in names:
                if n not in allowed:
                    raise ValueError(f"{where}: unknown {what} '{n}' for model '{self.model}'; choose from {', '.join(allowed)}")

        if self.model == "arm" and self.base_model == "slip":
            raise ValueError("base_model: 'slip' needs a model with a base (base or mobile_manipulator), not 'arm'")
        check(self.controller.gains, axes, "axis", "controller.gains")
        check(self.controller.torque_limits, actuators, "actuator", "controller.torque_limits")
        check(self.controller.open_loop_torques, actuators, "actuator", "controller.open_loop_torques")
        check(self.reference, axes, "axis", "reference")
        check(self.initial.positions, axes, "axis", "initial.positions")
        check(self.initial.velocities, axes, "axis", "initial.velocities")
        check(self.locked, axes, "axis", "locked")
        for a in self.locked:
            if self.initial.velocities.get(a, 0.0) != 0.0:
                raise ValueError(f"initial.velocities.{a}: a locked axis starts at rest")
        for i, d in enumerate(self.disturbances):
            if d.kind == "axis":
                check([d.axis], axes, "axis", f"disturbances.{i}.axis")
            else:
                check([d.body], bodies, "body", f"disturbances.{i}.body")
            if d.t0 >= self.timing.duration:
                raise ValueError(f"disturbances.{i}.t0: starts at {d.t0} s, after the run ends ({self.timing.duration} s)")
        self._targets_within_joint_limits()
        if self.sensor.kind == "encoder" and self.sensor.reading in ("sampled", "robot") \
                and self.timing.control != "discrete":
            raise ValueError(f"sensor.reading: '{self.sensor.reading}' samples the sensor at its own rate and needs "
                             "timing.control 'discrete'")
        if self.sensor.velocity_filter_hz is not None and self.timing.control != "discrete":
            raise ValueError("sensor.velocity_filter_hz: the velocity filter runs at the sensor's samples and needs "
                             "timing.control 'discrete'")
        if self.controller.kind == "ctp_wholebody_saturation" and self.model != "mobile_manipulator":
            raise ValueError(f"controller.kind: 'ctp_wholebody_saturation' reallocates the wheels' saturation to the "
                             f"arm and needs model 'mobile_manipulator', not '{self.model}'")
        self._law_valid()
        if self.controller.model_params:
            from robot.params import load_params

            try:
                load_params({**self.params, **self.controller.model_params})
            except KeyError as exc:
                raise ValueError(f"controller.model_params: {exc.args[0]}") from None
            except ValidationError as exc:
                raise ValueError(f"controller.model_params: {exc.errors()[0]['msg']}") from None
        return self

    def _law_valid(self) -> None:
        """A ``custom`` controller has a law that passes every check for this model's axes, and runs in the
        discrete loop; other kinds have none."""
        c = self.controller
        if c.kind != "custom":
            if c.law is not None:
                raise ValueError(f"controller.law: a law is for controller.kind 'custom', not '{c.kind}'")
            return
        if c.law is None:
            raise ValueError("controller.law: controller.kind 'custom' needs a law (assignments ending in tau = ...)")
        if self.timing.control != "discrete":
            raise ValueError("controller.kind: a 'custom' law runs in the discrete loop; set timing.control 'discrete'")
        from sim.custom_law.language import LawError, check_law

        try:
            check_law(c.law, len(AXES[self.model]))
        except LawError as exc:
            raise ValueError(f"controller.law: {exc}") from None

    def _targets_within_joint_limits(self) -> None:
        """Arm references must aim inside the real arm's joint ranges (``arm.joint_limits``)."""
        if self.model == "base" or not any(a in self.reference for a in ARM_AXES):
            return
        limits = joint_limits(self.params)
        for axis in ARM_AXES:
            spec = self.reference.get(axis)
            if spec is None:
                continue
            if spec.kind in ("step", "exponential", "min_jerk"):
                check_joint_target(axis, spec.target, f"reference.{axis}.target", limits)
            elif spec.kind == "waypoints":
                for i, (_, q) in enumerate(spec.waypoints):
                    check_joint_target(axis, q, f"reference.{axis}.waypoints.{i}", limits)
            elif spec.kind == "fourier":
                start = self.initial.positions.get(axis, 0.0) if spec.start is None else spec.start
                for q in fourier_extremes(start, spec.period, spec.sine, spec.cosine):
                    check_joint_target(axis, q, f"reference.{axis}.sine/cosine (the series' reach)", limits)

    # ----- io -----------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path) -> Scenario:
        """Read a YAML or JSON file (ValueError with one line for a file that does not parse)."""
        text = Path(path).read_text()
        try:
            data = json.loads(text) if str(path).endswith(".json") else yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise ValueError(f"YAML syntax error{where}: {problem}") from None
        except RecursionError:
            raise ValueError("nested too deeply to be a scenario") from None
        if not isinstance(data, dict):
            raise ValueError(f"{path}: a scenario file must hold a mapping at the top level")
        return cls.model_validate(data)

    def dump_yaml(self) -> str:
        """YAML text of the full scenario (defaults included)."""
        return yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False)

    def axes(self) -> tuple[str, ...]:
        """Control axes of this scenario's model, in state order."""
        return AXES[self.model]


def joint_limits(params: dict[str, Any] | None = None) -> dict[str, tuple[float, float]]:
    """(min, max) angle of each arm axis (rad) from the robot parameters (with ``params`` overrides)."""
    return dict(_joint_limits(json.dumps(params or {}, sort_keys=True, default=str)))


@functools.lru_cache(maxsize=64)
def _joint_limits(params_json: str) -> tuple[tuple[str, tuple[float, float]], ...]:
    from robot.params import load_params

    ranges = load_params(json.loads(params_json)).arm.joint_limits
    return tuple((axis, (float(lo), float(hi))) for axis, (lo, hi) in zip(ARM_AXES, ranges, strict=True))


def check_joint_target(axis: str, value: float, field: str, limits: dict[str, tuple[float, float]] | None = None) -> None:
    """Raise ValueError naming ``field`` when ``value`` (rad) lies outside ``axis``'s joint range."""
    lo, hi = (limits or joint_limits())[axis]
    if not lo <= value <= hi:
        raise ValueError(f"{field}: {value:g} rad is outside the {axis} joint's range {lo:.4g} to {hi:.4g} rad "
                         "(arm.joint_limits)")


def fourier_extremes(start: float, period: float, sine: list[float], cosine: list[float]) -> tuple[float, float]:
    """Lowest and highest position of a Fourier reference over one period (sampled at 2000 points)."""
    import numpy as np

    s = np.linspace(0.0, period, 2001)
    w = 2.0 * np.pi / period
    q = np.full_like(s, start)
    for k, (a, b) in enumerate(zip(sine, cosine, strict=True)):
        q += a * np.sin((k + 1) * w * s) + b * (1.0 - np.cos((k + 1) * w * s))
    return float(q.min()), float(q.max())


def scenario_json_schema() -> dict[str, Any]:
    """JSON schema of :class:`Scenario` (pydantic, draft 2020-12)."""
    return Scenario.model_json_schema()


def describe_validation_error(exc: ValidationError) -> str:
    """One readable line per problem, naming the field."""
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        lines.append(f"{loc}: {msg}" if loc else msg if ": " in msg else f"scenario: {msg}")
    return "; ".join(lines)



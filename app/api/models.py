"""Request and response bodies of the REST API (pydantic).

Requests reuse the Scenario parts from :mod:`sim.scenario` (they validate
every field and refuse NaN/inf); these models only wrap them. Units are SI
and radians throughout.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.lab.protocol import MAX_RUN_S
from robot.model.axes import AXES
from sim.scenario import MAX_LAW_TEXT, ControllerSpec, Scenario
from sim.scenario_schema import controller_extra
from sim.strict_numbers import StrictNumbers

ControllerKind = ControllerSpec.model_fields["kind"].annotation
"""The controller kinds a Scenario accepts ("none", "pd", "ctp_decoupled", "ctp_wholebody", "ctp_wholebody_saturation",
"custom")."""


def _test_names(schema: dict[str, Any]) -> None:
    from experiments.validation import ALL_TESTS  # when the schema is made: the module is not light

    schema["enum"] = [t.name for t in ALL_TESTS]


TestName = Annotated[str, Field(max_length=100, json_schema_extra=_test_names, description="a validation test (GET /tests)")]
"""A validation test's name; the schema lists them."""
AxisName = Annotated[Literal[AXES["mobile_manipulator"]],  # type: ignore[valid-type]
                     Field(description="an axis of the robot (a session of a smaller model has fewer: 409)")]
"""An axis of the whole robot (a session of a smaller model takes fewer of them)."""


class _Request(StrictNumbers):
    model_config = ConfigDict(extra="forbid")


class DisplayName(BaseModel):
    """A student's display name: 1 to 60 printable characters once runs of white space are one space."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(max_length=200, description="the student's display name (1 to 60 printable characters)")


class ErrorBody(BaseModel):
    """Every error: one readable line naming the field or the reason."""

    detail: str


class SessionCreate(_Request):
    """A new live session: a full scenario, or a validation test loaded (not started), or the default."""

    scenario: Scenario | None = None
    test: TestName | None = Field(default=None, description="Name of a validation test to load")  # type: ignore[assignment]


class ControllerChange(_Request):
    model_config = ConfigDict(extra="forbid", json_schema_extra=controller_extra)
    kind: ControllerKind  # type: ignore[valid-type]
    law: str | None = Field(default=None, max_length=MAX_LAW_TEXT,
                            description="kind 'custom': the law, assignments ending in tau = ... (docs/custom_law.md)")


class BaseModelChange(_Request):
    base_model: Literal["no_slip", "slip"] = Field(
        description="Base dynamics of the next run: the no-side-slip unicycle or the slipping skid-steer")


class SpeedChange(_Request):
    speed: Annotated[float, Field(ge=0.25, le=4.0, allow_inf_nan=False)] = Field(
        description="Simulated seconds per wall second")


class AdvanceRequest(_Request):
    seconds: Annotated[float, Field(gt=0.0, le=MAX_RUN_S, allow_inf_nan=False)] = Field(
        description="Simulated time to run at once (s)")


class SessionSummary(BaseModel):
    """One line of the session list."""

    id: str
    owner: str
    status: str
    t: float = Field(description="Run time (s)")
    duration: float = Field(description="Run length (s)")
    model: str
    controller: str
    test: str | None
    speed: float
    created: float = Field(description="s since the epoch")
    last_active: float = Field(description="s since the epoch")
    version: int = Field(description="Increases on every change (views refresh on it)")
    message: str


class SessionView(SessionSummary):
    """A session's live state and configuration."""

    snapshot: dict[str, Any] = Field(description="Positions, velocities, references, torques, ITAE so far, ...")
    scenario: Scenario = Field(description="The current configuration")
    results: list[dict[str, Any]] = Field(description="Finished runs of this session: metrics, test checks, run id")


class SessionCreated(BaseModel):
    """The new session; ``secret`` is shown only here: send it as ``X-Session-Secret``."""

    id: str
    secret: str
    console_url: str | None
    session: SessionView


class DisturbanceApplied(BaseModel):
    """The pulse as placed on the run's clock (t0, t1 in run time, s)."""

    placed: dict[str, Any]
    session: SessionView


class Stability(BaseModel):
    """Linearised check of the discrete loop for the current gains (spectral radius < 1 holds)."""

    controller: str
    control: str
    rate_hz: float
    applicable: bool
    stable: bool | None
    spectral_radius: float | None
    message: str


class ScenarioRunResult(BaseModel):
    """A finished headless run, already in the store."""

    run_id: str
    status: str
    t_fail: float | None
    metrics: dict[str, Any] = Field(description="Per axis: itae, iae, ise, settling_time (final-value: |q - r_final| within 2 % of "
                                           "the change from then on), tracking_settling_time (|r(t) - q(t)| within 2 %), "
                                           "reference_settling_time (the reference's own), overshoot_percent; per actuator "
                                           "(actuators): peak commanded and applied torque (N*m), saturated")
    result_url: str


class JobAccepted(BaseModel):
    """A headless run queued as a job; poll ``status_url``; ``secret`` (shown only here) cancels it:
    ``DELETE /jobs/{id}`` with ``X-Job-Secret``."""

    job_id: str
    status: str
    status_url: str
    secret: str


class JobStatus(BaseModel):
    """Where a job of the fair queue stands: its status, progress (0 to 1) and times (s since the epoch)."""

    id: str
    status: str
    progress: float
    created: float
    started: float | None
    finished: float | None
    error: str | None


class JobView(JobStatus):
    """A job's progress (0 to 1) and, once done, its result."""

    name: str
    result: ScenarioRunResult | None
    result_url: str | None


class RunSummaryOut(BaseModel):
    """A stored run without its trace."""

    id: str
    created: float
    session_id: str | None
    name: str
    status: str
    controller: str
    metrics: dict[str, Any] = Field(description="Per axis: itae, iae, ise, settling_time (final-value: |q - r_final| within 2 % of "
                                           "the change from then on), tracking_settling_time (|r(t) - q(t)| within 2 %), "
                                           "reference_settling_time (the reference's own), overshoot_percent; per actuator "
                                           "(actuators): peak commanded and applied torque (N*m), saturated")
    check: dict[str, Any] | None = None
    """A validation check's verdict (name, passed, numbers, checks) when the run was one; only on ``GET /runs/{id}``."""


class ValidationTestInfo(BaseModel):
    name: str
    title: str


class ScenarioInfo(BaseModel):
    name: str
    description: str


class Health(BaseModel):
    status: str
    version: str
    sessions: int
    max_sessions: int
    jobs_pending: int
    console: bool
    viser_port: int | None
    console_url: str | None

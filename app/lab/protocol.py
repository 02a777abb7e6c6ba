"""One session interface over two plants: what a view (console, REST) may do with a session, and
what the plant behind it allows.

One session class, :class:`~app.lab.session.LiveSession`, owns a :class:`Plant` and its
:class:`PlantPolicy`. The plant is the simulator (:class:`~app.lab.plants.sim_plant.SimPlant` over
:class:`sim.simulation.Simulation`) or the robots (:class:`~app.lab.plants.robot_plant.RobotPlant`
over :class:`sim.plants.robot_loop.RobotLoop` through :class:`sim.plants.lab_robots.LabRobots`; a
session on the robots is built by :class:`~app.lab.robot_session.RobotSession`). Both plants take the same changes
(``set_controller``, ``set_gains(axis, kp, kd)``, ``set_reference``, ``set_sensor``,
``set_disturbances``), give samples in the simulator's layout and end as a
:class:`~sim.trace.Trace`; the policy says which changes the plant refuses and in which units its
gains are.

:class:`LabSession` lists the session's view surface. The console in its own process reaches its
sessions over a pipe, and what may cross it is this Protocol's members: :data:`SESSION_ACTIONS`
(its methods) and :data:`SESSION_VALUES` (its attributes), derived here, not typed twice.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from sim.scenario import ControllerSpec, DisturbanceSpec, Gains, ReferenceSpec, Scenario, SensorSpec
from sim.trace import Trace

MAX_RUN_S = 300.0
"""Longest live run, s."""


class SessionError(ValueError):
    """A request a session cannot honour (bad value, wrong state); the message says why."""


class SessionLimitError(SessionError):
    """No room for another session."""


class LabSession(Protocol):
    """What the console and the REST API call on a session, simulated or on the robots."""

    scenario: Scenario
    """The current configuration."""
    results: list[dict[str, Any]]
    """One entry per ended run (status, metrics, run id)."""
    version: int
    """Bumped on every change (views refresh on it)."""
    speed: float
    """Simulated seconds per wall second (1 on the robots)."""
    axes: tuple[str, ...]
    """Control axes of the current model."""
    test_name: str | None
    """The validation test being run, if any."""

    def snapshot(self) -> dict[str, Any]: ...
    def load(self, scenario: Scenario, test_name: str | None = None) -> None: ...
    def plot_window(self) -> np.ndarray: ...
    def current_trace(self) -> Trace: ...
    def set_gains(self, gains: dict[str, Gains | dict[str, float]]) -> None: ...
    def set_controller(self, kind: str, law: str | None = None) -> None: ...
    def set_model_params(self, params: dict[str, Any]) -> None: ...
    def stored_runs(self) -> list[dict[str, Any]]: ...
    def set_reference(self, axis: str, spec: ReferenceSpec) -> None: ...
    def set_sensor(self, spec: SensorSpec) -> None: ...
    def set_speed(self, speed: float) -> None: ...
    def apply_disturbance(self, spec: DisturbanceSpec, start_in: float = 0.0) -> DisturbanceSpec: ...
    def run(self) -> None: ...
    def pause(self) -> None: ...
    def reset(self) -> None: ...
    def start_test(self, name: str) -> None: ...
    def set_base_model(self, name: str) -> None: ...
    def mark_lab_step(self, lab: str, step: int) -> None: ...


SESSION_ACTIONS = frozenset(n for n, v in vars(LabSession).items() if callable(v) and not n.startswith("_"))
"""Session methods the console may call over its pipe."""
SESSION_VALUES = frozenset(LabSession.__annotations__)
"""Session attributes the console may read over its pipe."""


@dataclass(frozen=True)
class PlantPolicy:
    """What a plant allows a session to do; a refusal is a message naming the field."""

    name: str
    """``simulator`` or ``robots``"""
    real_time_only: bool = False
    """Speed fixed at 1x and no ``advance``."""
    disturbances: bool = True
    """Simulated force pulses may be applied."""
    sensor_changes: bool = True
    """The sensor model (ideal, encoder noise) may be changed."""
    model_checks: bool = True
    """The thesis's validation tests may run."""
    base_models: bool = True
    """The base dynamics (``no_slip`` / ``slip``) may be chosen."""
    gain_units: Callable[[str], tuple[str, str]] = field(default=lambda kind: ("model units", "model units"))
    """(Kp, Kd) units of a controller kind."""
    gain_problems: Callable[[str, dict[str, Gains]], list[str]] = field(default=lambda kind, gains: [])
    """Why the plant's loop cannot hold these gains of a controller kind (empty: it can), one line per axis."""
    refusals: dict[str, str] = field(default_factory=dict)
    """Message per refused change (``speed``, ``sensor``, ``disturbances``, ``model_checks``, ``base_model``)."""

    def refuse(self, what: str) -> None:
        """Raise the plant's refusal of ``what`` as a :class:`SessionError`."""
        raise SessionError(self.refusals.get(what, f"{what}: not on the {self.name}"))

    def check_gains(self, kind: str, gains: dict[str, Gains]) -> None:
        """Refuse gains the plant's loop cannot hold."""
        problems = self.gain_problems(kind, gains)
        if problems:
            raise SessionError("gains: " + "; ".join(problems))


Chunk = dict[str, np.ndarray]
"""Samples in the simulator's layout (``t``, ``y``, ``r``, ``rd``, ``pm``, ``tau``, ``u``, one row per
sample); a later chunk's first row repeats the previous chunk's last."""


class Plant(Protocol):
    """What a session drives: the simulator (:class:`~app.lab.plants.sim_plant.SimPlant`) or the robots
    (:class:`~app.lab.plants.robot_plant.RobotPlant`). The session keeps the configuration, the run
    record, the live views and the results; the plant only moves and measures."""

    policy: PlantPolicy
    """What the plant allows."""
    actions_block: bool
    """Whether its actions may wait on I/O (the API then runs them in worker threads)."""
    ended: tuple[str, ...]
    """Statuses of a run that has ended (reset to run again)."""
    plot_rows: int
    """Rows of the live plots' window."""
    t: float
    """Run time of the last sample, s."""
    t_fail: float | None
    """Run time of a divergence or fault, s."""
    lag: float
    """How far the plant is behind its schedule, wall s."""
    disturbances: list[DisturbanceSpec]
    """Force pulses of the run (run times)."""

    def prepare(self, scenario: Scenario, test_name: str | None, running: bool) -> Scenario: ...
    def reset(self, scenario: Scenario, status: str) -> tuple[str, str | None]: ...
    def first(self) -> Chunk | None: ...
    def start(self, scenario: Scenario) -> str | None: ...
    def halt(self) -> bool: ...
    def advance(self, wall_dt: float, speed: float, scenario: Scenario,
                max_steps: int | None = None) -> tuple[Chunk | None, str | None]: ...
    def controller_for(self, scenario: Scenario, kind: str) -> tuple[ControllerSpec, str]: ...
    def set_controller(self, spec: ControllerSpec) -> None: ...
    def set_gains(self, axis: str, kp: float, kd: float) -> None: ...
    def set_reference(self, axis: str, spec: ReferenceSpec) -> None: ...
    def set_sensor(self, spec: SensorSpec) -> None: ...
    def set_disturbances(self, disturbances: list[DisturbanceSpec]) -> None: ...
    def finish(self, scenario: Scenario, samples: Chunk, status: str) -> Trace: ...
    def end_message(self, status: str) -> str: ...
    def result_extra(self) -> dict[str, Any]: ...
    def snapshot_extra(self, status: str, scenario: Scenario) -> dict[str, Any]: ...
    def current_trace(self, scenario: Scenario, samples: Chunk, status: str) -> Trace: ...
    def stability(self, scenario: Scenario, status: str) -> dict[str, Any]: ...


SIMULATOR = PlantPolicy("simulator")
"""The simulator allows every change; a discrete loop it cannot hold is a warning (``stability``), not a refusal."""


def merged_gains(scenario: Scenario, axes: tuple[str, ...], gains: dict[str, Gains | dict[str, float]]) -> tuple[
        dict[str, Gains], dict[str, Any]]:
    """(the new gains parsed, the controller with them merged in), unknown axes refused: the one
    validation every session's ``set_gains`` goes through."""
    parsed = {a: g if isinstance(g, Gains) else Gains.model_validate(g) for a, g in gains.items()}
    for a in parsed:
        if a not in axes:
            raise SessionError(f"gains: unknown axis '{a}' for model '{scenario.model}'")
    current = {a: g.model_dump() for a, g in scenario.controller.gains.items()}
    current.update({a: g.model_dump() for a, g in parsed.items()})
    return parsed, {**scenario.controller.model_dump(), "gains": current}

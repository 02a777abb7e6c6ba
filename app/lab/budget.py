"""Work budgets: how much compute one request or one job may take.

Two checks, both on the integrator's own measure of work (no physics here):

- up front, :func:`estimate_cpu_s` gives a *lower bound* of a scenario's CPU time from its integrator
  steps (periods x substeps; the adaptive ``ros2`` integrator takes at least one step per period)
  times the cheapest step cost measured for its integrator; :func:`check_up_front` refuses a
  scenario whose lower bound is already over the budget, so only the clearly hopeless are refused;
- while running, :class:`Deadline` counts the CPU seconds of the thread doing the work
  (``time.thread_time``: the compiled kernel runs in it) and ends the work once they pass the
  limit, or earlier once the progress so far projects a total more than ``PROJECTION_MARGIN``
  times the limit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from sim.scenario import Scenario

STEP_CPU_S = {"discrete": 0.5e-6, "radau": 8.0e-6, "ros2": 3.0e-6}
"""Cheapest CPU time of one integrator step (s), for the up-front lower bound: a discrete substep,
a Radau IIA step, an accepted ROS2 step of the smallest model, on a quick core (kept low on purpose: the
closed-form arm takes about 0.75 us a period, everything included, on a 2-core lab machine)."""
PROJECTION_MARGIN = 2.0
"""A running job whose progress projects more than this many times its limit ends early."""
PROJECT_AFTER_S = 5.0
"""CPU seconds a job runs before its projection is trusted."""
ADAPTIVE_STEP_CAP = 20_000
"""Adaptive steps per kernel call (a fraction of a second), so a deadline is checked that often."""


class OverBudgetError(RuntimeError):
    """The work passed (or is projected to pass) its budget."""


def integrator_steps(scenario: Scenario) -> int:
    """Integrator steps a run takes at least: periods x substeps (one step per period for ``ros2``)."""
    timing = scenario.timing
    if timing.control == "continuous" and timing.integrator == "ros2":
        return timing.n_steps
    return timing.n_steps * timing.substeps


def step_cost_s(scenario: Scenario) -> float:
    timing = scenario.timing
    return STEP_CPU_S["discrete" if timing.control == "discrete" else timing.integrator]


def estimate_cpu_s(scenario: Scenario, simulated_s: float | None = None) -> float:
    """Lower bound of the CPU seconds to run ``simulated_s`` of the scenario (default: all of it)."""
    steps = integrator_steps(scenario)
    if simulated_s is not None:
        steps = round(steps * min(1.0, simulated_s / scenario.timing.duration))
    return steps * step_cost_s(scenario)


def check_up_front(scenario: Scenario, limit_s: float, what: str = "a job", simulated_s: float | None = None) -> None:
    """Raise :class:`OverBudgetError` (naming the field to lower) when even the lower bound is over ``limit_s``."""
    estimate = estimate_cpu_s(scenario, simulated_s)
    if estimate > limit_s:
        raise OverBudgetError(
            f"timing.duration: this run needs at least {estimate:.3g} CPU s ({integrator_steps(scenario):,} integrator "
            f"steps), more than the {limit_s:g} s {what} may take; shorten it or lower rate_hz or substeps")


@dataclass
class Deadline:
    """The CPU-time limit of one piece of work, measured on the calling thread (create it there)."""

    limit_s: float
    clock: Callable[[], float] = time.thread_time
    project_after_s: float = PROJECT_AFTER_S
    start: float = field(init=False)

    def __post_init__(self) -> None:
        self.start = self.clock()

    @property
    def spent(self) -> float:
        return self.clock() - self.start

    def check(self, progress: float) -> None:
        """Raise :class:`OverBudgetError` if the limit is spent, or the ``progress`` so far (0 to 1)
        projects a total beyond ``PROJECTION_MARGIN`` x the limit."""
        spent = self.spent
        if spent > self.limit_s:
            raise OverBudgetError(f"over budget: {spent:.1f} CPU s spent, the limit is {self.limit_s:g} s "
                                  f"({progress:.1%} done)")
        if spent >= min(self.project_after_s, self.limit_s):
            projected = spent / max(progress, 1e-12)
            if projected > PROJECTION_MARGIN * self.limit_s:
                raise OverBudgetError(f"over budget: {progress:.2%} done in {spent:.1f} CPU s projects "
                                      f"{projected:.3g} s, more than the limit of {self.limit_s:g} s")

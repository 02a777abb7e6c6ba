"""The simulator: a Scenario in, a Trace out (``from sim import Scenario, run_scenario``).

The public surface is :data:`__all__`; each name is imported from its home module on first use
(:mod:`robot.lazy_exports`). Everything else is internal to the project.
"""

from typing import TYPE_CHECKING

from robot.lazy_exports import lazy_exports

if TYPE_CHECKING:
    from sim.scenario import ControllerSpec, Gains, Scenario
    from sim.simulation import run_scenario
    from sim.trace import Trace

__all__ = ["ControllerSpec", "Gains", "Scenario", "Trace", "run_scenario"]

__getattr__, __dir__ = lazy_exports(__name__, {
    "sim.scenario": ("ControllerSpec", "Gains", "Scenario"),
    "sim.simulation": ("run_scenario",),
    "sim.trace": ("Trace",),
}, __all__)

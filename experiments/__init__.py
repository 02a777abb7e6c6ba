"""Experiments built from Scenarios: the thesis's validation tests, studies, reports.

The public surface (``from experiments import load_named, run_test``) is :data:`__all__`; each name is
imported from its home module on first use (:mod:`robot.lazy_exports`). Everything else is internal.
"""

from typing import TYPE_CHECKING

from robot.lazy_exports import lazy_exports

if TYPE_CHECKING:
    from experiments.identification.identify import identify_logs
    from experiments.shipped_scenarios import load_named, scenario_names
    from experiments.validation import VALIDATION_TESTS, get_test, run_test

__all__ = ["VALIDATION_TESTS", "get_test", "identify_logs", "load_named", "run_test", "scenario_names"]

__getattr__, __dir__ = lazy_exports(__name__, {
    "experiments.shipped_scenarios": ("load_named", "scenario_names"),
    "experiments.validation": ("VALIDATION_TESTS", "get_test", "run_test"),
    "experiments.identification.identify": ("identify_logs",),
}, __all__)

"""Named scenarios shipped with the project (``experiments/scenarios/*.yaml``)."""

from __future__ import annotations

from pathlib import Path

from sim.scenario import Scenario

SCENARIO_DIR = Path(__file__).with_name("scenarios")


def scenario_names() -> list[str]:
    """Names of the shipped scenarios.

    Returns
    -------
    list of str
        The file stems under ``experiments/scenarios/``, sorted; each loads with :func:`load_named`.
    """
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def load_named(name: str) -> Scenario:
    """Load a shipped scenario by name (file stem).

    Parameters
    ----------
    name : str
        One of :func:`scenario_names`.

    Returns
    -------
    Scenario
        The validated scenario.

    Raises
    ------
    KeyError
        No shipped scenario has that name (the message lists them).
    """
    path = SCENARIO_DIR / f"{name}.yaml"
    if not path.exists():
        raise KeyError(f"no scenario named {name!r}; known: {', '.join(scenario_names())}")
    return Scenario.load(path)

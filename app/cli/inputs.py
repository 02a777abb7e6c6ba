"""Reading the command line's inputs: scenario references, number lists and parameter overlay files; each
problem a :class:`~app.cli.errors.UserError` naming the option."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from app.cli.errors import UserError

if TYPE_CHECKING:
    from sim.scenario import Scenario


def load_scenario(ref: str) -> Scenario:
    """The scenario in the file ``ref`` (YAML or JSON) or the shipped scenario named ``ref``."""
    from pydantic import ValidationError

    from experiments.shipped_scenarios import load_named, scenario_names
    from sim.scenario import Scenario, describe_validation_error

    path = Path(ref)
    try:
        if path.exists():
            return Scenario.load(path)
        if ref in scenario_names():
            return load_named(ref)
    except ValidationError as exc:
        raise UserError(f"{ref}: {describe_validation_error(exc)}") from None
    except (ValueError, OSError) as exc:
        raise UserError(f"{ref}: {exc}") from None
    raise UserError(f"{ref}: no such file, and not a shipped scenario ({', '.join(scenario_names())})")


def comma_floats(text: str, n: int, what: str) -> tuple[float, ...]:
    """The ``n`` comma-separated numbers of ``text`` (the option ``what``'s value)."""
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        values = ()
    if len(values) != n:
        raise UserError(f"{what}: give {n} comma-separated numbers, got {text!r}")
    return values


def overrides_file(ref: str | None, what: str) -> dict | None:
    """A params overlay YAML (dotted keys), ``default`` for the params file as is, or None."""
    import yaml

    if ref is None:
        return None
    if ref == "default":
        return {}
    try:
        data = yaml.safe_load(Path(ref).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise UserError(f"{what}: cannot read {ref}: {exc}") from None
    if not isinstance(data, dict):
        raise UserError(f"{what}: {ref} must hold a mapping of dotted parameter keys")
    return data

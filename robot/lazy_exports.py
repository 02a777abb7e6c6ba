"""The public names of a package's curated ``__init__``, imported from their home modules on first use.

Convention of every package (robot, sim, experiments, app): its ``__init__`` lists in ``__all__`` what a
user imports (``from sim import Scenario, run_scenario``); every other module is internal, its own
``__all__`` (where it has one) naming what the rest of the project may use. The package's names are the
real objects, not copies: the first ``sim.Scenario`` imports :mod:`sim.scenario` and returns its class,
so ``import sim.kernel`` does not pay for the scenario's imports.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any


def lazy_exports(package: str, homes: Mapping[str, Sequence[str]],
                 public: Sequence[str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module-level ``__getattr__`` and ``__dir__`` of a package's curated ``__init__``.

    Parameters
    ----------
    package : str
        The package's dotted name (its ``__name__``).
    homes : Mapping[str, Sequence[str]]
        Home module (dotted name) -> the public names defined there.
    public : Sequence[str]
        The package's ``__all__``; it must list exactly the names of ``homes``.

    Returns
    -------
    tuple of (callable, callable)
        ``__getattr__(name)``, which imports ``name`` from its home, caches it in the package's namespace
        and returns it (``AttributeError`` for any other name), and ``__dir__()``.

    Raises
    ------
    ValueError
        When ``public`` and ``homes`` do not name the same objects.
    """
    where = {name: module for module, names in homes.items() for name in names}
    if sorted(where) != sorted(public):
        raise ValueError(f"{package}: __all__ {sorted(public)} and the homes' names {sorted(where)} differ")
    namespace = sys.modules[package].__dict__

    def attribute(name: str) -> Any:
        try:
            module = where[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def listing() -> list[str]:
        return sorted({*namespace, *where})

    return attribute, listing

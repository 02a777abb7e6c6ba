"""Each package's public surface: every name in its ``__all__`` exists, is the real object of its home module,
and every callable among them has a numpydoc docstring whose Parameters section lists every parameter
(and a Returns section for a function that returns something), checked by numpydoc's own validator.
"""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys
from pathlib import Path

import pytest
from numpydoc.validate import validate

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("robot", "sim", "experiments", "app")
CHECKED = ("GL08", "PR01", "PR02", "PR07", "RT01")
"""numpydoc's codes held: no docstring, a parameter not documented, a documented parameter that does not
exist, a parameter without a description, no Returns section (functions only)."""


def _public(package: str) -> list[str]:
    return list(importlib.import_module(package).__all__)


def _surface() -> list[tuple[str, str]]:
    return [(package, name) for package in PACKAGES for name in _public(package)]


def docstring_problems(obj: object, path: str) -> list[str]:
    """numpydoc's :data:`CHECKED` errors of ``obj`` (importable as ``path``), one line each."""
    problems = [f"{code}: {message}" for code, message in validate(path)["errors"] if code in CHECKED]
    if inspect.isclass(obj):  # the constructor's parameters, documented on the class
        problems = [p for p in problems if not p.startswith("RT01")]
    return problems


@pytest.mark.parametrize("package", PACKAGES)
def test_every_package_has_a_curated_all(package: str) -> None:
    names = _public(package)
    assert names and names == sorted(names), f"{package}.__all__ is empty or not sorted: {names}"


@pytest.mark.parametrize(("package", "name"), _surface())
def test_a_public_name_is_the_real_object_of_its_home(package: str, name: str) -> None:
    obj = getattr(importlib.import_module(package), name)
    if inspect.isclass(obj) or inspect.isfunction(obj):
        home = importlib.import_module(obj.__module__)
        assert getattr(home, obj.__qualname__) is obj, f"{package}.{name} is not {obj.__module__}.{obj.__qualname__}"
        assert obj.__module__.split(".")[0] == package


def _callables() -> list[tuple[str, str]]:
    """The public names that are callables (values, such as ``robot.AXES``, are documented in their home)."""
    return [(p, n) for p, n in _surface() if callable(getattr(importlib.import_module(p), n))]


def test_the_surface_has_callables_and_its_values_are_tables() -> None:
    values = sorted(set(_surface()) - set(_callables()))
    assert _callables() and all(isinstance(getattr(importlib.import_module(p), n), dict | tuple) for p, n in values)


@pytest.mark.parametrize(("package", "name"), _callables())
def test_a_public_callable_has_a_numpydoc_docstring(package: str, name: str) -> None:
    obj = getattr(importlib.import_module(package), name)
    problems = docstring_problems(obj, f"{obj.__module__}.{obj.__qualname__}")
    assert not problems, f"{package}.{name}:\n" + "\n".join(problems)


def test_importing_the_packages_imports_none_of_their_modules() -> None:
    """The curated ``__init__``s are cheap: importing all four loads no public name's home module."""
    code = ("import sys, robot, sim, experiments, app\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('robot', 'sim', 'experiments', 'app')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT).stdout
    assert eval(out) == ["app", "experiments", "robot", "robot.lazy_exports", "sim"]


def test_the_docstring_check_sees_a_missing_parameter(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A function whose Parameters section leaves one out, or names one it does not take, fails; a complete one passes."""
    (tmp_path / "surface_probe.py").write_text('''
def complete(speed: float, axis: str) -> float:
    """Scale a speed.

    Parameters
    ----------
    speed : float
        The speed (m/s).
    axis : str
        The axis it moves.

    Returns
    -------
    float
        Twice the speed (m/s).
    """
    return 2 * speed


def missing(speed: float, axis: str) -> float:
    """Scale a speed.

    Parameters
    ----------
    speed : float
        The speed (m/s).
    rate : float
        Not a parameter.

    Returns
    -------
    float
        Twice the speed (m/s).
    """
    return 2 * speed
''')
    monkeypatch.syspath_prepend(str(tmp_path))
    import surface_probe

    assert docstring_problems(surface_probe.complete, "surface_probe.complete") == []
    codes = {p.split(":")[0] for p in docstring_problems(surface_probe.missing, "surface_probe.missing")}
    assert codes == {"PR01", "PR02"}

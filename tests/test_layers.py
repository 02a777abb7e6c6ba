"""The layers hold: every import in the source tree, read with ``ast`` (module level and inside functions).

params -> robot -> sim -> experiments -> app, and inside app the REST API and the console
both use the lab and never each other. A rule names a package (a dotted prefix) and the
packages it must not import.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("robot", "sim", "experiments", "app")

RULES: dict[str, tuple[str, ...]] = {
    "robot": ("sim", "experiments", "app"),
    "sim": ("experiments", "app"),
    "experiments": ("app",),
    "app.api": ("app.console",),
    "app.console": ("app.api",),
    "app.lab": ("app.api", "app.console", "app.server", "app.cli"),
}
"""package -> the packages it may not import (the package itself and everything under it)."""


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, root: Path) -> list[tuple[int, str]]:
    """(line, imported module) of every import statement in ``path``; relative imports resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = _module_name(path, root).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join([*package[: len(package) - node.level + 1], *([base] if base else [])])
            out.append((node.lineno, base))
            out += [(node.lineno, f"{base}.{a.name}") for a in node.names if a.name != "*"]
    return out


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def violations(root: Path = ROOT, rules: dict[str, tuple[str, ...]] = RULES) -> list[str]:
    """``file:line imports module`` for every import a rule forbids."""
    found: list[tuple[str, str]] = []
    for top in PACKAGES:
        for path in sorted((root / top).rglob("*.py")):
            name = _module_name(path, root)
            for line, imported in _imports(path, root):
                for package, forbidden in rules.items():
                    if _within(name, package) and any(_within(imported, f) for f in forbidden):
                        found.append((f"{path.relative_to(root)}:{line}", f"imports {imported} ({package} may not)"))
    first = {where: what for where, what in sorted(found, reverse=True)}
    return [f"{where} {what}" for where, what in sorted(first.items())]


def test_no_layer_is_crossed() -> None:
    bad = violations()
    assert not bad, "layer violations:\n" + "\n".join(bad)


@pytest.mark.parametrize(("source", "module", "expected"), [
    ("from sim.scenario import Scenario\n", "robot/x.py", True),
    ("def f():\n    import experiments.tuning\n", "sim/y.py", True),
    ("from app.console.gui import x\n", "app/api/z.py", True),
    ("from ..console import gui\n", "app/api/z.py", True),
    ("from robot.model import load_model\n", "sim/y.py", False),
    ("from app.lab.session import LiveSession\n", "app/console/w.py", False),
])
def test_the_check_sees_a_crossing(tmp_path: Path, source: str, module: str, expected: bool) -> None:
    """The check flags a forbidden import (top level, in a function, relative) and lets an allowed one pass."""
    f = tmp_path / module
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text(source)
    assert bool(violations(tmp_path)) is expected

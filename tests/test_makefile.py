"""The Makefile's targets exist and their recipes name things that are there: ``make -n`` prints each
target's commands (nothing is run), and every command is checked: an executable that exists, a Python
script in the tree, a module that imports, an ``mmlab`` subcommand the CLI has, and pytest options whose
plugin is installed."""

from __future__ import annotations

import argparse
import importlib.util
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TARGETS = ("run", "test", "test-realtime", "lint", "mutation", "validate", "bench", "clean")
PYTEST_PLUGIN_OPTIONS = {"-n": "xdist", "--dist": "xdist", "--count": "pytest_repeat", "--timeout": "pytest_timeout"}
"""pytest options that come from a plugin, and the plugin's module."""

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")


def _subcommands() -> set[str]:
    from app.cli import build_parser

    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return set(action.choices)


def command_problems(line: str, root: Path) -> list[str]:
    """What is wrong with one recipe line of the Makefile in ``root`` (empty: nothing)."""
    words = shlex.split(line)
    if not words:
        return []
    exe = words[0]
    path = Path(exe) if "/" in exe else None
    if path is not None and not (path.is_absolute() or path.exists()):
        path = root / path
    if path is not None and not os.access(path, os.X_OK):
        return [f"{line}: {exe} is not an executable"]
    if path is None and shutil.which(exe) is None:
        return [f"{line}: {exe} is not on PATH"]
    name = Path(exe).name
    problems: list[str] = []
    if name.startswith("python") and len(words) > 1:
        if words[1] == "-m":
            module = words[2]
            if importlib.util.find_spec(module) is None:
                problems.append(f"{line}: no module {module}")
            if module == "pytest":
                problems += [f"{line}: {opt} needs {plugin}, not installed" for opt, plugin in PYTEST_PLUGIN_OPTIONS.items()
                             if any(w == opt or w.startswith(opt + "=") for w in words[3:])
                             and importlib.util.find_spec(plugin) is None]
        elif words[1].endswith(".py") and not (root / words[1]).is_file():
            problems.append(f"{line}: no script {words[1]}")
    elif name == "mmlab" and len(words) > 1 and words[1] not in _subcommands():
        problems.append(f"{line}: mmlab has no subcommand {words[1]}")
    return problems


def _fake_venv(tmp: Path) -> Path:
    """A $(VENV) whose tools are this interpreter's, stamped as installed (so make -n skips the install)."""
    venv = tmp / "venv"
    (venv / "bin").mkdir(parents=True)
    here = Path(sys.executable).parent
    for tool in ("python", "mmlab", "ruff"):
        real = here / tool if (here / tool).exists() else shutil.which(tool)
        if real is not None:
            (venv / "bin" / tool).symlink_to(real)
    stamp = venv / ".installed"
    stamp.touch()
    later = (ROOT / "pyproject.toml").stat().st_mtime + 1.0
    os.utime(stamp, (later, later))
    return venv


def _recipe(target: str, venv: Path) -> list[str]:
    done = subprocess.run(["make", "-n", "-s", "-C", str(ROOT), target, f"VENV={venv}"], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, f"make -n {target}: {done.stderr}"
    return [line for line in done.stdout.splitlines() if line.strip()]


@pytest.mark.parametrize("target", TARGETS)
def test_each_target_exists_and_its_recipe_names_real_things(target: str, tmp_path: Path) -> None:
    venv = _fake_venv(tmp_path)
    lines = _recipe(target, venv)
    assert lines, f"make {target} does nothing"
    problems = [p for line in lines for p in command_problems(line, ROOT)]
    assert not problems, problems


def test_make_test_runs_the_linter_and_the_suite_in_parallel(tmp_path: Path) -> None:
    lines = _recipe("test", _fake_venv(tmp_path))
    assert any(line.split()[1:3] == ["check", "."] for line in lines if line.split()[0].endswith("ruff"))
    pytest_line = next(line for line in lines if " -m pytest" in line)
    assert " -n " in pytest_line and "--dist" in pytest_line


def test_the_check_finds_a_broken_recipe(tmp_path: Path) -> None:
    """The checks can fail: a missing script, a missing module, an unknown subcommand, a tool not there."""
    venv = _fake_venv(tmp_path)
    py, mmlab = venv / "bin" / "python", venv / "bin" / "mmlab"
    broken = [f"{py} bench/no_such_bench.py", f"{py} -m no_such_module_0123", f"{mmlab} no-such-command",
              "no-such-tool-0123 --flag", f"{venv}/bin/missing-tool x"]
    for line in broken:
        assert command_problems(line, ROOT), line
    assert command_problems(f"{py} -m pytest -q", ROOT) == []

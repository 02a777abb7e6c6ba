"""docs/interop.md's commands, run as written: every `sh` line and `python` block that can run here.

`bash` blocks (ROS 2) are not run. A block that imports an engine not
installed here, or a `check_urdf` line without urdfdom, is skipped and
counted; at least the export and cross-check lines always run.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

from tests.support.ci import in_ci

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "interop.md"
ENGINES = {"mujoco": "mujoco", "pydrake": "pydrake"}


def _blocks() -> list[tuple[str, str]]:
    return re.findall(r"^```(\w+)\n(.*?)^```", PAGE.read_text(), flags=re.S | re.M)


def _run(argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MMLAB_SKIP_WARMUP": "1"}
    return subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_the_pages_commands_run_as_written(tmp_path: Path) -> None:
    blocks = _blocks()
    assert {kind for kind, _ in blocks} >= {"sh", "python", "bash"}
    ran, skipped = [], []
    for kind, text in blocks:
        if kind == "sh":
            for line in filter(None, (x.strip() for x in text.splitlines())):
                words = shlex.split(line)
                if words[0] == "mmlab":
                    argv = [sys.executable, "-m", "app.cli", *words[1:]]
                elif words[0] == "check_urdf" and shutil.which("check_urdf"):
                    argv = words
                else:
                    assert words[0] == "check_urdf", f"unexpected command in a sh block: {line}"
                    skipped.append(line)
                    continue
                out = _run(argv, tmp_path)
                assert out.returncode == 0, f"{line}: {out.stderr[-2000:]}"
                if words[0] == "check_urdf":
                    assert "Successfully Parsed" in out.stdout
                ran.append(line)
        elif kind == "python":
            needs = [mod for key, mod in ENGINES.items() if re.search(rf"^\s*(import|from) {key}\b", text, re.M)]
            if any(importlib.util.find_spec(m) is None for m in needs):
                skipped.append(text[:40])
                continue
            out = _run([sys.executable, "-c", text], tmp_path)
            assert out.returncode == 0, f"python block failed:\n{text}\n{out.stderr[-2000:]}"
            assert out.stdout.strip(), "a python block printed nothing"
            ran.append(text[:40])
    assert sum(r.startswith("mmlab export") for r in ran) >= 5 and sum(r.startswith("mmlab crosscheck") for r in ran) >= 1
    assert not (skipped and in_ci()), f"in CI every block runs (.ci/run installs the tools); left out: {skipped}"
    assert (tmp_path / "mm.urdf").exists() and (tmp_path / "thesis_arm.urdf").exists()


def test_the_readme_points_to_the_page() -> None:
    assert "docs/interop.md" in (ROOT / "README.md").read_text()

"""bench/mutation_check.py plants each bug where it says, once, and only there (the slow run is `make mutation`)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "bench" / "mutation_check.py"


def _module():
    spec = importlib.util.spec_from_file_location("mutation_check", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["mutation_check"] = module
    spec.loader.exec_module(module)
    return module


mc = _module()


@pytest.mark.parametrize("mutant", mc.MUTANTS, ids=lambda m: m.key)
def test_each_mutant_changes_its_file_in_one_place(mutant, tmp_path: Path) -> None:
    target = tmp_path / mutant.path
    target.parent.mkdir(parents=True)
    original = (ROOT / mutant.path).read_text()
    target.write_text(original)
    mc.apply(mutant, tmp_path)
    changed = target.read_text()
    assert changed != original and mutant.new in changed
    assert changed.replace(mutant.new, mutant.old, 1) == original  # that one place, nothing else
    for path in mutant.tests:
        assert path.startswith("-") or not path.startswith("tests/") or (ROOT / path).exists(), path


def test_a_mutant_whose_text_is_gone_is_refused(tmp_path: Path) -> None:
    stale = mc.Mutant("X1", "text no longer in the file", "sim/metrics.py", "no such line", "x", ["tests/test_metrics.py"])
    (tmp_path / "sim").mkdir()
    (tmp_path / "sim" / "metrics.py").write_text((ROOT / "sim" / "metrics.py").read_text())
    with pytest.raises(ValueError, match="occurs 0 times"):
        mc.apply(stale, tmp_path)


def test_the_copy_leaves_the_source_alone_and_the_keys_are_unique(tmp_path: Path) -> None:
    assert len({m.key for m in mc.MUTANTS}) == len(mc.MUTANTS)
    tree = tmp_path / "tree"
    mc.fresh_copy(ROOT, tree)
    assert not (tree / ".git").exists() and (tree / "sim" / "metrics.py").exists()
    mc.apply(mc.MUTANTS[0], tree)
    assert mc.MUTANTS[0].old in (ROOT / mc.MUTANTS[0].path).read_text()


def test_list_prints_the_table() -> None:
    out = subprocess.run([sys.executable, str(SCRIPT), "--list"], capture_output=True, text=True, check=True).stdout
    assert [line.split()[0] for line in out.splitlines()] == [m.key for m in mc.MUTANTS]

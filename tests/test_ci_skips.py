"""In CI a missing optional tool fails the suite instead of skipping its tests (tests/conftest.py's hooks)."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest_plugins = ("pytester",)

ROOT = Path(__file__).resolve().parents[1]
TESTS = '''
import pytest

def test_tool_missing():
    pytest.skip("the frobnicator is not installed")

def test_privilege_missing():
    pytest.skip("cannot mount a tmpfs here: permission denied")

def test_plain():
    assert True
'''
MODULE_SKIP = '''
import pytest
pytest.importorskip("a_module_that_is_not_there_0123")

def test_never_collected():
    pass
'''


def _run(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch, ci: str | None) -> pytest.RunResult:
    if ci is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", ci)
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    monkeypatch.setenv("MMLAB_SKIP_WARMUP", "1")
    pytester.makeconftest("from tests.conftest import pytest_make_collect_report, pytest_runtest_makereport  # noqa: F401")
    pytester.makepyfile(test_tools=TESTS, test_module_skip=MODULE_SKIP)
    # (a collection error interrupts a session: carry on here, to see every outcome)
    return pytester.runpytest_subprocess("-p", "no:cacheprovider", "-rA", "--continue-on-collection-errors")


def test_outside_ci_a_missing_tool_skips(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    result = _run(pytester, monkeypatch, None)
    result.assert_outcomes(passed=1, skipped=3)


@pytest.mark.parametrize("ci", ["true", "1"])
def test_in_ci_a_missing_tool_fails_loudly(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch, ci: str) -> None:
    result = _run(pytester, monkeypatch, ci)
    outcomes = result.parseoutcomes()
    # the missing tool's test fails, the module that cannot import its tool is an error; a missing privilege skips
    assert outcomes.get("failed") == 1 and outcomes.get("errors", outcomes.get("error")) == 1, outcomes
    assert outcomes.get("passed") == 1 and outcomes.get("skipped") == 1, outcomes
    result.stdout.fnmatch_lines(["*skipped in CI (CI=*): the frobnicator is not installed*"])
    assert "a broken CI image" in result.stdout.str() and result.ret != 0


def test_ci_false_is_not_ci(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    _run(pytester, monkeypatch, "false").assert_outcomes(passed=1, skipped=3)

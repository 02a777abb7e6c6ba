"""The load bench refuses unbounded or meaningless options before it starts anything."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REST_LOAD = Path(__file__).resolve().parents[1] / "bench" / "rest_load.py"


@pytest.mark.parametrize(("args", "named"), [
    (["--rate", "nan"], "--rate"),
    (["--rate", "5000"], "--rate"),
    (["--sessions", "0"], "--sessions"),
    (["--sessions", "1000"], "--sessions"),
    (["--seconds", "inf"], "--seconds"),
    (["--timeout", "-1"], "--timeout"),
    (["--find-max", "--steps", "4,x"], "--steps"),
    (["--find-max", "--steps", "4,100"], "--steps"),
])
def test_rest_load_refuses_bad_options(args: list[str], named: str) -> None:
    done = subprocess.run([sys.executable, str(REST_LOAD), *args], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    last = done.stderr.strip().splitlines()[-1]
    assert named in last, last

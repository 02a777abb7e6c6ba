"""The benches refuse unbounded or meaningless options before it starts anything."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.mark.parametrize(("script", "args", "named"), [
    ("rest_load", ["--rate", "nan"], "--rate"),
    ("rest_load", ["--rate", "5000"], "--rate"),
    ("rest_load", ["--sessions", "0"], "--sessions"),
    ("rest_load", ["--sessions", "1000"], "--sessions"),
    ("rest_load", ["--seconds", "inf"], "--seconds"),
    ("rest_load", ["--timeout", "-1"], "--timeout"),
    ("rest_load", ["--find-max", "--steps", "4,x"], "--steps"),
    ("rest_load", ["--find-max", "--steps", "4,100"], "--steps"),
    ("sessions_load", ["--sessions", "-3"], "--sessions"),
    ("sessions_load", ["--switch-interval", "0"], "--switch-interval"),
    ("console_latency", ["--trials", "ten"], "--trials"),
    ("console_latency", ["--gap", "-inf"], "--gap"),
    ("bad_input", ["--rounds", "0"], "--rounds"),
    ("hardware_loop", ["--rate", "nan"], "--rate"),
    ("hardware_loop", ["--seconds", "1e9"], "--seconds"),
    ("abuse", ["--seconds", "nan"], "--seconds"),
    ("abuse", ["--only", "7"], "--only"),
])
def test_bench_refuses_bad_options(script: str, args: list[str], named: str) -> None:
    done = subprocess.run([sys.executable, str(BENCH / f"{script}.py"), *args], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    last = done.stderr.strip().splitlines()[-1]
    assert named in last, last

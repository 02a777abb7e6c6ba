"""``--scheduler tcp://...`` against a real ``dask scheduler`` and ``dask worker`` (separate processes, 127.0.0.1).

The command line gets only the address (no client object of the test), as a
user would give it; results must equal the ones computed in this process.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from app.cli import main

ROOT = Path(__file__).resolve().parents[2]
"""The repository root: the workers import this tree, not an installed copy."""
DASK = shutil.which("dask", path=str(Path(sys.executable).parent)) or shutil.which("dask")


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    if DASK is None:
        pytest.skip("the dask command is not installed")
    tmp = tmp_path_factory.mktemp("dask")
    info = tmp / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(info)], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        procs.append(subprocess.Popen([DASK, "worker", address, "--nworkers", "1", "--nthreads", "2",
                                       "--no-dashboard", "--host", "127.0.0.1"], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, set_as_default=False, timeout=60) as probe:
            probe.wait_for_workers(1, timeout=120)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_tune_on_a_real_cluster_matches_local(scheduler: str, tmp_path: Path) -> None:
    common = ["tune", "--axis", "shoulder", "--points", "4", "--rounds", "1", "--duration", "1.0", "--chunk", "4"]
    assert main([*common, "--scheduler", scheduler, "--out", str(tmp_path / "dask")]) == 0
    assert main([*common, "--inline", "--out", str(tmp_path / "local")]) == 0
    a = json.loads((tmp_path / "dask" / "best_gains_pd.json").read_text())
    b = json.loads((tmp_path / "local" / "best_gains_pd.json").read_text())
    assert a == b


def test_robustness_on_a_real_cluster_matches_local(scheduler: str, tmp_path: Path) -> None:
    overlay = tmp_path / "identified.yaml"
    overlay.write_text(yaml.safe_dump({"arm.m2": 0.64, "base.linear_friction": 11.9}))
    common = ["robustness", "--samples", "1", "--levels", "20", "--identified", str(overlay), "--quiet"]
    assert main([*common, "--scheduler", scheduler, "--out", str(tmp_path / "dask")]) == 0
    assert main([*common, "--out", str(tmp_path / "local")]) == 0
    a = (tmp_path / "dask" / "runs.csv").read_text()
    b = (tmp_path / "local" / "runs.csv").read_text()
    assert a == b and len(a.splitlines()) == 1 + 3 * (1 + 2 + 2 * 2)

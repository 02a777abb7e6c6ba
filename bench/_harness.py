"""Shared by the bench scripts: an mmlab server in this process (loopback, free ports, temp data dir), and the
sleep-loop baseline (how late a sleeping thread wakes on this machine now)."""

from __future__ import annotations

import os
import socket
import statistics
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import uvicorn
from fastapi import FastAPI

from app.lab.store import RunStore
from app.server import create_app, uvicorn_config
from app.settings import Settings

TOKEN = "bench-instructor-token"
INSTRUCTOR = {"Authorization": f"Bearer {TOKEN}"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def running_server(**settings: object) -> Iterator[tuple[str, FastAPI]]:
    """Start uvicorn in a thread, built as ``mmlab serve`` builds it; yields (base URL, app); stops it on exit
    (data in a temporary folder unless ``data_dir`` is given; other settings from ``MMLAB_*``)."""
    with tempfile.TemporaryDirectory(prefix="mmlab-bench-") as data:
        port = free_port()
        settings.setdefault("data_dir", Path(data))
        options = Settings.from_env(port=port, viser_port=0, instructor_token=TOKEN, **settings)
        app = create_app(options)
        server = uvicorn.Server(uvicorn_config(app, options, log_level="warning"))
        thread = threading.Thread(target=server.run, name="bench-uvicorn", daemon=True)
        thread.start()
        deadline = time.monotonic() + 30.0
        while not server.started:
            if time.monotonic() > deadline or not thread.is_alive():
                raise RuntimeError("the server did not start")
            time.sleep(0.05)
        try:
            yield f"http://127.0.0.1:{port}", app
        finally:
            server.should_exit = True
            thread.join(15.0)


def percentile(values: list[float], q: float) -> float:
    """q-th percentile (0-100) by nearest rank; nan when empty."""
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q / 100.0 * (len(ordered) - 1))))]


def process_cpu(pid: int | None) -> float:
    """CPU seconds (user + system) another process has used so far (Linux /proc); 0 for None."""
    if pid is None:
        return 0.0
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_mb() -> float:
    """This process's resident set size (MB, from /proc/self/status; nan where there is none)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def max_size_run(store: RunStore) -> str:
    """Store a run of the largest size a run may have (2,000,000 samples of the whole robot, random signals:
    they compress as badly as real ones); its id."""
    import numpy as np

    from app.lab.session import default_scenario
    from robot.model.axes import ACTUATORS, AXES
    from sim.scenario import MAX_SAMPLES, Scenario
    from sim.trace import Trace

    n = MAX_SAMPLES
    scenario = Scenario.model_validate({**default_scenario().model_dump(), "timing": {"duration": (n - 1) / 1000.0,
                                                                                     "rate_hz": 1000.0}})
    nv, nu = len(AXES[scenario.model]), len(ACTUATORS[scenario.model])
    rng = np.random.default_rng(0)
    trace = Trace(scenario=scenario, axes=AXES[scenario.model], actuators=ACTUATORS[scenario.model],
                  t=np.arange(n) * 1e-3, position=rng.standard_normal((n, nv)), velocity=rng.standard_normal((n, nv)),
                  base_xy=rng.standard_normal((n, 2)), reference=rng.standard_normal((n, nv)),
                  reference_velocity=rng.standard_normal((n, nv)), measured=rng.standard_normal((n, nv)),
                  generalized_force=rng.standard_normal((n, nv)), actuator=rng.standard_normal((n, nu)))
    return store.add(trace)


class SleepLoop:
    """A thread sleeping 10 ms at a time: how late each wake-up is (s), the machine's own delay."""

    def __init__(self) -> None:
        self.late: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        last = time.perf_counter()
        while not self._stop.is_set():
            time.sleep(0.01)
            now = time.perf_counter()
            self.late.append(now - last - 0.01)
            last = now

    def __enter__(self) -> SleepLoop:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def summary(self) -> str:
        if not self.late:
            return "no samples"
        ordered = sorted(self.late)
        p99 = ordered[min(len(ordered) - 1, round(0.99 * (len(ordered) - 1)))]
        return f"median {1e3 * statistics.median(ordered):.2f} ms, p99 {1e3 * p99:.1f} ms late ({len(ordered)} wake-ups)"

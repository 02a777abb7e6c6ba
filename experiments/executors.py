"""Where sweep chunks run: in this process, in local worker processes, or on a Dask cluster.

A task is one chunk of candidates of one :class:`sim.batch.AxisTuningProblem`;
its result is the ``evaluate_gains`` rows. Every executor yields
``(chunk index, rows, CPU seconds)`` as chunks finish (any order), and each chunk is
computed by the same deterministic kernel, so the results do not depend on
the executor (tests check local against Dask).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures import as_completed as as_completed_local
from multiprocessing import get_context
from typing import Any, Protocol

import numpy as np

from sim.batch import ROWS, AxisTuningProblem, evaluate_gains
from sim.law_tuning import evaluate_law_gains

Chunk = tuple[np.ndarray, np.ndarray]
"""(kp, kd) arrays of one task."""


def evaluate_chunk(problem: AxisTuningProblem, kp: np.ndarray, kd: np.ndarray) -> np.ndarray:
    """``evaluate_gains`` rows of one chunk (the function every executor ships; a custom law's candidates by
    :func:`sim.law_tuning.evaluate_law_gains`).

    Candidates are shuffled (fixed permutation) before the parallel loop and
    put back after: a grid's costly high-gain points sit together, and
    numba's prange splits candidates into contiguous blocks per thread.
    Candidates are independent, so the rows do not depend on the order.
    """
    kp = np.asarray(kp, dtype=float)
    kd = np.asarray(kd, dtype=float)
    perm = np.random.default_rng(12345).permutation(kp.shape[0])
    out = np.empty((kp.shape[0], ROWS))
    evaluate = evaluate_law_gains if problem.controller == "custom" else evaluate_gains
    out[perm] = evaluate(problem, kp[perm], kd[perm])
    return out


def timed_chunk(problem: AxisTuningProblem, kp: np.ndarray, kd: np.ndarray) -> tuple[np.ndarray, float]:
    """(rows, CPU seconds of the evaluating process, all its threads) of one chunk."""
    c0 = time.process_time()
    rows = evaluate_chunk(problem, kp, kd)
    return rows, time.process_time() - c0


def _init_worker(threads: int) -> None:
    """Pin numba's thread count in a worker so workers x threads matches the cores."""
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))


class SweepExecutor(Protocol):
    """Runs chunks and yields ``(index, rows, cpu_s)`` as they finish (cpu_s: CPU seconds spent on the chunk)."""

    name: str

    def run(self, problem: AxisTuningProblem, chunks: Sequence[Chunk]) -> Iterator[tuple[int, np.ndarray, float]]: ...

    def map(self, fn: Callable[..., Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]: ...

    def close(self) -> None: ...


class InlineExecutor:
    """Chunks one after the other in this process (numba threads use every core)."""

    name = "inline"

    def map(self, fn: Callable[..., Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """``(index, fn(item))`` for each item, in order."""
        for i, item in enumerate(items):
            yield i, fn(item)

    def run(self, problem: AxisTuningProblem, chunks: Sequence[Chunk]) -> Iterator[tuple[int, np.ndarray, float]]:
        for i, (kp, kd) in enumerate(chunks):
            yield i, *timed_chunk(problem, kp, kd)

    def close(self) -> None:
        pass


class ProcessExecutor:
    """A pool of local worker processes (spawned, so numba's threads are never forked).

    ``workers`` defaults to the number of cores; each worker runs
    ``cores // workers`` numba threads. At most ``2 x workers`` chunks are in
    flight, so a stop loses little work.
    """

    name = "processes"

    def __init__(self, workers: int | None = None) -> None:
        cores = os.cpu_count() or 1
        self.workers = max(1, workers or cores)
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=get_context("spawn"),
                                         initializer=_init_worker, initargs=(max(1, cores // self.workers),))

    def map(self, fn: Callable[..., Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """``(index, fn(item))`` as the worker processes finish them (any order)."""
        futures = {self._pool.submit(fn, item): i for i, item in enumerate(items)}
        try:
            for fut in as_completed_local(futures):
                yield futures[fut], fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def run(self, problem: AxisTuningProblem, chunks: Sequence[Chunk]) -> Iterator[tuple[int, np.ndarray, float]]:
        pending: dict[Future[tuple[np.ndarray, float]], int] = {}
        todo = iter(enumerate(chunks))
        try:
            while True:
                while len(pending) < 2 * self.workers:
                    item = next(todo, None)
                    if item is None:
                        break
                    i, (kp, kd) = item
                    pending[self._pool.submit(timed_chunk, problem, kp, kd)] = i
                if not pending:
                    return
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield pending.pop(fut), *fut.result()
        finally:
            for fut in pending:
                fut.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """Chunks as tasks on a Dask distributed cluster (``tcp://host:port`` or a ``Client``)."""

    name = "dask"

    def __init__(self, scheduler: str | Any) -> None:
        from distributed import Client

        if isinstance(scheduler, str):
            self._client = Client(scheduler, set_as_default=False)
            self._owned = True
        else:
            self._client = scheduler
            self._owned = False

    def run(self, problem: AxisTuningProblem, chunks: Sequence[Chunk]) -> Iterator[tuple[int, np.ndarray, float]]:
        from distributed import as_completed

        futures = {self._client.submit(timed_chunk, problem, kp, kd, pure=False): i for i, (kp, kd) in enumerate(chunks)}
        try:
            # The client is not the default one (set_as_default=False): name its loop, or
            # as_completed looks for a default client and finds none.
            for fut in as_completed(futures, loop=self._client.loop):
                rows, cpu = fut.result()
                yield futures[fut], np.asarray(rows), float(cpu)
        finally:
            for fut in futures:
                fut.cancel()

    def map(self, fn: Callable[..., Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """``(index, fn(item))`` as the cluster's workers finish them (any order)."""
        from distributed import as_completed

        futures = {self._client.submit(fn, item, pure=False): i for i, item in enumerate(items)}
        try:
            for fut in as_completed(futures, loop=self._client.loop):
                yield futures[fut], fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self) -> None:
        if self._owned:
            self._client.close()


def make_executor(scheduler: str | None = None, workers: int | None = None, kind: str = "processes") -> SweepExecutor:
    """Dask when ``scheduler`` is given, else local processes (``kind="processes"``) or this process (``"inline"``)."""
    if scheduler:
        if not scheduler.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
            raise ValueError(f"scheduler: expected an address like tcp://host:8786, got {scheduler!r}")
        return DaskExecutor(scheduler)
    if kind == "inline":
        return InlineExecutor()
    if kind == "processes":
        return ProcessExecutor(workers)
    raise ValueError(f"executor: unknown kind {kind!r}; choose inline or processes")

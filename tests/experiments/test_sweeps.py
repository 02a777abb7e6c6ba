"""Sweep storage, resumption and executor parity (tiny grids, short runs)."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest

import experiments.executors as ex
from experiments.heatmaps import itae_heatmap
from experiments.sweep_store import SweepStore
from experiments.tuning import SweepStoppedError, TuningSpec, tune_axis

SPEC = TuningSpec(axis="shoulder", controller="pd", kp_max=3000.0, kd_max=300.0, kp_points=6, kd_points=5, rounds=2,
                  duration=1.5)


def _all_points(store: SweepStore, sweep_id: int) -> dict[tuple[float, float], float]:
    p = store.points(sweep_id)
    return {(k, d): i for k, d, i in zip(p["kp"], p["kd"], p["itae"], strict=True)}


def test_store_schema_wal_and_inf_round_trip(tmp_path) -> None:
    path = tmp_path / "s.db"
    with SweepStore(path) as st:
        sid = st.open_sweep({"a": 1})
        assert st.open_sweep({"a": 1}) == sid and st.open_sweep({"a": 2}) != sid
        st.add_points(sid, np.array([1.0, 2.0]), np.array([3.0, 4.0]),
                      np.array([[0.5, 0.1, 0.01, 0.0, 0.0], [np.inf, np.inf, np.inf, np.inf, 1.0]]), 0)
        found, rows = st.lookup(sid, np.array([2.0, 9.0, 1.0]), np.array([4.0, 9.0, 3.0]))
        assert found.tolist() == [True, False, True]
        assert rows[0, 0] == np.inf and rows[0, 4] == 1.0 and rows[2, 0] == 0.5 and np.isnan(rows[1, 0])
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    cols = [r[1] for r in db.execute("PRAGMA table_info(points)")]
    assert cols[:8] == ["sweep_id", "kp", "kd", "itae", "iae", "ise", "final_error", "diverged"]


def test_stopped_sweep_resumes_without_recomputing(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    evaluated: list[tuple[float, float]] = []
    real = ex.evaluate_chunk

    def counting(problem, kp, kd):
        evaluated.extend(zip(kp.tolist(), kd.tolist(), strict=True))
        return real(problem, kp, kd)

    monkeypatch.setattr(ex, "evaluate_chunk", counting)
    store = SweepStore(tmp_path / "resume.db")
    with pytest.raises(SweepStoppedError):
        tune_axis(SPEC, ex.InlineExecutor(), store, chunk_size=7, max_chunks=3)
    sid = store.open_sweep(SPEC.model_dump(mode="json"))
    before = set(_all_points(store, sid))
    assert len(before) == 21 == len(evaluated)
    evaluated.clear()
    resumed = tune_axis(SPEC, ex.InlineExecutor(), store, chunk_size=7)
    assert not before & set(evaluated)  # no finished point computed twice
    assert resumed.reused >= 21 and resumed.computed == len(evaluated)

    fresh_store = SweepStore(tmp_path / "fresh.db")
    fresh = tune_axis(SPEC, ex.InlineExecutor(), fresh_store, chunk_size=30)
    assert (resumed.best_kp, resumed.best_kd, resumed.best_itae) == (fresh.best_kp, fresh.best_kd, fresh.best_itae)
    assert _all_points(store, sid) == _all_points(fresh_store, fresh.sweep_id)
    for a, b in zip(resumed.rounds, fresh.rounds, strict=True):
        np.testing.assert_array_equal(a.itae, b.itae)


def test_rerun_of_a_finished_sweep_computes_nothing(tmp_path) -> None:
    store = SweepStore(tmp_path / "again.db")
    first = tune_axis(SPEC, store=store)
    again = tune_axis(SPEC, store=store)
    assert again.computed == 0 and again.reused == first.computed + first.reused
    assert again.best_itae == first.best_itae


def test_local_processes_and_dask_give_the_same_rows() -> None:
    from distributed import Client, LocalCluster

    spec = SPEC.model_copy(update={"rounds": 1, "noise_counts": 3, "seed": 5})
    inline = tune_axis(spec, ex.InlineExecutor(), chunk_size=8)
    procs = ex.ProcessExecutor(workers=1)
    try:
        local = tune_axis(spec, procs, chunk_size=8)
    finally:
        procs.close()
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        dask = tune_axis(spec, ex.DaskExecutor(client), chunk_size=8)
    for other in (local, dask):
        np.testing.assert_array_equal(inline.rounds[0].itae, other.rounds[0].itae)
        np.testing.assert_array_equal(inline.rounds[0].ise, other.rounds[0].ise)
        assert (other.best_kp, other.best_kd) == (inline.best_kp, inline.best_kd)


def test_make_executor_refuses_a_bad_address() -> None:
    with pytest.raises(ValueError, match="scheduler"):
        ex.make_executor("localhost:8786")


def test_heatmap_png_with_diverged_cells(tmp_path) -> None:
    kp, kd = np.linspace(0, 10, 4), np.linspace(0, 5, 3)
    z = np.outer(kd + 1, kp + 1)
    z[0, 0] = np.inf
    path = itae_heatmap(kp, kd, z, tmp_path / "h.png", best=(10.0, 5.0, 1.0))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

"""SQLite store of gain sweeps, written as chunks finish so a killed sweep resumes.

Two tables (WAL journal, so readers never block the writer):

* ``sweeps``: one row per sweep, keyed by the SHA-256 of its canonical spec
  JSON (the spec itself is kept alongside);
* ``points``: one row per evaluated (kp, kd) of a sweep with its ITAE, IAE,
  ISE, final error and divergence flag, primary key (sweep_id, kp, kd).

Gains are stored as IEEE doubles, so a candidate recomputed from the same
spec matches its stored row exactly. A diverged point's integrals are stored
as NULL and read back as ``inf``. SQLite failures raise
:class:`~experiments.store_errors.StoreError` (locked by another connection,
disk full, ...) naming the file.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from experiments.store_errors import StoreError, store_error

_SCHEMA = """
CREATE TABLE IF NOT EXISTS sweeps (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    key TEXT NOT NULL UNIQUE,
    spec TEXT NOT NULL,
    created REAL NOT NULL,
    finished REAL,
    result TEXT
);
CREATE TABLE IF NOT EXISTS points (
    sweep_id INTEGER NOT NULL REFERENCES sweeps(id) ON DELETE CASCADE,
    kp REAL NOT NULL,
    kd REAL NOT NULL,
    itae REAL,
    iae REAL,
    ise REAL,
    final_error REAL,
    diverged INTEGER NOT NULL,
    round INTEGER NOT NULL,
    PRIMARY KEY (sweep_id, kp, kd)
) WITHOUT ROWID;
"""

COLUMNS = ("itae", "iae", "ise", "final_error", "diverged")
"""Columns of the result rows handed to and returned by the store."""


def spec_key(spec: dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of ``spec`` (sorted keys, no spaces)."""
    return hashlib.sha256(json.dumps(spec, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _nullable(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


class SweepStore:
    """One SQLite file holding any number of sweeps; used from one process at a time for writing.

    One connection, used from the thread that opened the store. ``busy_timeout``:
    longest a statement waits for another connection's lock (s).
    """

    def __init__(self, path: str | Path = ":memory:", busy_timeout: float = 30.0) -> None:
        self.path = str(path)
        self.busy_timeout = busy_timeout
        with self._guard("cannot open the sweep store"):
            if self.path != ":memory:":
                Path(self.path).parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(self.path, timeout=busy_timeout)
        try:
            with self._guard("cannot open the sweep store"):
                self._db.execute("PRAGMA journal_mode=WAL")
                self._db.execute("PRAGMA synchronous=NORMAL")
                self._db.execute("PRAGMA foreign_keys=ON")
                self._db.executescript(_SCHEMA)
                self._db.commit()
        except StoreError:
            self._db.close()
            raise

    @contextmanager
    def _guard(self, action: str) -> Iterator[None]:
        """Turn SQLite (and file system) failures into :class:`StoreError`."""
        try:
            yield
        except sqlite3.Error as exc:
            raise store_error(exc, action, self.path, self.busy_timeout) from exc
        except OSError as exc:
            raise StoreError(f"{action}: {self.path}: {exc.strerror or exc}") from exc

    def close(self) -> None:
        """Close the connection."""
        self._db.close()

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----- sweeps ---------------------------------------------------------
    def open_sweep(self, spec: dict[str, Any]) -> int:
        """Id of the sweep with this spec, created if new (an existing one is resumed)."""
        found = self.find_sweep(spec)
        if found is not None:
            return found
        with self._guard("could not create the sweep"), self._db:  # OR IGNORE: another connection may create it first
            self._db.execute("INSERT OR IGNORE INTO sweeps (key, spec, created) VALUES (?, ?, ?)",
                             (spec_key(spec), json.dumps(spec, sort_keys=True), time.time()))
        found = self.find_sweep(spec)
        if found is None:
            raise StoreError(f"could not create the sweep ({self.path}): the new row is missing")
        return found

    def find_sweep(self, spec: dict[str, Any]) -> int | None:
        """Id of the sweep with this spec, or None (nothing is created)."""
        with self._guard("could not read the sweep store"):
            row = self._db.execute("SELECT id FROM sweeps WHERE key = ?", (spec_key(spec),)).fetchone()
        return None if row is None else int(row[0])

    def finish_sweep(self, sweep_id: int, result: dict[str, Any]) -> None:
        """Record the sweep's outcome (JSON) and completion time."""
        with self._guard("could not record the sweep's result"), self._db:
            self._db.execute("UPDATE sweeps SET finished = ?, result = ? WHERE id = ?",
                             (time.time(), json.dumps(result), sweep_id))

    def sweeps(self) -> list[dict[str, Any]]:
        """All sweeps: id, spec, created, finished, result, number of points."""
        with self._guard("could not read the sweep store"):
            rows = self._db.execute(
                "SELECT s.id, s.spec, s.created, s.finished, s.result, COUNT(p.kp) FROM sweeps s "
                "LEFT JOIN points p ON p.sweep_id = s.id GROUP BY s.id ORDER BY s.id").fetchall()
        return [{"id": r[0], "spec": json.loads(r[1]), "created": r[2], "finished": r[3],
                 "result": json.loads(r[4]) if r[4] else None, "points": r[5]} for r in rows]

    # ----- points ---------------------------------------------------------
    def add_points(self, sweep_id: int, kp: np.ndarray, kd: np.ndarray, rows: np.ndarray, round_index: int) -> None:
        """Store finished candidates (``rows[:, :5]`` = itae, iae, ise, final_error, diverged) in one transaction."""
        data = [(sweep_id, float(p), float(d), _nullable(r[0]), _nullable(r[1]), _nullable(r[2]), _nullable(r[3]),
                 int(r[4] != 0.0), round_index) for p, d, r in zip(kp, kd, rows, strict=True)]
        with self._guard("could not save the sweep's points"), self._db:
            self._db.executemany("INSERT OR IGNORE INTO points VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)", data)

    def lookup(self, sweep_id: int, kp: np.ndarray, kd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(found mask, rows (n, 5)) for the candidates; rows of missing ones are NaN."""
        with self._guard("could not read the sweep's points"):
            stored = {(p, d): r for p, d, *r in self._db.execute(
                "SELECT kp, kd, itae, iae, ise, final_error, diverged FROM points WHERE sweep_id = ?", (sweep_id,))}
        found = np.zeros(len(kp), dtype=bool)
        rows = np.full((len(kp), len(COLUMNS)), np.nan)
        for j, key in enumerate(zip(kp.tolist(), kd.tolist(), strict=True)):
            r = stored.get(key)
            if r is not None:
                found[j] = True
                rows[j] = [np.inf if v is None else v for v in r]
        return found, rows

    def points(self, sweep_id: int) -> dict[str, np.ndarray]:
        """Every stored point of a sweep as columns (kp, kd, itae, iae, ise, final_error, diverged, round)."""
        with self._guard("could not read the sweep's points"):
            data = self._db.execute(
                "SELECT kp, kd, itae, iae, ise, final_error, diverged, round FROM points WHERE sweep_id = ? "
                "ORDER BY round, kp, kd", (sweep_id,)).fetchall()
        names = ("kp", "kd", "itae", "iae", "ise", "final_error", "diverged", "round")
        if not data:
            return {n: np.zeros(0) for n in names}
        arr = np.array([[np.inf if v is None else v for v in r] for r in data], dtype=float)
        return {n: arr[:, i] for i, n in enumerate(names)}

    def count(self, sweep_id: int) -> int:
        """Number of stored points of a sweep."""
        with self._guard("could not read the sweep's points"):
            return int(self._db.execute("SELECT COUNT(*) FROM points WHERE sweep_id = ?", (sweep_id,)).fetchone()[0])

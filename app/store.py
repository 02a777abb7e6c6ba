"""Finished runs in SQLite (WAL): scenario, metrics and the full trace, surviving restarts."""

from __future__ import annotations

import io
import json
import sqlite3
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim.scenario import Scenario
from sim.trace import Trace

SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    id TEXT PRIMARY KEY,
    created REAL NOT NULL,
    session_id TEXT,
    name TEXT NOT NULL,
    status TEXT NOT NULL,
    controller TEXT NOT NULL,
    scenario TEXT NOT NULL,
    metrics TEXT NOT NULL,
    events TEXT NOT NULL,
    trace BLOB NOT NULL
);
CREATE INDEX IF NOT EXISTS runs_session ON runs(session_id);
"""

_ARRAYS = ("t", "position", "velocity", "base_xy", "reference", "reference_velocity", "measured", "generalized_force", "actuator")


class StoreError(RuntimeError):
    """The run store cannot be read or written (locked, disk full, corrupt)."""


@dataclass(frozen=True)
class RunSummary:
    """One row of the runs table, without the trace."""

    id: str
    created: float
    session_id: str | None
    name: str
    status: str
    controller: str
    metrics: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.id, "created": self.created, "session_id": self.session_id, "name": self.name,
                "status": self.status, "controller": self.controller, "metrics": self.metrics}


def _pack(trace: Trace) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: getattr(trace, k) for k in _ARRAYS})
    return buf.getvalue()


class RunStore:
    """Thread-safe store; one connection per thread, WAL journal."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        with self._connect() as db:
            db.executescript(SCHEMA)

    def _connect(self) -> sqlite3.Connection:
        db = getattr(self._local, "db", None)
        if db is None:
            try:
                db = sqlite3.connect(self.path, timeout=5.0, check_same_thread=False)
                db.execute("PRAGMA journal_mode=WAL")
                db.execute("PRAGMA synchronous=NORMAL")
            except sqlite3.Error as exc:
                raise StoreError(f"cannot open the run store {self.path}: {exc}") from exc
            self._local.db = db
        return db

    def add(self, trace: Trace, session_id: str | None = None, events: list[dict[str, Any]] | None = None) -> str:
        """Store a finished run; returns its id."""
        run_id = uuid.uuid4().hex[:12]
        metrics = trace.metrics()
        row = (run_id, time.time(), session_id, trace.scenario.name, trace.status, trace.scenario.controller.kind,
               trace.scenario.model_dump_json(), json.dumps(metrics), json.dumps(events or []), _pack(trace))
        try:
            with self._connect() as db:
                db.execute("INSERT INTO runs VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", row)
        except sqlite3.Error as exc:
            raise StoreError(f"could not save the run: {exc}") from exc
        return run_id

    def list(self, session_id: str | None = None, limit: int = 200) -> list[RunSummary]:
        """Newest first; only one session's runs when ``session_id`` is given."""
        sql = "SELECT id, created, session_id, name, status, controller, metrics FROM runs"
        args: tuple = ()
        if session_id is not None:
            sql += " WHERE session_id = ?"
            args = (session_id,)
        sql += " ORDER BY created DESC LIMIT ?"
        try:
            rows = self._connect().execute(sql, (*args, limit)).fetchall()
        except sqlite3.Error as exc:
            raise StoreError(f"could not read the run store: {exc}") from exc
        return [RunSummary(r[0], r[1], r[2], r[3], r[4], r[5], json.loads(r[6])) for r in rows]

    def get(self, run_id: str) -> RunSummary | None:
        """One run's summary, or None."""
        try:
            r = self._connect().execute(
                "SELECT id, created, session_id, name, status, controller, metrics FROM runs WHERE id = ?", (run_id,)
            ).fetchone()
        except sqlite3.Error as exc:
            raise StoreError(f"could not read the run store: {exc}") from exc
        return None if r is None else RunSummary(r[0], r[1], r[2], r[3], r[4], r[5], json.loads(r[6]))

    def trace(self, run_id: str) -> Trace | None:
        """The stored trace of a run, or None."""
        try:
            r = self._connect().execute("SELECT scenario, status, trace FROM runs WHERE id = ?", (run_id,)).fetchone()
        except sqlite3.Error as exc:
            raise StoreError(f"could not read the run store: {exc}") from exc
        if r is None:
            return None
        scenario = Scenario.model_validate_json(r[0])
        arrays = np.load(io.BytesIO(r[2]))
        from sim.axes import ACTUATORS, AXES

        return Trace(scenario=scenario, axes=AXES[scenario.model], actuators=ACTUATORS[scenario.model], status=r[1],
                     **{k: arrays[k] for k in _ARRAYS})

    def delete(self, run_id: str) -> bool:
        """Remove a run; False if there was none."""
        try:
            with self._connect() as db:
                cur = db.execute("DELETE FROM runs WHERE id = ?", (run_id,))
        except sqlite3.Error as exc:
            raise StoreError(f"could not delete the run: {exc}") from exc
        return cur.rowcount > 0

"""Finished runs in SQLite (WAL): scenario, metrics and the full trace, surviving restarts.

The same file keeps a journal of the server's jobs (status changes, not
progress), so that after a crash a job that was running is reported as
``interrupted`` instead of vanishing. Failures raise :class:`StoreError`
saying whether the file is locked by another connection (after
``busy_timeout`` s) or full (disk, or the ``max_bytes`` limit).
"""

from __future__ import annotations

import io
import json
import sqlite3
import threading
import time
import uuid
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from experiments.store_errors import StoreError, store_error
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
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    name TEXT NOT NULL,
    status TEXT NOT NULL,
    created REAL NOT NULL,
    started REAL,
    finished REAL,
    error TEXT,
    result TEXT,
    params TEXT
);
"""
KEEP_JOBS = 1000
"""Journal rows kept (the newest); older ones are dropped by :meth:`RunStore.interrupt_jobs`."""
JOURNAL_TIMEOUT_S = 0.25
"""Longest a journal write waits for a locked store (s): a job's status is not worth stalling a request for."""
BLOB_COPY_BYTES = 1 << 20
"""Bytes copied at a time from a trace archive's file into the database."""
_JOB_FIELDS = ("id", "kind", "name", "status", "created", "started", "finished", "error", "result", "params")

__all__ = ["RunStore", "RunSummary"]

_ARRAYS = ("t", "position", "velocity", "base_xy", "reference", "reference_velocity", "measured", "generalized_force", "actuator")


class _BlobFile(io.RawIOBase):
    """An SQLite blob as a seekable binary file (what ``zipfile`` needs), read in place."""

    def __init__(self, blob: sqlite3.Blob) -> None:
        self._blob = blob

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def readinto(self, buffer: Any) -> int:
        data = self._blob.read(len(buffer))
        buffer[: len(data)] = data
        return len(data)

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        self._blob.seek(offset, whence)
        return self._blob.tell()

    def tell(self) -> int:
        return self._blob.tell()


class _ArrayReader:
    """One ``.npy`` member of the stored archive, read a run of rows at a time (decompressed as it goes)."""

    def __init__(self, archive: zipfile.ZipFile, name: str) -> None:
        self._file = archive.open(f"{name}.npy")
        version = np.lib.format.read_magic(self._file)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, fortran, dtype = read_header(self._file)
        if fortran and len(shape) > 1 and shape[1] > 1:
            raise StoreError(f"stored array {name} is in Fortran order; it cannot be streamed")
        self.rows = int(shape[0])
        self._tail = tuple(shape[1:])
        self._dtype = np.dtype(dtype)
        self._row_bytes = int(np.prod(self._tail, dtype=np.int64)) * self._dtype.itemsize

    def read(self, rows: int) -> np.ndarray:
        data = self._file.read(rows * self._row_bytes)
        return np.frombuffer(data, self._dtype).reshape(-1, *self._tail)

    def close(self) -> None:
        self._file.close()


class StoredTrace:
    """A stored run's trace read straight from its blob, ``rows`` samples at a time: memory stays that of
    one block, whatever the run's length. Close it (or use ``with``) to free the connection."""

    def __init__(self, db: sqlite3.Connection, blob: sqlite3.Blob, scenario: Scenario, status: str) -> None:
        from robot.model.axes import ACTUATORS, AXES

        self._db, self._blob = db, blob
        self.scenario, self.status = scenario, status
        self.axes, self.actuators = AXES[scenario.model], ACTUATORS[scenario.model]
        self._archive = zipfile.ZipFile(io.BufferedReader(_BlobFile(blob), buffer_size=1 << 16))
        self.rows = _ArrayReader(self._archive, "t").rows
        self.has_commanded = "commanded.npy" in self._archive.namelist()
        """Whether the controller's torques before saturation were stored (``ucmd_*`` columns)."""

    def blocks(self, rows: int = 4096) -> Iterator[dict[str, np.ndarray]]:
        """The trace's arrays (``_ARRAYS``), ``rows`` samples per block, in order."""
        names = [*_ARRAYS, *(["commanded"] if "commanded.npy" in self._archive.namelist() else [])]
        readers = {k: _ArrayReader(self._archive, k) for k in names}
        try:
            left = self.rows
            while left > 0:
                n = min(rows, left)
                yield {k: r.read(n) for k, r in readers.items()}
                left -= n
        finally:
            for r in readers.values():
                r.close()

    def close(self) -> None:
        try:
            self._archive.close()
            self._blob.close()
        finally:
            self._db.close()

    def __enter__(self) -> StoredTrace:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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
    extra = {"commanded": trace.commanded} if trace.commanded is not None else {}
    np.savez_compressed(buf, **{k: getattr(trace, k) for k in _ARRAYS}, **extra)
    return buf.getvalue()


class RunStore:
    """Thread-safe store; one connection per thread, WAL journal.

    ``busy_timeout``: longest a statement waits for another connection's write
    lock (s) before :class:`StoreError` (kind ``"locked"``); ``max_bytes``: size
    limit of the database file (None: the disk's), beyond which writes raise
    :class:`StoreError` (kind ``"full"``) as a full disk would.
    """

    def __init__(self, path: str | Path, busy_timeout: float = 2.0, max_bytes: int | None = None) -> None:
        self.path = Path(path)
        self.busy_timeout = busy_timeout
        self.max_bytes = max_bytes
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(f"cannot open the run store {self.path}: {exc.strerror or exc}") from exc
        self._local = threading.local()
        try:
            with self._connect() as db:
                db.executescript(SCHEMA)
        except sqlite3.Error as exc:
            raise self._error(exc, "cannot open the run store") from exc

    def _error(self, exc: sqlite3.Error, action: str) -> StoreError:
        return store_error(exc, action, self.path, self.busy_timeout)

    def _connect(self) -> sqlite3.Connection:
        db = getattr(self._local, "db", None)
        if db is None:
            try:
                db = sqlite3.connect(self.path, timeout=self.busy_timeout, check_same_thread=False)
                db.execute("PRAGMA journal_mode=WAL")
                db.execute("PRAGMA synchronous=NORMAL")
                if self.max_bytes is not None:
                    page = int(db.execute("PRAGMA page_size").fetchone()[0])
                    db.execute(f"PRAGMA max_page_count = {max(1, self.max_bytes // page)}")
            except sqlite3.Error as exc:
                raise self._error(exc, "cannot open the run store") from exc
            self._local.db = db
        return db

    def close(self) -> None:
        """Close this thread's connection (others close when their threads end)."""
        db = getattr(self._local, "db", None)
        if db is not None:
            db.close()
            self._local.db = None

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
            raise self._error(exc, "could not save the run") from exc
        return run_id

    def add_archive(self, scenario: Scenario, status: str, metrics: dict[str, Any], archive: Path,
                    session_id: str | None = None, events: list[dict[str, Any]] | None = None) -> str:
        """Store a finished run whose trace archive (the format :func:`_pack` writes) is in a file, copied into
        the database ``BLOB_COPY_BYTES`` at a time (memory stays that, whatever the run's length); its id."""
        run_id = uuid.uuid4().hex[:12]
        size = archive.stat().st_size
        row = (run_id, time.time(), session_id, scenario.name, status, scenario.controller.kind,
               scenario.model_dump_json(), json.dumps(metrics), json.dumps(events or []), size)
        try:
            with self._connect() as db:
                rowid = db.execute("INSERT INTO runs VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, zeroblob(?))", row).lastrowid
                with db.blobopen("runs", "trace", rowid) as blob, archive.open("rb") as f:
                    while data := f.read(BLOB_COPY_BYTES):
                        blob.write(data)
        except sqlite3.Error as exc:
            raise self._error(exc, "could not save the run") from exc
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
            raise self._error(exc, "could not read the run store") from exc
        return [RunSummary(r[0], r[1], r[2], r[3], r[4], r[5], json.loads(r[6])) for r in rows]

    def with_events(self, limit: int = 5000) -> list[tuple[RunSummary, list[dict[str, Any]]]]:
        """The newest ``limit`` runs of every session, oldest first, each with its events (one query)."""
        sql = ("SELECT id, created, session_id, name, status, controller, metrics, events FROM runs "
               "ORDER BY created DESC LIMIT ?")
        try:
            rows = self._connect().execute(sql, (limit,)).fetchall()
        except sqlite3.Error as exc:
            raise self._error(exc, "could not read the run store") from exc
        return [(RunSummary(r[0], r[1], r[2], r[3], r[4], r[5], json.loads(r[6])), list(json.loads(r[7])))
                for r in reversed(rows)]

    def get(self, run_id: str) -> RunSummary | None:
        """One run's summary, or None."""
        try:
            r = self._connect().execute(
                "SELECT id, created, session_id, name, status, controller, metrics FROM runs WHERE id = ?", (run_id,)
            ).fetchone()
        except sqlite3.Error as exc:
            raise self._error(exc, "could not read the run store") from exc
        return None if r is None else RunSummary(r[0], r[1], r[2], r[3], r[4], r[5], json.loads(r[6]))

    def events(self, run_id: str) -> list[dict[str, Any]] | None:
        """The events recorded with a run (changes, a check's verdict, lab steps), or None if there is no run."""
        try:
            r = self._connect().execute("SELECT events FROM runs WHERE id = ?", (run_id,)).fetchone()
        except sqlite3.Error as exc:
            raise self._error(exc, "could not read the run store") from exc
        return None if r is None else list(json.loads(r[0]))

    def trace(self, run_id: str) -> Trace | None:
        """The stored trace of a run, or None."""
        try:
            r = self._connect().execute("SELECT scenario, status, trace FROM runs WHERE id = ?", (run_id,)).fetchone()
        except sqlite3.Error as exc:
            raise self._error(exc, "could not read the run store") from exc
        if r is None:
            return None
        scenario = Scenario.model_validate_json(r[0])
        arrays = np.load(io.BytesIO(r[2]))
        from robot.model.axes import ACTUATORS, AXES

        return Trace(scenario=scenario, axes=AXES[scenario.model], actuators=ACTUATORS[scenario.model], status=r[1],
                     **{k: arrays[k] for k in _ARRAYS},
                     commanded=arrays["commanded"] if "commanded" in arrays.files else None)

    def open_trace(self, run_id: str) -> StoredTrace | None:
        """A stored trace to read block by block (:class:`StoredTrace`), or None; close it when done."""
        try:
            db = sqlite3.connect(self.path, timeout=self.busy_timeout, check_same_thread=False)
        except sqlite3.Error as exc:
            raise self._error(exc, "could not read the run store") from exc
        try:
            r = db.execute("SELECT rowid, scenario, status FROM runs WHERE id = ?", (run_id,)).fetchone()
            if r is None:
                db.close()
                return None
            blob = db.blobopen("runs", "trace", r[0], readonly=True)
        except sqlite3.Error as exc:
            db.close()
            raise self._error(exc, "could not read the run store") from exc
        return StoredTrace(db, blob, Scenario.model_validate_json(r[1]), r[2])

    def delete(self, run_id: str) -> bool:
        """Remove a run; False if there was none."""
        try:
            with self._connect() as db:
                cur = db.execute("DELETE FROM runs WHERE id = ?", (run_id,))
        except sqlite3.Error as exc:
            raise self._error(exc, "could not delete the run") from exc
        return cur.rowcount > 0

    def count(self) -> int:
        """Number of stored runs."""
        try:
            return int(self._connect().execute("SELECT COUNT(*) FROM runs").fetchone()[0])
        except sqlite3.Error as exc:
            raise self._error(exc, "could not read the run store") from exc

    # ----- job journal ----------------------------------------------------------
    def save_job(self, job: dict[str, Any]) -> None:
        """Insert or replace a job's row: ``id, kind, name, status, created, started, finished, error`` (times in s
        since the epoch), ``result`` and ``params`` (JSON-ready or None)."""
        row = tuple(json.dumps(job.get(k)) if k in ("result", "params") and job.get(k) is not None else job.get(k)
                    for k in _JOB_FIELDS)
        sql = f"INSERT OR REPLACE INTO jobs ({', '.join(_JOB_FIELDS)}) VALUES ({', '.join('?' * len(_JOB_FIELDS))})"
        db = self._connect()
        wait_ms = round(1000 * min(self.busy_timeout, JOURNAL_TIMEOUT_S))
        try:
            db.execute(f"PRAGMA busy_timeout = {wait_ms}")
            with db:
                db.execute(sql, row)
        except sqlite3.Error as exc:
            raise store_error(exc, "could not record the job", self.path, wait_ms / 1000) from exc
        finally:
            db.execute(f"PRAGMA busy_timeout = {round(1000 * self.busy_timeout)}")

    def jobs(self, kind: str | None = None, limit: int = 200) -> list[dict[str, Any]]:
        """The newest ``limit`` journal rows (optionally of one ``kind``), oldest first."""
        sql = f"SELECT {', '.join(_JOB_FIELDS)} FROM jobs"
        args: tuple = ()
        if kind is not None:
            sql += " WHERE kind = ?"
            args = (kind,)
        sql += " ORDER BY created DESC LIMIT ?"
        try:
            rows = self._connect().execute(sql, (*args, limit)).fetchall()
        except sqlite3.Error as exc:
            raise self._error(exc, "could not read the job journal") from exc
        out = []
        for r in reversed(rows):
            job = dict(zip(_JOB_FIELDS, r, strict=True))
            for k in ("result", "params"):
                job[k] = json.loads(job[k]) if job[k] is not None else None
            out.append(job)
        return out

    def interrupt_jobs(self, error: str) -> list[str]:
        """Mark every journal row still ``queued`` or ``running`` (its process died) as ``interrupted``; their ids.

        Called once at start-up; also drops all but the newest ``KEEP_JOBS`` rows."""
        try:
            with self._connect() as db:
                db.execute("DELETE FROM jobs WHERE id NOT IN (SELECT id FROM jobs ORDER BY created DESC LIMIT ?)", (KEEP_JOBS,))
                ids = [r[0] for r in db.execute("SELECT id FROM jobs WHERE status IN ('queued', 'running')")]
                db.execute("UPDATE jobs SET status = 'interrupted', error = ? WHERE status IN ('queued', 'running')", (error,))
        except sqlite3.Error as exc:
            raise self._error(exc, "could not update the job journal") from exc
        return ids

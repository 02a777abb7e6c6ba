"""A headless run's samples written to files as it runs, so a job's memory is one block whatever its length.

:class:`SpilledRecord` takes the kernel's chunks like :class:`~app.lab.run_record.RunRecord` but appends each
full block of rows to one raw file per sample array (row-major float64) in a temporary folder next to the
store. Once the run ends, :meth:`SpilledRecord.arrays` gives the stored trace's arrays as row ranges read
from those files, and :meth:`SpilledRecord.trace` a :class:`~sim.trace.Trace` whose signals read a column
from disk when asked (what :meth:`~sim.trace.Trace.metrics` asks), so the metrics are the Trace's own and
no full signal table is ever in memory (a 2,000,000-sample whole-robot run is about 690 MB of samples).
"""

from __future__ import annotations

import shutil
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from app.lab.run_record import RunRecord
from robot.model.axes import ACTUATORS, AXES
from sim.scenario import Scenario
from sim.trace import Trace

BLOCK_ROWS = 8192
"""Rows kept in memory before they are written out."""
READ_ROWS = 65_536
"""Rows read at a time when a column or a range is read back."""


class SpilledRecord:
    """Full-rate samples of one run in raw files (``folder``: where the temporary folder goes). Close it
    (or use ``with``) to delete the files."""

    def __init__(self, folder: Path | str | None = None) -> None:
        self._dir = Path(tempfile.mkdtemp(prefix="mmlab-run-", dir=folder))
        self._files: dict[str, BinaryIO] = {}
        self._widths: dict[str, tuple[int, ...]] = {}
        self._pending: list[dict[str, np.ndarray]] = []
        self._pending_rows = 0
        self.n = 0
        """Rows recorded so far (written or pending)."""

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        """Append a chunk; a later chunk's first row repeats the previous end and is skipped."""
        rows = {k: np.asarray(chunk[k][1:] if self.n else chunk[k], dtype=np.float64)
                for k in RunRecord.KEYS if k in chunk}
        if not self._widths:
            self._widths = {k: v.shape[1:] for k, v in rows.items()}
        self._pending.append(rows)
        m = rows["t"].shape[0]
        self._pending_rows += m
        self.n += m
        if self._pending_rows >= BLOCK_ROWS:
            self._write()

    def _write(self) -> None:
        if not self._pending:
            return
        for k in self._widths:
            f = self._files.get(k)
            if f is None:
                f = self._files[k] = (self._dir / f"{k}.raw").open("wb")
            for rows in self._pending:
                f.write(np.ascontiguousarray(rows[k]).tobytes())
        self._pending, self._pending_rows = [], 0

    def finish(self) -> None:
        """Write what is pending and close the files for writing."""
        self._write()
        for f in self._files.values():
            f.close()
        self._files = {}

    def keys(self) -> tuple[str, ...]:
        return tuple(self._widths)

    def width(self, key: str) -> int:
        shape = self._widths[key]
        return int(shape[0]) if shape else 1

    def rows(self, key: str, rows: int = READ_ROWS) -> Iterator[np.ndarray]:
        """The array ``key`` (n, width) or (n,), ``rows`` rows at a time, in order."""
        shape = self._widths[key]
        row_bytes = 8 * self.width(key)
        with (self._dir / f"{key}.raw").open("rb") as f:
            while data := f.read(rows * row_bytes):
                yield np.frombuffer(data, np.float64).reshape(-1, *shape)

    def column(self, key: str, j: int | None = None) -> np.ndarray:
        """One column of ``key`` (the whole array if it has one), read block by block."""
        out = np.empty(self.n)
        done = 0
        for block in self.rows(key):
            out[done : done + block.shape[0]] = block if j is None else block[:, j]
            done += block.shape[0]
        return out

    def arrays(self, scenario: Scenario) -> dict[str, tuple[tuple[int, ...], Iterator[np.ndarray]]]:
        """The stored trace's arrays (:data:`app.lab.store._ARRAYS`, ``commanded`` if recorded): name ->
        (shape, blocks of rows), laid out as :func:`sim.simulation.trace_from_samples` lays them out."""
        nv, n = len(AXES[scenario.model]), self.n
        wy = self.width("y")

        def cols(key: str, lo: int, hi: int) -> Iterator[np.ndarray]:
            return (np.ascontiguousarray(b[:, lo:hi]) for b in self.rows(key))

        def zeros(width: int) -> Iterator[np.ndarray]:
            left = n
            while left > 0:
                yield np.zeros((min(READ_ROWS, left), width))
                left -= READ_ROWS

        out: dict[str, tuple[tuple[int, ...], Iterator[np.ndarray]]] = {
            "t": ((n,), self.rows("t")),
            "position": ((n, nv), cols("y", 0, nv)),
            "velocity": ((n, nv), cols("y", nv, 2 * nv)),
            "base_xy": ((n, 2), cols("y", 2 * nv, 2 * nv + 2) if wy > 2 * nv else zeros(2)),
        }
        for name, key in (("reference", "r"), ("reference_velocity", "rd"), ("measured", "pm"),
                          ("generalized_force", "tau"), ("actuator", "u"), ("commanded", "uc")):
            if key in self._widths:
                out[name] = ((n, self.width(key)), self.rows(key))
        return out

    def pack(self, scenario: Scenario) -> Path:
        """The stored trace's archive (what :func:`app.lab.store._pack` makes: ``.npy`` members, deflated) in a
        file of the temporary folder, written block by block."""
        path = self._dir / "trace.npz"
        descr = np.lib.format.dtype_to_descr(np.dtype(np.float64))
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
            for name, (shape, blocks) in self.arrays(scenario).items():
                with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                    np.lib.format.write_array_header_1_0(member, {"descr": descr, "fortran_order": False, "shape": shape})
                    for block in blocks:
                        member.write(block.tobytes())
        return path

    def trace(self, scenario: Scenario, status: str, t_fail: float | None, wall: float) -> Trace:
        """A Trace of this record whose signals read the column asked for from disk (for its metrics)."""
        nv = len(AXES[scenario.model])
        t = self.column("t")
        return Trace(scenario=scenario, axes=AXES[scenario.model], actuators=ACTUATORS[scenario.model], t=t,
                     position=_Columns(self, "y", 0), velocity=_Columns(self, "y", nv),
                     base_xy=_Columns(self, "y", 2 * nv), reference=_Columns(self, "r"),
                     reference_velocity=_Columns(self, "rd"), measured=_Columns(self, "pm"),
                     generalized_force=_Columns(self, "tau"), actuator=_Columns(self, "u"),
                     commanded=_Columns(self, "uc") if "uc" in self._widths else None,
                     status=status, t_fail=t_fail, wall_time=wall)  # type: ignore[arg-type]

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._files = {}
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> SpilledRecord:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Columns:
    """A signal of a spilled record: ``signal[:, j]`` reads column ``offset + j`` from its file."""

    def __init__(self, record: SpilledRecord, key: str, offset: int = 0) -> None:
        self._record, self._key, self._offset = record, key, offset

    def __getitem__(self, index: Any) -> np.ndarray:
        rows, j = index
        if rows != slice(None) or not isinstance(j, int):
            raise TypeError("a spilled signal reads one whole column: signal[:, j]")
        return self._record.column(self._key, self._offset + j)

"""Reading and checking identification logs.

A log is a CSV with a time column ``t`` (s), positions per axis and
commanded actuator torques. Trace CSVs (:meth:`sim.trace.Trace.to_csv`) have
``meas_<axis>`` (what the encoders reported) and ``pos_<axis>`` (the true
position, simulation only) and ``u_<actuator>`` (N*m). Other CSVs may name
positions ``<axis>`` and torques ``tau_<axis>`` (arm) or ``tau_r``/``tau_l``.
Positions are taken from ``meas_`` first, as a real robot only has those.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from sim.trace import Trace

ARM_AXES = ("waist", "shoulder", "elbow")
ARM_ACTUATORS = ("tau1", "tau2", "tau3")
BASE_AXES = ("base_linear", "base_angular")
BASE_ACTUATORS = ("tau_r", "tau_l")
MIN_SAMPLES = 200
"""Fewest samples a log must have to identify anything."""
MIN_DURATION = 1.0
"""Shortest log (s)."""


class LogError(ValueError):
    """A log that cannot be used, with a message naming what is missing or wrong."""


@dataclass
class Log:
    """Time (s), positions per axis (rad or m) and torques per actuator (N*m) of one log."""

    path: str
    t: np.ndarray
    positions: dict[str, np.ndarray]
    torques: dict[str, np.ndarray]
    truth: dict[str, np.ndarray] = field(default_factory=dict)
    """True positions (``pos_`` columns) when the log is simulated; used for the report only."""
    references: dict[str, np.ndarray] = field(default_factory=dict)
    """Reference per axis (``ref_`` columns) when the log has them."""

    @property
    def has_arm(self) -> bool:
        return all(a in self.positions for a in ARM_AXES)

    @property
    def has_base(self) -> bool:
        return all(a in self.positions for a in BASE_AXES)

    def arm_torques_known(self) -> bool:
        """True when the log holds arm torques that are not all zero (an emulated robot's log has none)."""
        return all(a in self.torques for a in ARM_ACTUATORS) and any(np.any(self.torques[a] != 0.0) for a in ARM_ACTUATORS)

    def base_torques_known(self) -> bool:
        return all(a in self.torques for a in BASE_ACTUATORS) and any(np.any(self.torques[a] != 0.0) for a in BASE_ACTUATORS)


def _column(cols: dict[str, np.ndarray], names: tuple[str, ...]) -> np.ndarray | None:
    for n in names:
        if n in cols:
            return cols[n]
    return None


def read_log(path: str | Path) -> Log:
    """Read and check one CSV log (:class:`LogError` naming the file and the problem)."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    return parse_log_csv(text, str(path))


def parse_log_csv(text: str, where: str = "log") -> Log:
    """Check and read the text of one CSV log (header line, then numeric rows); ``where`` names it in errors."""
    header_line, _, body = text.lstrip("\ufeff").partition("\n")
    header = [h.strip() for h in header_line.strip().split(",")]
    if not body.strip():
        raise LogError(f"{where}: no data rows under the header")
    try:
        data = np.genfromtxt(io.StringIO(body), delimiter=",", dtype=float, ndmin=2)
    except ValueError as exc:
        raise LogError(f"{where}: not a numeric CSV: {exc}") from None
    if data.size == 0 or data.shape[1] != len(header):
        raise LogError(f"{where}: no data rows under the header (or rows of the wrong width)")
    cols = {name: data[:, i] for i, name in enumerate(header)}  # below: NaN, inf, empty or unreadable, any column
    for name, col in cols.items():
        bad = ~np.isfinite(col)
        if bad.any():
            row = int(np.argmax(bad))
            lines = [ln for ln in body.splitlines() if ln.strip()]
            cells = lines[row].split(",") if row < len(lines) else []
            text = cells[header.index(name)].strip() if header.index(name) < len(cells) else ""
            raise LogError(f"{where}: column {name!r}, data row {row + 1}: {text!r} is NaN or infinite, not a finite number "
                           f"({int(bad.sum())} such value(s) in that column)")
    return log_from_columns(cols, where)


def log_from_trace(trace: Trace, where: str = "run") -> Log:
    """A stored or simulated run as a :class:`Log` (the columns of its CSV)."""
    names, table = trace.columns()
    return log_from_columns({n: np.asarray(table[:, i], dtype=float) for i, n in enumerate(names)}, where)


def log_from_columns(cols: dict[str, np.ndarray], where: str = "log") -> Log:
    """Build and check a :class:`Log` from named columns."""
    t = _column(cols, ("t", "time"))
    if t is None:
        raise LogError(f"{where}: missing the time column 't'")
    positions: dict[str, np.ndarray] = {}
    truth: dict[str, np.ndarray] = {}
    for axis in ARM_AXES + BASE_AXES:
        col = _column(cols, (f"meas_{axis}", f"pos_{axis}", axis))
        if col is not None:
            positions[axis] = col
        if f"pos_{axis}" in cols:
            truth[axis] = cols[f"pos_{axis}"]
    if not positions:
        raise LogError(f"{where}: no position columns: expected meas_<axis>, pos_<axis> or <axis> "
                       f"for {', '.join(ARM_AXES + BASE_AXES)}")
    for group in (ARM_AXES, BASE_AXES):
        present = [a for a in group if a in positions]
        if present and len(present) != len(group):
            missing = [a for a in group if a not in positions]
            raise LogError(f"{where}: missing the position column of {', '.join(missing)} "
                           f"(meas_{missing[0]} or pos_{missing[0]})")
    aliases = {"tau1": ("u_tau1", "tau_waist", "tau1"), "tau2": ("u_tau2", "tau_shoulder", "tau2"),
               "tau3": ("u_tau3", "tau_elbow", "tau3"), "tau_r": ("u_tau_r", "tau_r"), "tau_l": ("u_tau_l", "tau_l")}
    torques = {a: c for a, names in aliases.items() if (c := _column(cols, names)) is not None}
    for group, axes in ((ARM_ACTUATORS, ARM_AXES), (BASE_ACTUATORS, BASE_AXES)):
        if all(a in positions for a in axes):
            missing = [a for a in group if a not in torques]
            if missing and len(missing) != len(group):
                raise LogError(f"{where}: missing the torque column of {', '.join(missing)} (u_{missing[0]})")
    n = t.size
    if n < MIN_SAMPLES or (t[-1] - t[0]) < MIN_DURATION:
        raise LogError(f"{where}: too short to identify anything: {n} samples over {t[-1] - t[0]:.3g} s "
                       f"(need at least {MIN_SAMPLES} samples and {MIN_DURATION:g} s)")
    for name, arr in {"t": t, **{f"position {k}": v for k, v in positions.items()},
                      **{f"torque {k}": v for k, v in torques.items()}}.items():
        bad = ~np.isfinite(arr)
        if bad.any():
            raise LogError(f"{where}: {name} has {int(bad.sum())} NaN or infinite values (first at row {int(np.argmax(bad)) + 1})")
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise LogError(f"{where}: time column 't' is not strictly increasing (row {int(np.argmax(dt <= 0)) + 2})")
    if np.ptp(dt) > 1e-3 * np.mean(dt):
        raise LogError(f"{where}: time column 't' is not evenly sampled (steps {dt.min():.3g} to {dt.max():.3g} s)")
    references = {a: cols[f"ref_{a}"] for a in positions if f"ref_{a}" in cols and np.all(np.isfinite(cols[f"ref_{a}"]))}
    return Log(where, t, positions, torques, truth, references)

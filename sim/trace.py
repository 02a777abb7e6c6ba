"""Trace: the sampled result of one run, with metrics and CSV export."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sim.metrics import axis_metrics, running_itae
from sim.scenario import Scenario


@dataclass
class Trace:
    """Sampled signals of a run (rows = samples), as :func:`sim.simulation.run_scenario` returns them.

    Parameters
    ----------
    scenario : Scenario
        The scenario that was run.
    axes : tuple of str
        Axis names, the columns of ``position``, ``velocity``, ``reference``, ``measured`` and
        ``generalized_force``.
    actuators : tuple of str
        Actuator names, the columns of ``actuator`` and ``commanded``.
    t : numpy.ndarray
        Sample times (s), shape (n,).
    position : numpy.ndarray
        Axis positions (m for s, rad for phi, th1, th2, th3 on the mobile manipulator), shape (n, axes).
    velocity : numpy.ndarray
        Quasi-velocities (m/s, rad/s), shape (n, axes).
    base_xy : numpy.ndarray
        The base's world position (m), shape (n, 2); zeros without a base.
    reference : numpy.ndarray
        The reference of each axis (m, rad), shape (n, axes).
    reference_velocity : numpy.ndarray
        Its time derivative (m/s, rad/s), shape (n, axes).
    measured : numpy.ndarray
        What the sensors reported (m, rad), shape (n, axes).
    generalized_force : numpy.ndarray
        The applied control forces (N, N*m), shape (n, axes).
    actuator : numpy.ndarray
        The applied actuator torques (wheel and joint, N*m, after saturation), shape (n, actuators).
    status : str
        ``"finished"``; ``"diverged"`` when the simulation blew up (then ``t_fail``); on the robots also
        ``"stopped"``, ``"estopped"`` or ``"faulted"``.
    t_fail : float or None
        When the run failed (s); None if it did not.
    wall_time : float
        Wall-clock time the run took (s).
    info : dict
        Notes of the run (for example the failure's cause).
    commanded : numpy.ndarray or None
        What the controller asked of the actuators before saturation (N*m); None for traces recorded without it.
    """

    scenario: Scenario
    axes: tuple[str, ...]
    actuators: tuple[str, ...]
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    base_xy: np.ndarray
    reference: np.ndarray
    reference_velocity: np.ndarray
    measured: np.ndarray
    generalized_force: np.ndarray
    actuator: np.ndarray
    status: str = "finished"
    t_fail: float | None = None
    wall_time: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)
    commanded: np.ndarray | None = None

    def peak_torques(self) -> dict[str, dict[str, float | bool]]:
        """Per actuator: peak |commanded| and |applied| torque (N*m) and whether it saturated."""
        out: dict[str, dict[str, float | bool]] = {}
        for j, name in enumerate(self.actuators):
            applied = float(np.max(np.abs(self.actuator[:, j]))) if self.t.size else 0.0
            cmd = self.commanded if self.commanded is not None else self.actuator
            commanded = float(np.max(np.abs(cmd[:, j]))) if self.t.size else 0.0
            out[name] = {"commanded": commanded, "applied": applied, "saturated": commanded > applied * (1 + 1e-12)}
        return out

    @property
    def error(self) -> np.ndarray:
        """Reference minus true position, (N, n_axes)."""
        return self.reference - self.position

    def axis(self, name: str) -> int:
        """Column of an axis."""
        return self.axes.index(name)

    def running_itae(self) -> np.ndarray:
        """Cumulative ITAE per axis."""
        return running_itae(self.t, self.error)

    def metrics(self) -> dict[str, Any]:
        """Status and per-axis indices (see :mod:`sim.metrics`)."""
        per_axis = {
            name: axis_metrics(self.t, self.position[:, i], self.reference[:, i]) for i, name in enumerate(self.axes)
        }
        return {
            "scenario": self.scenario.name,
            "status": self.status,
            "t_fail": self.t_fail,
            "duration": float(self.t[-1]) if self.t.size else 0.0,
            "samples": int(self.t.size),
            "wall_time": self.wall_time,
            "axes": per_axis,
            "actuators": self.peak_torques(),
        }

    def columns(self) -> tuple[list[str], np.ndarray]:
        """Header and the table of all signals, for CSV."""
        arrays = {k: getattr(self, k) for k in SIGNALS}
        if self.commanded is not None:
            arrays["commanded"] = self.commanded
        return signal_columns(self.axes, self.actuators, arrays)

    def to_csv(self, path: str | Path | None = None) -> str:
        """Write (or return) the CSV text: one row per sample, SI units."""
        names, table = self.columns()
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(names)
        for row in table:
            writer.writerow([repr(float(x)) for x in row])
        text = buf.getvalue()
        if path is not None:
            Path(path).write_text(text)
        return text


SIGNALS = ("t", "position", "velocity", "reference", "reference_velocity", "measured", "generalized_force",
           "actuator", "base_xy")
"""The per-sample arrays of a Trace, in the order of its CSV columns."""


def signal_columns(axes: tuple[str, ...], actuators: tuple[str, ...],
                   arrays: dict[str, np.ndarray]) -> tuple[list[str], np.ndarray]:
    """Header and table of the CSV columns from the arrays of :data:`SIGNALS` (any run of rows of them:
    a whole trace, or one block of a stored one), and ``ucmd_*`` where ``arrays`` has ``commanded``
    (the controller's torques before saturation)."""
    names = ["t"]
    blocks = [arrays["t"].reshape(-1, 1)]
    for label, key, cols in (
        ("pos", "position", axes),
        ("vel", "velocity", axes),
        ("ref", "reference", axes),
        ("refvel", "reference_velocity", axes),
        ("meas", "measured", axes),
        ("force", "generalized_force", axes),
        ("u", "actuator", actuators),
        *((("ucmd", "commanded", actuators),) if arrays.get("commanded") is not None else ()),
    ):
        names += [f"{label}_{c}" for c in cols]
        blocks.append(arrays[key])
    if "base_linear" in axes:
        names += ["x", "y"]
        blocks.append(arrays["base_xy"])
    return names, np.hstack(blocks)

"""Identify what a set of logs can tell: arm, base, or (positions only) the servo lag."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiments.identification.arm import ArmResult, identify_arm
from experiments.identification.base import BaseResult, identify_base
from experiments.identification.diagnostics import AGREE_RELATIVE, PRECISION, Z_LIMIT, Diagnostic, agree
from experiments.identification.estimate import Estimate
from experiments.identification.filtering import CUTOFF_HZ, derivatives, edge_mask
from experiments.identification.logs import ARM_AXES, BASE_AXES, MIN_DURATION, MIN_SAMPLES, Log, LogError, read_log
from robot.model import load_arm
from robot.params import load_params

NO_TORQUE = ("not identifiable: the log has no applied torques (a robot driven by position or velocity "
             "targets, e.g. the real or emulated robots): inertias and friction need the torque")


@dataclass
class IdentificationResult:
    """Everything identified from a set of logs."""

    logs: list[str]
    arm: ArmResult | None = None
    base: BaseResult | None = None
    unidentified: list[Estimate] = field(default_factory=list)
    servo_lag: list[Estimate] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def overlay(self) -> dict[str, Any]:
        """Params overrides (dotted keys) accepted by ``Scenario.params`` and ``controller.model_params``."""
        out: dict[str, Any] = {}
        if self.arm is not None:
            out.update(self.arm.overlay(load_arm(overrides=self.prior_overrides)))
        if self.base is not None:
            out.update(self.base.overlay())
        return out

    prior_overrides: dict[str, Any] = field(default_factory=dict)
    arm_checks: list[Diagnostic] = field(default_factory=list)

    def estimates(self) -> list[Estimate]:
        out: list[Estimate] = []
        if self.arm is not None:
            out += self.arm.physical
        if self.base is not None:
            out += self.base.estimates
        return out + self.unidentified + self.servo_lag

    def diagnostics(self) -> list[Diagnostic]:
        """The checks behind the estimates (:mod:`~experiments.identification.diagnostics`)."""
        return self.arm_checks + (list(self.base.diagnostics) if self.base is not None else [])

    @property
    def diagnostics_passed(self) -> bool:
        """True when every check passed: the estimates can be used as a model."""
        return all(c.passed for c in self.diagnostics())

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"logs": self.logs, "parameters": [e.as_dict() for e in self.estimates()],
                             "overlay": self.overlay(), "notes": self.notes,
                             "diagnostics_passed": self.diagnostics_passed,
                             "diagnostics": [c.as_dict() for c in self.diagnostics()]}
        if self.arm is not None:
            d["arm"] = {"condition_number": self.arm.condition_physical, "rows": self.arm.rows,
                        "residual_rms": dict(zip(ARM_AXES, self.arm.residual_rms, strict=True)),
                        "cutoff_hz": self.arm.cutoff_hz,
                        "base_parameters": [e.as_dict() for e in self.arm.base],
                        "base_parameters_condition_number": self.arm.condition_base, "notes": self.arm.notes}
        if self.base is not None:
            d["base"] = {"condition_number": self.base.condition, "residual_rms": self.base.residual_rms,
                         "notes": self.base.notes}
        return d


def identify_logs(sources: list[str | Path | Log], prior_overrides: dict[str, Any] | None = None,
                  truth_overrides: dict[str, Any] | None = None, coulomb: bool = False,
                  cutoff_hz: float = CUTOFF_HZ, torques_applied: bool = True, com: bool = False) -> IdentificationResult:
    """Identify the robot's parameters from logs, with standard errors and diagnostics.

    Parameters
    ----------
    sources : list of str, Path or Log
        Trace CSVs (``mmlab run``, REST) or CSVs with time (s), positions (rad, m) and torques (N*m).
    prior_overrides : dict or None
        Dotted parameter keys (SI) of the prior: the geometry and the fallback values.
    truth_overrides : dict or None
        The parameters a simulated log was made with (``{}`` = the params file), put beside the
        estimates; None: truth unknown.
    coulomb : bool
        Also identify Coulomb friction (N*m).
    cutoff_hz : float
        Cut-off of the zero-phase low-pass filter that gives velocities and accelerations (Hz).
    torques_applied : bool
        False: the torque columns are not what the robot received (a run on the real or emulated robots,
        where CTP's torque only feeds the model that makes position targets); they are ignored.
    com : bool
        Also identify where the shoulder's and the elbow's COM lie along their links.

    Returns
    -------
    IdentificationResult
        The arm's and the base's estimates (SI), their diagnostics and the params overlay.

    Raises
    ------
    LogError
        No logs, or a log that cannot be read (the message names the file and the problem).
    """
    if not sources:
        raise LogError("no logs given")
    logs = [s if isinstance(s, Log) else read_log(s) for s in sources]
    if not torques_applied:
        for lg in logs:
            lg.torques = {}
    prior_overrides = dict(prior_overrides or {})
    prior = load_params(prior_overrides)
    truth = load_params(truth_overrides) if truth_overrides is not None else None
    res = IdentificationResult([lg.path for lg in logs], prior_overrides=prior_overrides)
    moving = [lg for lg in logs if lg.has_arm and lg.has_base and _base_moves(lg)]
    arm_logs = [lg for lg in logs if lg.has_arm and lg.arm_torques_known() and lg not in moving]
    if moving:
        res.notes.append(f"{len(moving)} log(s) left out of the arm's identification: the base moves in them and the "
                         "arm's regressor is for a fixed mount")
    base_logs = [lg for lg in logs if lg.has_base and lg.base_torques_known()]
    if arm_logs:
        res.arm = identify_arm(arm_logs, load_arm(prior), coulomb, cutoff_hz,
                               load_arm(truth) if truth is not None else None, com=com)
        res.arm_checks = arm_halves(res.arm, arm_logs, prior, coulomb, cutoff_hz, com)
    elif any(lg.has_arm for lg in logs):
        res.unidentified += [Estimate(n, None, None, False, None, NO_TORQUE)
                             for n in ("arm.m1", "arm.m2", "arm.m3", "arm.friction", "arm.armature")]
    if base_logs:
        res.base = identify_base(base_logs, prior, cutoff_hz, truth)
        res.base.diagnostics += precise(res.base.estimates)
    elif any(lg.has_base for lg in logs):
        res.unidentified += [Estimate(n, None, None, False, None, NO_TORQUE)
                             for n in ("base.mass", "base.yaw_inertia", "base.linear_friction", "base.angular_friction")]
    position_only = [lg for lg in logs if lg not in arm_logs and lg not in base_logs and lg not in moving]
    if position_only:
        res.servo_lag = servo_lag(position_only, cutoff_hz)
        res.notes.append(f"{len(position_only)} log(s) without torques: only each axis's closed-loop lag "
                         "(reference to measured position, first order) is identifiable from them")
    return res


ARM_CUTOFF_FACTOR = 0.5
"""The arm's filter check refits at this times the cut-off: the arm's excitation is slow (0.5 Hz harmonics), so a
lower cut-off tests the filter's lag and attenuation; a higher one would add encoder noise to the accelerations
(and bias the fit towards zero through the noise, not the filter). The base's manoeuvres are fast transients:
its check doubles the cut-off."""

BASE_STILL = 1e-3
"""m or rad: a base that moves less than this in a log counts as a fixed mount for the arm."""


def _base_moves(log: Log) -> bool:
    return any(float(np.ptp(log.positions[a])) > BASE_STILL for a in BASE_AXES)


def servo_lag(logs: list[Log], cutoff_hz: float = CUTOFF_HZ) -> list[Estimate]:
    """Lag d (s) per axis of the measured position behind the reference, r(t) - q(t) = d r'(t) (least squares).

    The first-order term of q(t) = r(t - d); for a first-order servo q' = (r - q)/T it gives d = T at
    low frequency. Needs the reference columns (``ref_<axis>``) and a reference that moves.
    """
    out = []
    for axis in ARM_AXES + BASE_AXES:
        xs, ys = [], []
        for log in logs:
            if axis not in log.positions or axis not in log.references:
                continue
            dt = float(np.mean(np.diff(log.t)))
            both = np.column_stack([log.references[axis], log.positions[axis]])
            filt, vel, _ = derivatives(both, dt, cutoff_hz)
            keep = edge_mask(len(log.t), dt)
            xs.append(vel[keep, 0])
            ys.append(filt[keep, 0] - filt[keep, 1])
        if not xs:
            continue
        x, y = np.concatenate(xs), np.concatenate(ys)
        if np.max(np.abs(x)) < 1e-3:
            out.append(Estimate(f"lag_{axis}", None, None, False, None, "not identifiable: the reference never moved"))
            continue
        d = float(x @ y / (x @ x))
        r = y - d * x
        se = float(np.sqrt((r @ r) / max(x.size - 1, 1) / (x @ x)))
        out.append(Estimate(f"lag_{axis}", d, se, True, None, "s, measured position behind the reference"))
    return out


def _half(log: Log, first: bool) -> Log | None:
    """The first or second half of a log in time (None when too short to identify from)."""
    n = log.t.size // 2
    sl = slice(0, n) if first else slice(n, None)
    if log.t[sl].size < MIN_SAMPLES or float(np.ptp(log.t[sl])) < MIN_DURATION:
        return None
    return Log(log.path, log.t[sl], {k: v[sl] for k, v in log.positions.items()},
               {k: v[sl] for k, v in log.torques.items()})


def arm_halves(arm: ArmResult, logs: list[Log], prior: Any, coulomb: bool, cutoff_hz: float,
               com: bool) -> list[Diagnostic]:
    """Identify the arm again from each half of the logs; a parameter whose halves disagree by more
    than :data:`~experiments.identification.diagnostics.Z_LIMIT` standard errors is marked not
    identifiable, and every standard error is raised to at least half the halves' difference."""
    halves = [[h for lg in logs if (h := _half(lg, first)) is not None] for first in (True, False)]
    if not all(halves):
        return [Diagnostic("arm: halves agree", False, "the logs are too short to identify from each half")]
    fits = [{e.name: e for e in identify_arm(h, load_arm(prior), coulomb, cutoff_hz, None, com=com).physical}
            for h in halves]
    other = ARM_CUTOFF_FACTOR * cutoff_hz
    cut2 = {e.name: e for e in identify_arm(logs, load_arm(prior), coulomb, other, None, com=com).physical}
    checks = []
    for k, e in enumerate(arm.physical):
        c = cut2.get(e.name)
        if e.identifiable and e.value is not None and c is not None and c.value is not None:
            shift = abs(c.value - e.value)
            ok, z = agree(e.value, c.value, e.std_error or 0.0, c.std_error or 0.0)
            detail = (f"{e.value:.4g} at {cutoff_hz:g} Hz, {c.value:.4g} at {other:g} Hz, {z:.2g} standard "
                      f"errors apart (limit {Z_LIMIT:g}, or {AGREE_RELATIVE:.0%})")
            checks.append(Diagnostic(f"{e.name}: independent of the filter", ok, detail))
            if not ok:
                arm.physical[k] = Estimate(e.name, None, None, False, e.truth,
                                           f"not identifiable from these logs: {detail} (fit {e.value:.4g})")
                continue
            arm.physical[k] = e = Estimate(e.name, e.value, max(e.std_error or 0.0, shift), True, e.truth, e.note)
        a, b = fits[0].get(e.name), fits[1].get(e.name)
        if not e.identifiable or a is None or b is None:
            continue
        if not (a.identifiable and b.identifiable) or a.value is None or b.value is None:
            ok, detail = False, "not identifiable from one half of the logs"
        else:
            diff = abs(a.value - b.value)
            ok, z = agree(a.value, b.value, a.std_error or 0.0, b.std_error or 0.0)
            detail = (f"{a.value:.4g} and {b.value:.4g} from the two halves, {z:.2g} standard errors apart "
                      f"(limit {Z_LIMIT:g}, or {AGREE_RELATIVE:.0%})")
            if ok:
                arm.physical[k] = Estimate(e.name, e.value, max(e.std_error or 0.0, 0.5 * diff), True, e.truth, e.note)
        checks.append(Diagnostic(f"{e.name}: halves agree", ok, detail))
        if not ok:
            arm.physical[k] = Estimate(e.name, None, None, False, e.truth,
                                       f"not identifiable from these logs: {detail} (fit {e.value:.4g})")
    return checks + precise(arm.physical)


def precise(estimates: list[Estimate]) -> list[Diagnostic]:
    """Mark not identifiable (in place) every estimate whose standard error exceeds
    :data:`~experiments.identification.diagnostics.PRECISION` of its value: the log cannot tell it to the
    precision a model needs. One diagnostic per estimate tested (all pass: refusing is not a failure)."""
    checks = []
    for k, e in enumerate(estimates):
        if not e.identifiable or e.value is None or e.std_error is None:
            continue
        rel = e.std_error / abs(e.value) if e.value else math.inf
        ok = rel <= PRECISION
        checks.append(Diagnostic(f"{e.name}: precision", True, f"standard error {rel:.2%} of the value (limit {PRECISION:.0%})"
                                 + ("" if ok else ": reported not identifiable")))
        if not ok:
            estimates[k] = Estimate(e.name, None, None, False, e.truth,
                                    f"not identifiable from these logs: {e.value:.4g} +- {e.std_error:.2g}, a standard "
                                    f"error over {PRECISION:.0%} of the value")
    return checks

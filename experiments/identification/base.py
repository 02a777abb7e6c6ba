"""Base identification: mass, yaw inertia Jb, Cv and Cw from wheel-torque runs.

The thesis's base (eqs. 2.13-2.14, B matrix eq. 2.15):
``m v' + Cv v = F``, ``F = tau_r/(2 Rr) + tau_l/(2 Rl)`` (half the physical
traction, as the thesis writes it) and ``Jb w' + Cw w = tau``, ``tau = L
(tau_r/(2 Rr) - tau_l/(2 Rl))``. Both are linear in (m, Cv) and (Jb, Cw):
least squares on the filtered first-order responses of s and phi, stacked
over the logs. The wheel radii and track are geometry, taken from the prior.
With the arm on board (a mobile-manipulator log) the wheels move base and
arm together: the arm's part of the base's generalized force, sample by sample
(the whole robot's inverse dynamics with the prior's arm, along the logged arm
and base motion, minus the base's own ``m v' + Cv v`` and ``Jb w' + Cw w``), is
subtracted before the fit. A constant share at the mean arm pose, as earlier,
left the arm's reaction when it moves and the turn's coupling in the fit: on the
console's default PD run (the arm stepping while the base drives and turns)
it gave a base mass of 5.48 +- 0.03 kg for 12 (docs/identification.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from experiments.identification.diagnostics import (
    BLOCK_S,
    PREDICTION_FACTOR,
    PREDICTION_FLOOR,
    Z_LIMIT,
    Diagnostic,
    HeldOut,
    agree,
    held_out,
    honest_fit,
)
from experiments.identification.estimate import Estimate, condition_number, identifiable_columns
from experiments.identification.filtering import CUTOFF_HZ, derivatives, edge_mask, lowpass
from experiments.identification.logs import ARM_AXES, Log
from robot.model import load_mobile_manipulator
from robot.params import RobotParams, load_params

COULOMB_SPEED = 0.05
"""the Coulomb check's sign(v) is tanh(v / (this x the peak speed))"""
MIN_SPEED = {"linear": 1e-2, "angular": 1e-2}
"""A direction is unidentifiable when its speed never exceeds this (m/s, rad/s) in the logs."""


@dataclass
class BaseResult:
    estimates: list[Estimate]
    condition: dict[str, float | None]
    residual_rms: dict[str, float | None]
    notes: list[str] = field(default_factory=list)
    series: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """Per direction: (measured generalized force, model prediction) rows, for the residual plot."""
    arm_share: dict[str, float] = field(default_factory=dict)
    """The arm's share of the mass and yaw inertia at the mean pose (prior model), by parameter key."""
    diagnostics: list[Diagnostic] = field(default_factory=list)

    def overlay(self) -> dict:
        return {e.name: float(e.value) for e in self.estimates if e.identifiable and e.value is not None}


def _base_rows(logs: list[Log], p: RobotParams, cutoff_hz: float) -> tuple[dict, dict, dict, np.ndarray]:
    """Per direction the regressor rows ([acceleration, velocity], generalized force less the arm's part),
    the arm's shares at the mean poses, the peak speeds, and each row's time block (:data:`BLOCK_S`)."""
    b = p.base
    rows: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {"linear": [], "angular": []}
    shares: dict[str, list[float]] = {"linear": [], "angular": []}
    peak = {"linear": 0.0, "angular": 0.0}
    blocks: list[np.ndarray] = []
    for log in logs:
        dt = float(np.mean(np.diff(log.t)))
        pos = np.column_stack([log.positions["base_linear"], log.positions["base_angular"]])
        _, vel, acc = derivatives(pos, dt, cutoff_hz)
        tr, tl = log.torques["tau_r"], log.torques["tau_l"]
        gen = np.column_stack([tr / (2 * b.wheel_radius_right) + tl / (2 * b.wheel_radius_left),
                               b.track * (tr / (2 * b.wheel_radius_right) - tl / (2 * b.wheel_radius_left))])
        gen = lowpass(gen, dt, cutoff_hz)
        keep = edge_mask(len(log.t), dt)
        if log.has_arm:
            arm_q = np.column_stack([log.positions[a] for a in ARM_AXES])
            gen = gen - arm_reaction(p, pos[:, 1], vel, acc, *derivatives(arm_q, dt, cutoff_hz))
            share = arm_share(p, np.array([np.mean(log.positions[a]) for a in ARM_AXES]))
            shares["linear"].append(share["base.mass"])
            shares["angular"].append(share["base.yaw_inertia"])
        for j, d in enumerate(("linear", "angular")):
            rows[d].append((np.column_stack([acc[keep, j], vel[keep, j]]), gen[keep, j]))
            peak[d] = max(peak[d], float(np.max(np.abs(vel[keep, j]))))
        first = int(blocks[-1].max()) + 1 if blocks else 0
        blocks.append(first + np.floor((log.t[keep] - log.t[0]) / BLOCK_S).astype(int))
    return rows, shares, peak, np.concatenate(blocks)


def _judged_estimates(names: tuple[str, ...], theta: np.ndarray, se: np.ndarray, ho: HeldOut | None, theta2: np.ndarray | None,
                      se2: np.ndarray | None, theta_c: np.ndarray, se_c: np.ndarray, true: dict[str, float | None],
                      cutoff_hz: float, cut2: float | None) -> tuple[list[Estimate], list[Diagnostic]]:
    """Each of one direction's parameters judged by the checks (held-out halves, a doubled filter cut-off
    ``cut2`` Hz, a Coulomb term): its estimate, reported not identifiable when a check fails, and the checks."""
    estimates: list[Estimate] = []
    checks: list[Diagnostic] = []
    for j, name in enumerate(names):
        failed, floor = [], float(se[j])
        if ho is None or not ho.prediction_ok:
            failed.append("the model does not predict held-out blocks" if ho is not None else
                          "no held-out check possible")
        if ho is not None:
            ok, z = agree(float(ho.theta[0][j]), float(ho.theta[1][j]), float(ho.se[0][j]), float(ho.se[1][j]))
            floor = max(floor, 0.5 * abs(float(ho.theta[0][j] - ho.theta[1][j])))
            checks.append(Diagnostic(f"{name}: halves agree", ok, f"{ho.theta[0][j]:.4g} vs {ho.theta[1][j]:.4g} "
                                     f"on alternate blocks, {z:.2g} standard errors apart (limit {Z_LIMIT:g})"))
            if not ok:
                failed.append(f"alternate blocks give {ho.theta[0][j]:.4g} and {ho.theta[1][j]:.4g}")
        if theta2 is not None and se2 is not None:
            ok, z2 = agree(float(theta[j]), float(theta2[j]), float(se[j]), float(se2[j]))
            floor = max(floor, abs(float(theta[j] - theta2[j])))
            checks.append(Diagnostic(f"{name}: independent of the filter", ok,
                                     f"{theta[j]:.4g} at {cutoff_hz:g} Hz, {theta2[j]:.4g} at {cut2:g} Hz, "
                                     f"{z2:.2g} standard errors apart (limit {Z_LIMIT:g})"))
            if not ok:
                failed.append(f"the filter's cut-off moves it from {theta[j]:.4g} to {theta2[j]:.4g}")
        ok, zc = agree(float(theta[j]), float(theta_c[j]), float(se[j]), float(se_c[j]))
        floor = max(floor, abs(float(theta[j] - theta_c[j])))
        checks.append(Diagnostic(f"{name}: independent of Coulomb friction", ok,
                                 f"{theta[j]:.4g} viscous only, {theta_c[j]:.4g} with a Coulomb term of "
                                 f"{theta_c[2]:.3g}, {zc:.2g} standard errors apart (limit {Z_LIMIT:g})"))
        if not ok:
            failed.append(f"a Coulomb friction term (unmodelled: slip, dry friction) moves it from {theta[j]:.4g} "
                          f"to {theta_c[j]:.4g}")
        if failed:
            estimates.append(Estimate(name, None, None, False, true[name],
                                      f"not identifiable from these logs: {'; '.join(failed)} (fit {theta[j]:.4g})"))
        else:
            estimates.append(Estimate(name, float(theta[j]), floor, True, true[name]))
    return estimates, checks


def identify_base(logs: list[Log], prior: RobotParams | None = None, cutoff_hz: float = CUTOFF_HZ,
                  truth: RobotParams | None = None) -> BaseResult:
    """Identify (m, Cv) and (Jb, Cw) from logs with base positions and wheel torques, with the checks of
    :mod:`~experiments.identification.diagnostics` (held-out blocks, a doubled filter cut-off)."""
    p = prior or load_params()
    rows, shares, peak, block = _base_rows(logs, p, cutoff_hz)
    dt = min(float(np.mean(np.diff(lg.t))) for lg in logs)
    cut2 = 2.0 * cutoff_hz if 2.0 * cutoff_hz < 0.5 / dt else None
    rows2 = _base_rows(logs, p, cut2)[0] if cut2 else None
    names = {"linear": ("base.mass", "base.linear_friction"), "angular": ("base.yaw_inertia", "base.angular_friction")}
    true: dict[str, float | None] = dict.fromkeys(names["linear"] + names["angular"])
    if truth is not None:
        true = {"base.mass": truth.base.mass, "base.linear_friction": truth.base.linear_friction,
                "base.yaw_inertia": truth.base.yaw_inertia, "base.angular_friction": truth.base.angular_friction}
    estimates: list[Estimate] = []
    cond: dict[str, float | None] = {}
    rms: dict[str, float | None] = {}
    notes = []
    series = {}
    share_key: dict[str, float] = {}
    checks: list[Diagnostic] = []
    for d in ("linear", "angular"):
        A = np.concatenate([r[0] for r in rows[d]])
        y = np.concatenate([r[1] for r in rows[d]])
        if peak[d] < MIN_SPEED[d] or not identifiable_columns(A).all():
            cond[d], rms[d] = None, None
            why = (f"not identifiable: the base's {d} speed never exceeds {MIN_SPEED[d]:g} in these logs "
                   "(a run that drives it is needed)")
            estimates += [Estimate(n, None, None, False, true[n], why) for n in names[d]]
            checks.append(Diagnostic(f"base {d}: excitation", True,
                                     f"not driven (peak speed {peak[d]:.3g}, below {MIN_SPEED[d]:g}): its parameters are "
                                     "reported not identifiable" if peak[d] < MIN_SPEED[d] else
                                     "the regressor's columns cannot be told apart: its parameters are reported not identifiable"))
            continue
        checks.append(Diagnostic(f"base {d}: excitation", True, f"peak speed {peak[d]:.3g} (need {MIN_SPEED[d]:g})"))
        theta, se, rms[d] = honest_fit(A, y)
        ho = held_out(A, y, block)
        if ho is None:
            checks.append(Diagnostic(f"base {d}: held-out prediction", False,
                                     f"too little data to fit on alternate {BLOCK_S:g} s blocks"))
        else:
            checks.append(Diagnostic(f"base {d}: held-out prediction", ho.prediction_ok,
                                     f"rms error on held-out blocks {ho.prediction_rms:.3g}, the fit implies "
                                     f"{ho.expected_rms:.3g} (limit {PREDICTION_FACTOR:g}x, or {PREDICTION_FLOOR:.0%} of "
                                     f"the signal's {ho.signal_rms:.3g})"))
        theta2 = se2 = None
        if rows2 is not None:
            A2, y2 = np.concatenate([r[0] for r in rows2[d]]), np.concatenate([r[1] for r in rows2[d]])
            theta2, se2, _ = honest_fit(A2, y2)
        coulomb = np.tanh(A[:, 1] / (COULOMB_SPEED * peak[d]))
        theta_c, se_c, _ = honest_fit(np.column_stack([A, coulomb]), y)
        share = float(np.mean(shares[d])) if shares[d] else 0.0
        share_key[names[d][0]] = share
        if share:
            notes.append(f"{names[d][0]}: the arm's part of the base's force (prior arm model, along the logged "
                         f"motion; {share:.4g} of mass or inertia at the mean pose) subtracted")
        judged, judged_checks = _judged_estimates(names[d], theta, se, ho, theta2, se2, theta_c, se_c, true, cutoff_hz, cut2)
        estimates += judged
        checks += judged_checks
        cond[d] = condition_number(A)
        series[d] = (y, A @ theta)
    return BaseResult(estimates, cond, rms, notes, series, share_key, checks)


def arm_share(params: RobotParams, arm_pose: np.ndarray) -> dict[str, float]:
    """The arm's part of the mass and yaw inertia the wheels move (prior model ``params``, arm at ``arm_pose``)."""
    M = load_mobile_manipulator(params).mass_matrix(np.array([0.0, 0.0, 0.0, *arm_pose]))
    return {"base.mass": float(M[0, 0] - params.base.mass), "base.yaw_inertia": float(M[1, 1] - params.base.yaw_inertia)}


def arm_reaction(params: RobotParams, heading: np.ndarray, base_vel: np.ndarray, base_acc: np.ndarray,
                 arm_q: np.ndarray, arm_vel: np.ndarray, arm_acc: np.ndarray) -> np.ndarray:
    """(N, 2) the arm's part of the base's generalized force [F (N), tau (N*m)] along a logged motion.

    The whole robot's inverse dynamics (prior ``params``) at each sample minus the base's own terms
    ``m v' + Cv v`` and ``Jb w' + Cw w``: what the wheels spend on carrying, swinging and turning the arm.
    ``heading`` (N,) rad; base and arm rates and accelerations (N, 2), (N, 3) from the same filter."""
    model = load_mobile_manipulator(params)
    b = params.base
    out = np.empty((heading.size, 2))
    for k in range(heading.size):
        q = np.array([0.0, 0.0, heading[k], *arm_q[k]])
        tau = model.inverse_dynamics(q, np.concatenate((base_vel[k], arm_vel[k])), np.concatenate((base_acc[k], arm_acc[k])))
        out[k] = tau[:2] - np.array([b.mass * base_acc[k, 0] + b.linear_friction * base_vel[k, 0],
                                     b.yaw_inertia * base_acc[k, 1] + b.angular_friction * base_vel[k, 1]])
    return out

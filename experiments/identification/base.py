"""Base identification: mass, yaw inertia Jb, Cv and Cw from wheel-torque runs.

The thesis's base (eqs. 2.13-2.14, B matrix eq. 2.15):
``m v' + Cv v = F``, ``F = tau_r/(2 Rr) + tau_l/(2 Rl)`` (half the physical
traction, as the thesis writes it) and ``Jb w' + Cw w = tau``, ``tau = L
(tau_r/(2 Rr) - tau_l/(2 Rl))``. Both are linear in (m, Cv) and (Jb, Cw):
least squares on the filtered first-order responses of s and phi, stacked
over the logs. The wheel radii and track are geometry, taken from the prior.
With the arm on board (a mobile-manipulator log) the wheels move base and
arm together: the arm's share of the linear mass and yaw inertia, from the
prior model at the log's mean arm pose, is subtracted (the arm held still).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from experiments.identification.estimate import Estimate, condition_number, identifiable_columns
from experiments.identification.filtering import CUTOFF_HZ, derivatives, edge_mask, lowpass
from experiments.identification.logs import ARM_AXES, Log
from robot.model import load_mobile_manipulator
from robot.params import RobotParams, load_params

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
    """The arm's share subtracted from the mass and yaw inertia (prior model), by parameter key."""

    def overlay(self) -> dict:
        return {e.name: float(e.value) for e in self.estimates if e.identifiable and e.value is not None}


def identify_base(logs: list[Log], prior: RobotParams | None = None, cutoff_hz: float = CUTOFF_HZ,
                  truth: RobotParams | None = None) -> BaseResult:
    """Identify (m, Cv) and (Jb, Cw) from logs with base positions and wheel torques."""
    p = prior or load_params()
    b = p.base
    rows: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {"linear": [], "angular": []}
    shares: dict[str, list[float]] = {"linear": [], "angular": []}
    peak = {"linear": 0.0, "angular": 0.0}
    for log in logs:
        dt = float(np.mean(np.diff(log.t)))
        pos = np.column_stack([log.positions["base_linear"], log.positions["base_angular"]])
        _, vel, acc = derivatives(pos, dt, cutoff_hz)
        tr, tl = log.torques["tau_r"], log.torques["tau_l"]
        gen = np.column_stack([tr / (2 * b.wheel_radius_right) + tl / (2 * b.wheel_radius_left),
                               b.track * (tr / (2 * b.wheel_radius_right) - tl / (2 * b.wheel_radius_left))])
        gen = lowpass(gen, dt, cutoff_hz)
        keep = edge_mask(len(log.t), dt)
        for j, d in enumerate(("linear", "angular")):
            rows[d].append((np.column_stack([acc[keep, j], vel[keep, j]]), gen[keep, j]))
            peak[d] = max(peak[d], float(np.max(np.abs(vel[keep, j]))))
        if log.has_arm:
            share = arm_share(p, np.array([np.mean(log.positions[a]) for a in ARM_AXES]))
            shares["linear"].append(share["base.mass"])
            shares["angular"].append(share["base.yaw_inertia"])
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
    for d in ("linear", "angular"):
        A = np.concatenate([r[0] for r in rows[d]])
        y = np.concatenate([r[1] for r in rows[d]])
        if peak[d] < MIN_SPEED[d] or not identifiable_columns(A).all():
            cond[d], rms[d] = None, None
            why = (f"not identifiable: the base's {d} speed never exceeds {MIN_SPEED[d]:g} in these logs "
                   "(a run that drives it is needed)")
            estimates += [Estimate(n, None, None, False, true[n], why) for n in names[d]]
            continue
        theta, *_ = np.linalg.lstsq(A, y, rcond=None)
        r = y - A @ theta
        sigma2 = float(r @ r) / max(A.shape[0] - 2, 1)
        se = np.sqrt(np.diag(sigma2 * np.linalg.inv(A.T @ A)))
        share = float(np.mean(shares[d])) if shares[d] else 0.0
        share_key[names[d][0]] = share
        if share:
            notes.append(f"{names[d][0]}: the arm's share {share:.4g} (prior model, mean arm pose) subtracted")
        estimates.append(Estimate(names[d][0], float(theta[0]) - share, float(se[0]), True, true[names[d][0]]))
        estimates.append(Estimate(names[d][1], float(theta[1]), float(se[1]), True, true[names[d][1]]))
        cond[d] = condition_number(A)
        rms[d] = float(np.sqrt(np.mean(r**2)))
        series[d] = (y, A @ theta)
    return BaseResult(estimates, cond, rms, notes, series, share_key)


def arm_share(params: RobotParams, arm_pose: np.ndarray) -> dict[str, float]:
    """The arm's part of the mass and yaw inertia the wheels move (prior model ``params``, arm at ``arm_pose``)."""
    M = load_mobile_manipulator(params).mass_matrix(np.array([0.0, 0.0, 0.0, *arm_pose]))
    return {"base.mass": float(M[0, 0] - params.base.mass), "base.yaw_inertia": float(M[1, 1] - params.base.yaw_inertia)}

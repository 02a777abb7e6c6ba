"""Arm identification: link masses, armatures and friction from positions and joint torques."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from experiments.identification.com import SEPARATE_SE, fit_coms
from experiments.identification.estimate import Estimate, bounded_wls, condition_number, identifiable_columns
from experiments.identification.filtering import CUTOFF_HZ, derivatives, edge_mask, lowpass
from experiments.identification.logs import ARM_ACTUATORS, ARM_AXES, Log
from experiments.identification.regressor import (
    base_parameters,
    physical_map,
    physical_names,
    standard_names,
    standard_parameters,
    standard_regressor,
)
from robot.model import DynamicsModel, load_arm

DECIMATE_HZ = 200.0
"""Rows are taken at this rate after filtering (the filtered signals hold nothing above the cut-off)."""


@dataclass
class ArmData:
    """Filtered samples of the arm from one or more logs."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray


@dataclass
class ArmResult:
    """Physical and base parameters of the arm with their statistics."""

    physical: list[Estimate]
    base: list[Estimate]
    condition_physical: float
    condition_base: float
    rows: int
    residual_rms: list[float]
    cutoff_hz: float
    samples: ArmData
    predicted: np.ndarray
    notes: list[str] = field(default_factory=list)
    com_overlay: dict = field(default_factory=dict)
    """With the COMs identified: ``arm.com_fraction`` and, for a link told only by its first moment, the
    (mass, COM) pair of the fit, which has that moment (the model needs both numbers)."""

    def overlay(self, prior: DynamicsModel) -> dict:
        """Params overrides (dotted keys) of what was identified; the rest keeps the prior's values."""
        out: dict = {}
        est = {e.name: e for e in self.physical}
        for key in ("arm.m1", "arm.m2", "arm.m3"):
            if est[key].identifiable:
                out[key] = float(est[key].value)  # type: ignore[arg-type]
        out.update(self.com_overlay)
        for kind, key in (("friction", "arm.friction"), ("armature", "arm.armature")):
            prior_vals = list(getattr(prior.params.arm, kind))
            vals = [float(est[f"{kind}_{j}"].value) if est[f"{kind}_{j}"].identifiable else float(prior_vals[i])  # type: ignore[arg-type]
                    for i, j in enumerate(ARM_AXES)]
            if any(est[f"{kind}_{j}"].identifiable for j in ARM_AXES):
                out[key] = vals
        return out


def arm_samples(logs: list[Log], cutoff_hz: float = CUTOFF_HZ) -> ArmData:
    """Filtered, trimmed and decimated (q, qd, qdd, tau) of every log, stacked."""
    parts = []
    for log in logs:
        dt = float(np.mean(np.diff(log.t)))
        q = np.column_stack([log.positions[a] for a in ARM_AXES])
        tau = np.column_stack([log.torques[a] for a in ARM_ACTUATORS])
        qf, qd, qdd = derivatives(q, dt, cutoff_hz)
        tauf = lowpass(tau, dt, cutoff_hz)
        keep = edge_mask(len(log.t), dt)
        step = max(1, int(round(1.0 / (DECIMATE_HZ * dt))))
        idx = np.flatnonzero(keep)[::step]
        parts.append((qf[idx], qd[idx], qdd[idx], tauf[idx]))
    return ArmData(*(np.concatenate([p[i] for p in parts]) for i in range(4)))


def _physical_estimates(names: list[str], ok: np.ndarray, theta: np.ndarray, se: np.ndarray, apart: list[int],
                        truth_phys: np.ndarray | None) -> list[Estimate]:
    """One :class:`Estimate` per physical parameter: ``theta``/``se`` hold the identifiable ones (``ok``) in order;
    the masses of the links in ``apart`` are told only with their COM."""
    physical = []
    k = 0
    for i, name in enumerate(names):
        t_val = None if truth_phys is None else float(truth_phys[i])
        if ok[i] and name in (f"arm.m{j + 1}" for j in apart):
            physical.append(Estimate(name, None, None, False, t_val, (
                "not identifiable apart from its COM: see first_moment_*; the overlay keeps a pair with that moment")))
            k += 1
        elif ok[i]:
            at_bound = theta[k] <= 1e-12
            physical.append(Estimate(name, float(theta[k]), float(se[k]), True, t_val,
                                     "at its bound (>= 0)" if at_bound else ""))
            k += 1
        else:
            physical.append(Estimate(name, None, None, False, t_val, _why_unidentifiable(name)))
    return physical


def _base_parameter_estimates(Y: np.ndarray, b: np.ndarray, w: np.ndarray, truth: DynamicsModel | None,
                              coulomb: bool) -> tuple[list[Estimate], np.ndarray, str]:
    """The base parameters of the standard set (no geometric prior), least squares on the weighted regressor:
    their estimates, the weighted base regressor (for its condition number) and a note on their count."""
    std_names = standard_names(coulomb)
    Ys = Y.reshape(-1, Y.shape[2]) * w[:, None]
    bp = base_parameters(Ys, std_names)
    Yb = Ys[:, bp.independent]
    beta, *_ = np.linalg.lstsq(Yb, b * w, rcond=None)
    rb = b * w - Yb @ beta
    cov = float(rb @ rb) / max(Yb.shape[0] - Yb.shape[1], 1) * np.linalg.inv(Yb.T @ Yb)
    beta_true = bp.map(standard_parameters(truth, coulomb)) if truth is not None else None
    base = [Estimate(expr, float(beta[i]), float(np.sqrt(cov[i, i])), True,
                     None if beta_true is None else float(beta_true[i]))
            for i, expr in enumerate(bp.expressions())]
    base += [Estimate(name, None, None, False, None, "no effect on any joint torque in these logs")
             for name in bp.unidentifiable]
    note = (f"{len(bp.independent)} base parameters of {len(std_names)} standard ones; "
            f"{len(bp.unidentifiable)} standard parameters have no effect at all")
    return base, Yb, note


def identify_arm(logs: list[Log], prior: DynamicsModel | None = None, coulomb: bool = False,
                 cutoff_hz: float = CUTOFF_HZ, truth: DynamicsModel | None = None, com: bool = False) -> ArmResult:
    """Identify the arm from logs with arm positions and torques.

    ``prior`` gives the geometry (link lengths, and the COM positions unless
    ``com``: the rods of the params file) and the fallback values; ``truth``,
    when known (a simulated log), is put beside the estimates. ``com``: also
    identify where the shoulder's and the elbow's COM lie along their links
    (:mod:`experiments.identification.com`); without it a COM error of the
    prior stays in the identified model, its masses absorbing part of it.
    """
    prior = prior or load_arm()
    data = arm_samples(logs, cutoff_hz)
    Y = standard_regressor(prior, data.q, data.qd, data.qdd, coulomb)
    n = data.q.shape[0]
    b = data.tau.reshape(-1)
    groups = np.tile(np.arange(3), n)
    notes = []
    # physical parameters
    G = physical_map(prior, coulomb)
    A = (Y @ G).reshape(-1, G.shape[1])
    names = physical_names(coulomb)
    ok = identifiable_columns(A)
    lower = np.zeros(int(ok.sum()))
    theta, se, w = bounded_wls(A[:, ok], b, groups, lower)
    com_estimates: list[Estimate] = []
    apart: list[int] = []
    """Links whose mass is told only with its COM (their first moment)."""
    if com:
        fit = fit_coms(Y, b, w, prior, ok, coulomb)
        prior = fit.model
        G = physical_map(prior, coulomb)
        A = (Y @ G).reshape(-1, G.shape[1])
        ok = identifiable_columns(A)
        theta, se, w = bounded_wls(A[:, ok], b, groups, np.zeros(int(ok.sum())))
        lengths = (prior.params.arm.a2, prior.params.arm.a3)
        for k, joint in enumerate(("shoulder", "elbow")):
            link = k + 1
            t_val = None if truth is None else float(truth.params.arm.com_fraction[link])
            se_c = fit.std_errors[k]
            if se_c is not None and se_c <= SEPARATE_SE:
                com_estimates.append(Estimate(f"com_{joint}", fit.fractions[k], se_c, True, t_val,
                                              "fraction of the link's length from its joint"))
            else:
                apart.append(link)
                com_estimates.append(Estimate(f"com_{joint}", None, None, False, t_val, (
                    f"not identifiable apart from arm.m{link + 1}: only their first moment is (its inertia about the "
                    "joint mixes with the rotor's armature); the overlay keeps a pair with that moment")))
            m_true = None if truth is None else float(getattr(truth.params.arm, f"m{link + 1}")) * float(t_val) * lengths[k]
            com_estimates.append(Estimate(f"first_moment_{joint}", fit.first_moments[k], fit.first_moment_errors[k],
                                          fit.first_moment_errors[k] is not None, m_true,
                                          "kg*m, mass times the COM's distance from the joint"))
        notes.append("COMs of the shoulder and the elbow identified along their links (variable projection); "
                     "the waist's lies on its axis and stays the prior's")
    else:
        notes.append("COMs taken from the prior (arm.com_fraction); the first moments m*c show in the base "
                     "parameters (mcx_*); identify them with com=True (--com)")
    truth_phys = _physical_truth(truth, coulomb) if truth is not None else None
    physical = _physical_estimates(names, ok, theta, se, apart, truth_phys) + com_estimates
    com_overlay: dict = {}
    if com:
        com_overlay["arm.com_fraction"] = [float(c) for c in prior.params.arm.com_fraction]
        for link in apart:
            col = int(np.sum(ok[:link]))
            com_overlay[f"arm.m{link + 1}"] = float(theta[col])
    pred = (A[:, ok] @ theta).reshape(n, 3)
    resid = data.tau - pred
    cond_phys = condition_number(A[:, ok] * w[:, None])
    base, Yb, note = _base_parameter_estimates(Y, b, w, truth, coulomb)
    notes.append(note)
    return ArmResult(physical, base, cond_phys, condition_number(Yb), n * 3,
                     [float(np.sqrt(np.mean(resid[:, j] ** 2))) for j in range(3)], cutoff_hz, data, pred, notes,
                     com_overlay)


def _physical_truth(model: DynamicsModel, coulomb: bool) -> np.ndarray:
    a = model.params.arm
    vals = [a.m1, a.m2, a.m3, *model.pin_model.armature, *model.friction_coefficients()[-3:]]
    if coulomb:
        vals += [0.0, 0.0, 0.0]
    return np.array(vals, dtype=float)


def _why_unidentifiable(name: str) -> str:
    if name == "arm.m1":
        return ("not identifiable: the waist link is a rod along the waist axis with its COM on it, "
                "so its mass changes no joint torque (and on the base only the sum base + arm mass shows)")
    return "not identifiable from these logs: the motion does not excite it (its regressor column is dependent or zero)"

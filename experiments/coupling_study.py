"""The whole-body question as a designed experiment: does whole-body CTP beat decoupled CTP, when, by how much?

**Coupling torque.** For a manoeuvre's reference (positions r, velocities r', accelerations r'' of all
five axes, sampled at 1 kHz) the part of each arm joint's torque due to the base's motion is

    c_j(t) = ID(q, v, a)_j - ID(q, v_arm, a_arm)_j,

``ID`` the inverse dynamics ``M(q) a + C(q, v) v + G(q) + F v`` of the mobile-manipulator model
(:meth:`robot.model.DynamicsModel.inverse_dynamics`, pinocchio), ``q, v, a`` the reference's, and
``v_arm, a_arm`` the same with the base's two entries (forward and yaw) set to zero: the inverse
dynamics with the base held. Gravity, friction and the arm's own inertial terms cancel; what remains
is ``M_ab a_b`` plus every velocity product that involves the base. ``coupling_torque_fraction``
of joint j is ``max_t |c_j(t)|`` over its torque limit (``sim.build.robot_torque_limits`` of the
params file, read at run time).

**Manoeuvres** (:func:`manoeuvres`), chosen by that fraction: the base turning at the traction limit
while the shoulder swings, payload aboard (large); the base accelerating at the traction limit with the
arm outstretched sideways and a tip payload (moderate: a forward acceleration cannot do more, see
``Manoeuvre.expected``); the base asked to turn beyond what its wheels give (large, wheels saturated);
a gentle drive with the arm in its plane of motion (small).
The payload is a params overlay (:func:`payload_overlay`: the params file has no payload field).

**Runs.** PD, decoupled CTP, whole-body CTP and the saturation-aware whole-body CTP on the same
reference, the same torque limits (the params file's, ``robot_torque_limits``), discrete 1 kHz
control, in four sensor cases: ideal sensors or 3-count encoders whose velocity every controller
reads through the same first-order filtered derivative (``SensorSpec.velocity_filter_hz``, cutoff
chosen by :func:`velocity_filter_evidence`), each with the exact model or with a 20 % model error
(:func:`model_error_overlay`, one random direction per seed). Seeds draw the encoder noise and the
model error; the ideal, exact-model case has no random input and is run once.

**Advantage.** Per seed, ``ITAE_total(decoupled) / ITAE_total(whole-body)`` (> 1: whole-body wins),
ITAE summed over the five axes (rad*s and m*s, as the Monte-Carlo does); reported as the median over
seeds with a distribution-free 95 % interval for the median from order statistics
(:func:`median_ci95`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robot.model import load_model
from robot.params import load_params
from sim.axes import ACTUATORS, ARM_AXES, AXES
from sim.build import encode_references, robot_torque_limits
from sim.ensemble import run_ensemble
from sim.kernel.signals import reference_axis
from sim.scenario import Scenario

MODEL = "mobile_manipulator"
RATE_HZ = 1000.0
PAYLOAD_KG = 0.2
"""Tip payload of the large-coupling manoeuvres (kg): a small tool or part, under the Katana 6M's rated
0.5 kg; with more the arm could not hold its outstretched pose within the shoulder's limit."""
CTP_POLES = (400.0, 40.0)
"""CTP gains Kp, Kd of every axis: e'' + 40 e' + 400 e = 0, a double pole at -20 1/s."""
CONTROLLERS = ("pd", "ctp_decoupled", "ctp_wholebody", "ctp_wholebody_saturation")
SENSOR_CASES: dict[str, tuple[bool, bool]] = {
    "ideal": (False, False),
    "ideal_model_error": (False, True),
    "encoder": (True, False),
    "encoder_model_error": (True, True),
}
"""Sensor case -> (3-count encoders through the velocity filter, 20 % model error)."""
NOISE_COUNTS = 3
MODEL_ERROR = 0.20
SEEDS = 30
QUICK_SEEDS = 6
FILTER_CANDIDATES_HZ: tuple[float | None, ...] = (None, 200.0, 100.0, 50.0, 20.0, 10.0, 5.0, 2.0)
"""Velocity estimators compared by :func:`velocity_filter_evidence` (None: the raw difference quotient)."""
PERTURBED = ("arm.m1", "arm.m2", "arm.m3", "arm.friction.0", "arm.friction.1", "arm.friction.2", "arm.armature.0",
             "arm.com_fraction.1", "arm.com_fraction.2", "base.mass", "base.yaw_inertia", "base.linear_friction",
             "base.angular_friction")
"""The controllers' model parameters given an error (with the payload overlay applied first, so the
payload's mass and position are uncertain too)."""


# ----- the robot with a payload ------------------------------------------------------------------
def payload_overlay(mass: float) -> dict[str, Any]:
    """Params overrides for a point ``mass`` (kg) at the tool tip, folded into the elbow link.

    The link's mass becomes ``m3 + mass`` and its COM fraction ``(m3 c3 + mass) / (m3 + mass)``, so mass
    and first moment are exact: gravity and every force of the base's translation on the arm are those
    of a point payload. The link's second moment about its COM stays the model's ``m l^2 / 12`` of the
    new mass: for 0.2 kg 0.0134 instead of a point mass's 0.0162 kg*m^2 (the yaw and swing inertias
    of the outstretched arm are about 1.5 % low).
    """
    if mass < 0.0:
        raise ValueError("payload: the mass must be >= 0 kg")
    if mass == 0.0:
        return {}
    arm = load_params().arm
    m3, com = arm.m3, list(arm.com_fraction)
    com[2] = (m3 * com[2] + mass) / (m3 + mass)
    return {"arm.m3": m3 + mass, "arm.com_fraction": com}


def torque_limits() -> dict[str, float]:
    """Every actuator's limit (N*m), from the params file through :func:`sim.build.robot_torque_limits`."""
    return robot_torque_limits(MODEL, load_params())


# ----- manoeuvres ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Manoeuvre:
    """A designed manoeuvre: references (min-jerk), initial pose, payload, duration (s)."""

    name: str
    description: str
    references: dict[str, dict[str, Any]]
    initial: dict[str, float]
    payload_kg: float
    duration: float
    expected: str
    """``large``, ``moderate`` or ``small``: the coupling it was designed for (checked against the measured
    fraction: above 0.2 of some joint's limit, 0.05-0.2, below 0.01). A forward acceleration a couples
    at most moderately: its waist torque a S cos(e) (S the arm's first moment, e its elevation) is a/g of
    the shoulder's gravity load g S cos(e), which the shoulder's limit bounds, so with a <= 1.2 m/s^2 at
    the traction limit it stays under (1.2 / 9.81) (5.6 / 3.0) = 23 % of the waist's limit."""

    @property
    def params(self) -> dict[str, Any]:
        """The plant's params overrides (the payload)."""
        return payload_overlay(self.payload_kg)


ARM_OUT_SIDEWAYS = {"waist": math.pi / 2, "shoulder": 0.9, "elbow": 0.0}
"""rad: arm stretched out to the left, 52 deg above horizontal (gravity then needs 3.8 of the shoulder's
5.6 N*m with the payload)."""


def manoeuvres() -> dict[str, Manoeuvre]:
    """The designed manoeuvres, large coupling first."""
    def mj(target: float, t0: float, duration: float) -> dict[str, Any]:
        return {"kind": "min_jerk", "target": target, "t0": t0, "duration": duration}

    return {m.name: m for m in (
        Manoeuvre("turn_traction_arm_swing", "the base turns at the traction limit (min-jerk 1.2 rad in 0.9 s) while "
                  "the shoulder swings from 1.5 to 0.8 rad, arm straight, tip payload",
                  {"base_angular": mj(1.2, 0.3, 0.9), "shoulder": mj(0.8, 0.3, 0.9)},
                  {"waist": 0.0, "shoulder": 1.5, "elbow": 0.0}, PAYLOAD_KG, 3.0, "large"),
        Manoeuvre("drive_traction_arm_out", "the base accelerates at the traction limit (min-jerk 0.37 m in 1.5 s) "
                  "with the arm stretched out sideways and a tip payload",
                  {"base_linear": mj(0.37, 0.3, 1.5)}, dict(ARM_OUT_SIDEWAYS), PAYLOAD_KG, 3.0, "moderate"),
        Manoeuvre("turn_beyond_traction_arm_out", "the base is asked to turn 1.2 rad in 0.6 s, more than the wheels "
                  "can give (their limit saturates), arm stretched forward at 52 deg with a tip payload",
                  {"base_angular": mj(1.2, 0.3, 0.6)}, {"waist": 0.0, "shoulder": 0.9, "elbow": 0.0}, PAYLOAD_KG, 3.0,
                  "large"),
        Manoeuvre("gentle_drive_arm_forward", "the base drives 0.2 m in 4 s straight ahead, the arm held forward in "
                  "its plane of motion at 52 deg, no payload", {"base_linear": mj(0.2, 0.3, 4.0)},
                  {"waist": 0.0, "shoulder": 0.9, "elbow": 0.0}, 0.0, 5.0, "small"),
    )}


def reference_samples(man: Manoeuvre) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, r, r', r'') of every axis at the control rate (the kernel's own reference code)."""
    axes = AXES[MODEL]
    p0 = np.array([man.initial.get(a, 0.0) for a in axes])
    sc = Scenario.model_validate({"model": MODEL, "params": man.params, "reference": man.references,
                                  "initial": {"positions": man.initial}, "timing": {"duration": man.duration}})
    kinds, params = encode_references(sc, p0)
    t = np.arange(sc.timing.n_steps + 1) / RATE_HZ
    r, rd, rdd = (np.zeros((t.size, len(axes))) for _ in range(3))
    for k, tk in enumerate(t):
        for i in range(len(axes)):
            r[k, i], rd[k, i], rdd[k, i] = reference_axis(int(kinds[i]), params[i], float(tk))
    return t, r, rd, rdd


BASE_HELD = np.array([0.0, 0.0, 1.0, 1.0, 1.0])
"""Multiplies v or a: the base's entries (forward, yaw) zero, the arm's kept."""


def coupling_at(model: Any, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Arm torques due to the base's motion at one state (N*m): ``ID(q, v, a) - ID(q, v_arm, a_arm)`` on the
    arm's three rows (``model`` the mobile manipulator's; ``q = [x, y, phi, th1, th2, th3]``, ``v`` and ``a``
    quasi-velocities and their rates)."""
    full = model.inverse_dynamics(q, v, a)
    still = model.inverse_dynamics(q, v * BASE_HELD, a * BASE_HELD)
    return full[2:] - still[2:]


def coupling_torques(man: Manoeuvre) -> dict[str, np.ndarray]:
    """Along the reference: ``t``, ``coupling`` (N, 3) arm torques due to the base's motion (module
    docstring), ``acceleration`` (N, 3) what that torque would do to the arm alone, ``M_aa^-1 c`` (rad/s^2),
    ``arm`` (N, 3) the arm's full inverse-dynamics torques, ``wheels`` (N, 2) the wheel torques ``B^-1 ID``
    the whole-body feed-forward asks for."""
    model = load_model(MODEL, load_params(man.params))
    t, r, rd, rdd = reference_samples(man)
    b_inv = np.linalg.inv(model.input_matrix())
    coupling, arm, wheels, accel = (np.zeros((t.size, n)) for n in (3, 3, 2, 3))
    for k in range(t.size):
        q = np.array([0.0, 0.0, r[k, 1], *r[k, 2:]])
        full = model.inverse_dynamics(q, rd[k], rdd[k])
        coupling[k] = coupling_at(model, q, rd[k], rdd[k])
        accel[k] = np.linalg.solve(model.mass_matrix(q)[2:, 2:], coupling[k])
        arm[k] = full[2:]
        wheels[k] = (b_inv @ full)[:2]
    return {"t": t, "coupling": coupling, "arm": arm, "wheels": wheels, "acceleration": accel}


def coupling_summary(man: Manoeuvre) -> dict[str, Any]:
    """Peak coupling torque (N*m) and its fraction of each arm joint's limit; the peak coupling acceleration
    ``M_aa^-1 c`` (rad/s^2) and the error it would leave a CTP that ignores it, ``|M_aa^-1 c| / Kp`` (rad, the
    static error of e'' + Kd e' + Kp e = d); the whole-body feed-forward's peak wheel and arm torques as
    fractions of their limits."""
    tq = coupling_torques(man)
    lim = torque_limits()
    arm_lim = np.array([lim[a] for a in ACTUATORS[MODEL][2:]])
    wheel_lim = np.array([lim[a] for a in ACTUATORS[MODEL][:2]])
    peak = np.max(np.abs(tq["coupling"]), axis=0)
    acc = np.max(np.abs(tq["acceleration"]), axis=0)
    return {
        "coupling_acceleration_peak": dict(zip(ARM_AXES, acc.tolist(), strict=True)),
        "decoupled_error_estimate": dict(zip(ARM_AXES, (acc / CTP_POLES[0]).tolist(), strict=True)),
        "coupling_torque_peak": dict(zip(ARM_AXES, peak.tolist(), strict=True)),
        "coupling_torque_fraction": dict(zip(ARM_AXES, (peak / arm_lim).tolist(), strict=True)),
        "feedforward_arm_fraction": dict(zip(ARM_AXES, (np.max(np.abs(tq["arm"]), axis=0) / arm_lim).tolist(),
                                             strict=True)),
        "feedforward_wheel_fraction": float(np.max(np.abs(tq["wheels"]) / wheel_lim)),
    }


# ----- runs ---------------------------------------------------------------------------------------
def model_error_overlay(plant: dict[str, Any], seed: int, level: float = MODEL_ERROR) -> dict[str, Any]:
    """The controllers' model: the plant's params (``plant`` overrides applied) with each of
    :data:`PERTURBED` times ``1 + level u``, u uniform in [-1, 1] drawn from ``seed``."""
    raw = load_params(plant).model_dump()
    u = np.random.default_rng([seed, 23]).uniform(-1.0, 1.0, len(PERTURBED))
    out: dict[str, Any] = {}
    for key, ui in zip(PERTURBED, u, strict=True):
        part, name, *index = key.split(".")
        if index:
            vals = out.setdefault(f"{part}.{name}", list(raw[part][name]))
            vals[int(index[0])] = float(vals[int(index[0])] * (1.0 + level * ui))
        else:
            out[key] = float(raw[part][name] * (1.0 + level * ui))
    return {**plant, **out}


def pd_gains(man: Manoeuvre) -> dict[str, dict[str, float]]:
    """PD with the CTP's nominal poles on each axis's own inertia at the start pose: Kp = 400 M_ii,
    Kd = 40 M_ii (``M`` the plant's mass matrix; PD has no gravity or coupling model)."""
    model = load_model(MODEL, load_params(man.params))
    p = [man.initial.get(a, 0.0) for a in AXES[MODEL]]
    diag = np.diag(model.mass_matrix(np.array([0.0, 0.0, *p[1:]])))
    kp, kd = CTP_POLES
    return {a: {"kp": kp * m, "kd": kd * m} for a, m in zip(AXES[MODEL], diag, strict=True)}


def scenario(man: Manoeuvre, controller: str, case: str, seed: int, velocity_filter_hz: float | None,
             limits: bool = True, ctp_gains: tuple[float, float] = CTP_POLES) -> Scenario:
    """One run: the same reference, limits, sensor and estimator whatever ``controller`` (``limits=False``:
    no actuator saturates, for the estimator's evidence only; ``ctp_gains``: Kp, Kd of the CTPs, for the
    gains' evidence only)."""
    noisy, wrong = SENSOR_CASES[case]
    kp, kd = ctp_gains
    gains = pd_gains(man) if controller == "pd" else {a: {"kp": kp, "kd": kd} for a in AXES[MODEL]}
    ctrl: dict[str, Any] = {"kind": controller, "gains": gains, "robot_torque_limits": limits}
    if wrong and controller != "pd":
        ctrl["model_params"] = model_error_overlay(man.params, seed)
    sensor: dict[str, Any] = {"kind": "ideal"}
    if noisy:
        sensor = {"kind": "encoder", "noise_counts": NOISE_COUNTS, "seed": seed, "reading": "difference_quotient",
                  "velocity_filter_hz": velocity_filter_hz}
    return Scenario.model_validate({
        "name": f"coupling_{man.name}_{controller}_{case}_{seed}", "model": MODEL, "base_model": "no_slip",
        "params": man.params, "controller": ctrl, "reference": man.references,
        "initial": {"positions": man.initial}, "sensor": sensor,
        "timing": {"duration": man.duration, "control": "discrete", "rate_hz": RATE_HZ},
    })


def case_seeds(case: str, seeds: int) -> list[int]:
    """The seeds of a case: one run when it has no random input (ideal sensors, exact model)."""
    noisy, wrong = SENSOR_CASES[case]
    return list(range(seeds)) if (noisy or wrong) else [0]


# ----- statistics ---------------------------------------------------------------------------------
def median_ci95(values: np.ndarray | list[float]) -> dict[str, Any]:
    """Median of ``values`` and a distribution-free 95 % interval for the population median.

    Order statistics: the interval ``[x_(k), x_(n+1-k)]`` (sorted, 1-based) with the largest k whose
    binomial coverage ``1 - 2 P(Bin(n, 1/2) <= k - 1)`` is at least 0.95 (n = 20: k = 6, 95.9 %). For
    n < 6 no such interval exists: [min, max] and its (lower) coverage are given. A single value (a
    case with no random input) is exact: its interval is the value itself, coverage 1.
    """
    x = np.sort(np.asarray(values, dtype=float))
    n = x.size
    if n == 0:
        raise ValueError("values: need at least one")
    med = float(np.median(x))
    if n == 1:
        return {"median": med, "ci95": [med, med], "coverage": 1.0, "n": 1, "method": "exact (no random input)"}
    cdf = np.cumsum([math.comb(n, i) for i in range(n + 1)]) / 2.0**n
    k = 1
    while k + 1 <= n // 2 and 1.0 - 2.0 * cdf[k] >= 0.95:
        k += 1
    coverage = 1.0 - 2.0 * cdf[k - 1]
    return {"median": med, "ci95": [float(x[k - 1]), float(x[n - k])], "coverage": float(coverage), "n": int(n),
            "method": "order statistics (binomial, distribution-free)"}


# ----- the velocity estimator's evidence ----------------------------------------------------------
def velocity_filter_evidence(mans: dict[str, Manoeuvre], seeds: int = 3) -> dict[str, Any]:
    """Velocity-error RMS of each estimator in :data:`FILTER_CANDIDATES_HZ` on the manoeuvres' true
    trajectories (whole-body CTP, ideal sensors), read through 3-count encoders at 1 kHz by the loop's
    own sensor code (:func:`sim.readings.sensor_readings`), ``seeds`` noise draws each. ``rms``: per
    estimator, manoeuvre and axis (m/s, rad/s). The choice: the candidate with the lowest RMS over every
    axis, manoeuvre and seed, each axis's error in encoder counts per control period (one count's
    difference quotient), so metres and radians weigh alike and noise and lag are measured in one unit."""
    from sim.build import sensor_quantum
    from sim.readings import sensor_readings
    from sim.simulation import run_scenario

    axes = AXES[MODEL]
    rows: dict[str, dict[str, float]] = {}
    score: dict[str, list[float]] = {}
    for man in mans.values():
        truth = run_scenario(scenario(man, "ctp_wholebody", "ideal", 0, None))
        states = np.hstack((truth.position, truth.velocity))
        count_rate = sensor_quantum(MODEL, load_params(man.params)) * RATE_HZ  # one count per period
        for cutoff in FILTER_CANDIDATES_HZ:
            label = "difference" if cutoff is None else f"{cutoff:g} Hz"
            errs = []
            for seed in range(seeds):
                _, vm = sensor_readings(scenario(man, "ctp_wholebody", "encoder", seed, cutoff), states)
                errs.append(vm[1:] - truth.velocity[1:])
            rms = np.sqrt(np.mean(np.vstack(errs) ** 2, axis=0))
            for a, v in zip(axes, rms, strict=True):
                rows.setdefault(label, {})[f"{man.name}.{a}"] = float(v)
            score.setdefault(label, []).extend((rms / count_rate).tolist())
    overall = {label: float(np.sqrt(np.mean(np.square(v)))) for label, v in score.items()}
    best = min(overall, key=lambda k: overall[k])
    chosen = None if best == "difference" else float(best.removesuffix(" Hz"))
    return {"candidates": list(FILTER_CANDIDATES_HZ), "rms": rows, "rms_counts_per_period": overall, "chosen": best,
            "chosen_hz": chosen, "seeds": seeds}


def estimator_sensitivity(man: Manoeuvre, seeds: int, threads: int | None = None) -> dict[str, Any]:
    """Whole-body advantage (decoupled / whole-body total ITAE, median and 95 % interval over ``seeds``) on
    ``man`` with 3-count encoders and an exact model, for every candidate estimator: whether the verdict
    depends on how the velocity is read; and the raw difference quotient once more without torque limits,
    which tells the noise's own cost from that of the saturation the noise drives."""
    out: dict[str, Any] = {}
    for cutoff, limits in [(c, True) for c in FILTER_CANDIDATES_HZ] + [(None, False)]:
        plan = [(c, s) for c in ("ctp_decoupled", "ctp_wholebody") for s in range(seeds)]
        res = run_ensemble([scenario(man, c, "encoder", s, cutoff, limits) for c, s in plan], threads)
        total = np.array([sum(r.itae) for r in res]).reshape(2, seeds)
        ratio = total[0] / total[1]
        stat = median_ci95(ratio[np.isfinite(ratio)])
        label = ("difference" if cutoff is None else f"{cutoff:g} Hz") + ("" if limits else ", no torque limits")
        out[label] = {
            "decoupled_itae_median": float(np.nanmedian(total[0])), "wholebody_itae_median": float(np.nanmedian(total[1])),
            "wholebody_advantage_median": stat["median"], "wholebody_advantage_ci95": stat["ci95"]}
    return out


GAIN_CANDIDATES = ((100.0, 20.0), (400.0, 40.0), (1600.0, 80.0))
"""CTP gains (Kp, Kd) of :func:`gain_sensitivity`: critically damped double poles at -10, -20 and -40 1/s."""


def gain_sensitivity(man: Manoeuvre, seeds: int, cutoff: float | None, threads: int | None = None) -> dict[str, Any]:
    """Whole-body advantage on ``man`` with 3-count encoders (the chosen estimator) and an exact model for each
    of :data:`GAIN_CANDIDATES`: whether the verdict depends on the CTP's bandwidth."""
    out: dict[str, Any] = {}
    for gains in GAIN_CANDIDATES:
        plan = [(c, s) for c in ("ctp_decoupled", "ctp_wholebody") for s in range(seeds)]
        res = run_ensemble([scenario(man, c, "encoder", s, cutoff, ctp_gains=gains) for c, s in plan], threads)
        total = np.array([sum(r.itae) for r in res]).reshape(2, seeds)
        ratio = total[0] / total[1]
        stat = median_ci95(ratio[np.isfinite(ratio)])
        out[f"Kp {gains[0]:g}, Kd {gains[1]:g}"] = {
            "decoupled_itae_median": float(np.nanmedian(total[0])), "wholebody_itae_median": float(np.nanmedian(total[1])),
            "wholebody_advantage_median": stat["median"], "wholebody_advantage_ci95": stat["ci95"]}
    return out


# ----- the study ----------------------------------------------------------------------------------
@dataclass
class StudyResult:
    """Everything :func:`coupling_study` measured, JSON-ready through :meth:`as_json`."""

    manoeuvres: dict[str, Any] = field(default_factory=dict)
    estimator: dict[str, Any] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    gains: dict[str, Any] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        """The study as plain JSON types."""
        return {"settings": self.settings, "estimator": self.estimator, "gain_sensitivity": self.gains,
                "manoeuvres": self.manoeuvres}


RATIOS = (("wholebody_advantage", "ctp_decoupled", "ctp_wholebody", "total"),
          ("wholebody_arm_advantage", "ctp_decoupled", "ctp_wholebody", "arm"),
          ("saturation_aware_advantage", "ctp_decoupled", "ctp_wholebody_saturation", "total"),
          ("saturation_aware_vs_wholebody", "ctp_wholebody", "ctp_wholebody_saturation", "total"),
          ("wholebody_vs_pd", "pd", "ctp_wholebody", "total"))
"""(field, numerator controller, denominator controller, ITAE summed over all axes or the arm's)."""


def case_results(man: Manoeuvre, case: str, seeds: int, cutoff: float | None,
                 threads: int | None = None) -> dict[str, Any]:
    """Every controller on ``man`` in sensor ``case`` over its seeds: per controller the median total and arm
    ITAE and the diverged count; each ratio of :data:`RATIOS` and the ITAE saved (decoupled minus
    whole-body), per seed, as median and 95 % interval (:func:`median_ci95`)."""
    axes = AXES[MODEL]
    arm_idx = [axes.index(a) for a in ARM_AXES]
    ss = case_seeds(case, seeds)
    plan = [(c, s) for c in CONTROLLERS for s in ss]
    results = run_ensemble([scenario(man, c, case, s, cutoff) for c, s in plan], threads)
    by: dict[str, dict[str, Any]] = {}
    for c in CONTROLLERS:
        rows = [r for (ci, _), r in zip(plan, results, strict=True) if ci == c]
        itae = np.array([r.itae for r in rows], dtype=float).reshape(len(rows), len(axes))
        by[c] = {"diverged": sum(r.status != "finished" for r in rows), "total": itae.sum(axis=1),
                 "arm": itae[:, arm_idx].sum(axis=1)}
    out: dict[str, Any] = {"seeds": len(ss), "runs": len(plan), "diverged": {c: by[c]["diverged"] for c in CONTROLLERS}}
    for c in CONTROLLERS:
        for part in ("total", "arm"):
            x = by[c][part][np.isfinite(by[c][part])]  # a diverged run's ITAE is nan: counted in "diverged"
            out[f"{c}_itae_{part}_median"] = float(np.median(x)) if x.size else None
    values = {label: by[num][part] / by[den][part] for label, num, den, part in RATIOS}
    values["wholebody_itae_saving"] = by["ctp_decoupled"]["total"] - by["ctp_wholebody"]["total"]
    for label, x in values.items():
        x = x[np.isfinite(x)]
        stat = median_ci95(x) if x.size else None
        out[f"{label}_median"] = stat["median"] if stat else None
        out[f"{label}_ci95"] = stat["ci95"] if stat else None
        if label == "wholebody_advantage" and stat:
            out["interval"] = {"coverage": stat["coverage"], "method": stat["method"], "n": stat["n"]}
    return out


def coupling_study(quick: bool = False, progress: Callable[[str], None] | None = None,
                   threads: int | None = None) -> dict[str, Any]:
    """Run the designed experiment; a JSON-ready dict (report.json's ``coupling``).

    Layout: ``{"settings", "estimator", "manoeuvres": {name: {"coupling_torque_fraction": {joint: x},
    ..., "sensor_cases": {case: {"wholebody_advantage_median", "wholebody_advantage_ci95", ...}}}}}``.
    Per manoeuvre ``coupling_torque_fraction`` per joint (and the peak torque, acceleration and
    feed-forward fractions of :func:`coupling_summary`); per sensor case :func:`case_results`.
    ``estimator``: :func:`velocity_filter_evidence` and, on the first large-coupling manoeuvre,
    :func:`estimator_sensitivity`; ``gain_sensitivity``: :func:`gain_sensitivity` on that manoeuvre.
    ``quick``: :data:`QUICK_SEEDS` seeds instead of :data:`SEEDS`.
    """
    started = time.perf_counter()
    seeds = QUICK_SEEDS if quick else SEEDS
    mans = manoeuvres()
    say = progress or (lambda _m: None)
    say("coupling study: velocity estimator evidence")
    evidence = velocity_filter_evidence(mans, seeds=2 if quick else 3)
    cutoff = evidence["chosen_hz"]
    out: dict[str, Any] = {}
    for man in mans.values():
        say(f"coupling study: {man.name}")
        out[man.name] = {"description": man.description, "designed_for": man.expected, "payload_kg": man.payload_kg,
                         **coupling_summary(man),
                         "sensor_cases": {case: case_results(man, case, seeds, cutoff, threads) for case in SENSOR_CASES}}
    runs = sum(c["runs"] for m in out.values() for c in m["sensor_cases"].values())
    sensitive = next(m for m in mans.values() if m.expected == "large")
    say(f"coupling study: the estimators on {sensitive.name}")
    evidence["sensitivity_manoeuvre"] = sensitive.name
    evidence["sensitivity"] = estimator_sensitivity(sensitive, seeds, threads)
    say(f"coupling study: the CTP gains on {sensitive.name}")
    gains = {"manoeuvre": sensitive.name, "case": "encoder", "by_gains": gain_sensitivity(sensitive, seeds, cutoff, threads)}
    settings = {"controllers": list(CONTROLLERS), "ctp_gains": {"kp": CTP_POLES[0], "kd": CTP_POLES[1]},
                "pd_gains": "Kp = 400 M_ii, Kd = 40 M_ii at the start pose (the CTP's poles on each axis's inertia)",
                "rate_hz": RATE_HZ, "control": "discrete, zero-order hold", "torque_limits": torque_limits(),
                "torque_limits_source": "robot/params/mobile_manipulator.yaml via sim.build.robot_torque_limits",
                "noise_counts": NOISE_COUNTS, "velocity_filter_hz": cutoff, "model_error": MODEL_ERROR,
                "perturbed": list(PERTURBED), "seeds": seeds, "quick": quick, "runs": runs,
                "advantage": "per seed ITAE_total(decoupled) / ITAE_total(whole-body); > 1: whole-body wins",
                "wall_s": time.perf_counter() - started}
    return StudyResult(out, evidence, settings, gains).as_json()


def verdict(case: dict[str, Any]) -> str:
    """``wins``, ``loses`` or ``undecided``: whether the advantage's 95 % interval lies above 1, below 1,
    or straddles it."""
    ci = case.get("wholebody_advantage_ci95")
    if ci is None:
        return "undecided"
    if ci[0] > 1.0:
        return "wins"
    if ci[1] < 1.0:
        return "loses"
    return "undecided"


def main(argv: list[str] | None = None) -> int:
    """``python -m experiments.coupling_study --out DIR [--quick]``: coupling.json and coupling.md."""
    parser = argparse.ArgumentParser(prog="python -m experiments.coupling_study", description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="output folder (created)")
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_SEEDS} seeds instead of {SEEDS}")
    args = parser.parse_args(argv)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"--out: cannot create {out}: {exc.strerror}", file=sys.stderr)
        return 2
    from experiments.coupling_report import coupling_markdown

    study = coupling_study(quick=args.quick, progress=lambda m: print(m, file=sys.stderr))
    (out / "coupling.json").write_text(json.dumps(study, indent=1))
    (out / "coupling.md").write_text(coupling_markdown(study, "#"))
    print(out / "coupling.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The whole-body question as a designed experiment: does whole-body CTP beat decoupled CTP, when, by how much?

**Coupling torque and manoeuvres**: :mod:`experiments.coupling_manoeuvres` (the part of each arm joint's
inverse-dynamics torque due to the base's motion, as a fraction of its limit; manoeuvres chosen by it).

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
(:func:`experiments.median_interval.median_ci95`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiments.coupling_manoeuvres import CTP_POLES, MODEL, RATE_HZ, Manoeuvre, coupling_summary, manoeuvres, torque_limits
from experiments.coupling_report import coupling_markdown
from experiments.median_interval import median_ci95
from robot.model import load_model
from robot.model.axes import ARM_AXES, AXES
from robot.params import load_params
from sim.build import sensor_quantum
from sim.ensemble import run_ensemble
from sim.readings import sensor_readings
from sim.scenario import Scenario
from sim.simulation import run_scenario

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


# ----- the velocity estimator's evidence ----------------------------------------------------------
def velocity_filter_evidence(mans: dict[str, Manoeuvre], seeds: int = 3) -> dict[str, Any]:
    """Velocity-error RMS of each estimator in :data:`FILTER_CANDIDATES_HZ` on the manoeuvres' true
    trajectories (whole-body CTP, ideal sensors), read through 3-count encoders at 1 kHz by the loop's
    own sensor code (:func:`sim.readings.sensor_readings`), ``seeds`` noise draws each. ``rms``: per
    estimator, manoeuvre and axis (m/s, rad/s). The choice: the candidate with the lowest RMS over every
    axis, manoeuvre and seed, each axis's error in encoder counts per control period (one count's
    difference quotient), so metres and radians weigh alike and noise and lag are measured in one unit."""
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
    study = coupling_study(quick=args.quick, progress=lambda m: print(m, file=sys.stderr))
    (out / "coupling.json").write_text(json.dumps(study, indent=1))
    (out / "coupling.md").write_text(coupling_markdown(study, "#"))
    print(out / "coupling.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Gains beyond the thesis's grid: CMA-ES over all axes at once, and LQR per axis.

* CMA-ES (package ``cma``) searches log10 of all ten gains (Kp, Kd of five
  axes) on the sum of the per-axis ITAEs of the locked-axis runs of
  :mod:`experiments.tuning`. With the other axes held still those runs are
  independent, so this sum is separable and the joint search can only match a
  per-axis search (it is a check of the grid, not a new problem).
  :func:`cma_coupled` therefore also searches the gains on the full coupled
  robot (``mobile_manipulator``, PD, all five axes stepping together,
  discrete control at 1 kHz), where the base and the arm disturb each other.
* LQR: the locked axis I th'' + b th' + G(th) = tau linearised at the target
  th* (stiffness G'(th*)), state x = th - th*, cost integral of
  x^2 + rho th'^2 + r tau^2; u = -K x gives Kp = K[0], Kd = K[1]. For CTP the
  plant seen by the outer loop is th'' = v (double integrator). LQR minimises
  a quadratic cost, not ITAE, so (rho, r) is swept over a log grid and the
  pair with the lowest ITAE (same scenario, same gain box) is kept.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import solve_continuous_are

from experiments.executors import evaluate_chunk
from experiments.tuning import TUNING_AXES, TuningSpec, tune_axis
from robot.model.axes import AXES
from sim.batch import AxisTuningProblem, axis_plant
from sim.build import model_and_tree

PENALTY = 1.0e6
"""Cost of a diverged run (ITAE units)."""
COUPLED_AXES = AXES["mobile_manipulator"]


# ----- CMA-ES on the locked-axis runs ---------------------------------------
def _itae(problem: AxisTuningProblem, kp: np.ndarray, kd: np.ndarray) -> np.ndarray:
    rows = evaluate_chunk(problem, kp, kd)
    itae = rows[:, 0]
    return np.where(np.isfinite(itae) & (rows[:, 4] == 0.0), itae, PENALTY)


@dataclass
class CmaResult:
    """Best gains per axis {axis: (kp, kd)}, their ITAE per axis, total, evaluations, seconds."""

    gains: dict[str, tuple[float, float]]
    itae: dict[str, float]
    total: float
    evaluations: int
    wall_s: float


def _log_bounds(lo: float, hi: float) -> tuple[float, float]:
    return math.log10(max(lo, 1e-3)), math.log10(hi)


def cma_decoupled(specs: Sequence[TuningSpec], sigma0: float = 0.6, popsize: int = 16, max_evals: int = 3000,
                  seed: int = 1, on_generation: Callable[[int, float], None] | None = None) -> CmaResult:
    """CMA-ES on log10 of every axis's (Kp, Kd) jointly, cost = sum of locked-axis ITAEs.

    Each spec fixes one axis's scenario and its gain box ([kp_min, kp_max] x
    [kd_min, kd_max], lower ends raised to 1e-3 for the log scale). A whole
    population is simulated in one batch per axis.
    """
    import cma

    problems = [s.problem() for s in specs]
    lows, highs = [], []
    for s in specs:
        for lo, hi in (_log_bounds(s.kp_min, s.kp_max), _log_bounds(s.kd_min, s.kd_max)):
            lows.append(lo)
            highs.append(hi)
    lo_a, hi_a = np.array(lows), np.array(highs)
    x0 = 0.5 * (lo_a + hi_a)
    es = cma.CMAEvolutionStrategy(x0, sigma0, {"bounds": [lows, highs], "popsize": popsize, "seed": seed,
                                               "maxfevals": max_evals, "verbose": -9, "tolfun": 1e-12})
    t0 = time.perf_counter()
    gen = 0
    while not es.stop():
        X = np.array(es.ask())
        G = 10.0 ** X
        cost = np.zeros(len(X))
        for a, p in enumerate(problems):
            cost += _itae(p, G[:, 2 * a], G[:, 2 * a + 1])
        es.tell(list(X), cost.tolist())
        gen += 1
        if on_generation is not None:
            on_generation(gen, float(es.result.fbest))
    xbest = 10.0 ** np.asarray(es.result.xbest)
    gains, itae = {}, {}
    for a, (s, p) in enumerate(zip(specs, problems, strict=True)):
        kp, kd = float(xbest[2 * a]), float(xbest[2 * a + 1])
        gains[s.axis] = (kp, kd)
        itae[s.axis] = float(_itae(p, np.array([kp]), np.array([kd]))[0])
    return CmaResult(gains, itae, sum(itae.values()), int(es.result.evaluations), time.perf_counter() - t0)


# ----- the full coupled robot ------------------------------------------------
def coupled_scenario(gains: dict[str, tuple[float, float]], duration: float = 10.0, rate_hz: float = 1000.0,
                     noise_counts: int = 0, seed: int = 0) -> Any:
    """Full robot, PD, steps 0 -> 1 (rad or m) at t = 1 s on all five axes at once, discrete control."""
    from sim.scenario import Scenario

    return Scenario.model_validate({
        "name": "coupled_pd_tuning", "model": "mobile_manipulator",
        "controller": {"kind": "pd", "gains": {a: {"kp": g[0], "kd": g[1]} for a, g in gains.items()}},
        "reference": {a: {"kind": "step", "start": 0.0, "target": 1.0, "t0": 1.0} for a in COUPLED_AXES},
        "sensor": {"kind": "encoder" if noise_counts else "ideal", "noise_counts": noise_counts, "seed": seed},
        "timing": {"duration": duration, "control": "discrete", "rate_hz": rate_hz},
    })


def coupled_itae(gains: dict[str, tuple[float, float]], duration: float = 10.0, rate_hz: float = 1000.0) -> dict[str, float]:
    """ITAE per axis of :func:`coupled_scenario` (``inf`` on every axis if the run diverged)."""
    from sim.simulation import run_scenario

    trace = run_scenario(coupled_scenario(gains, duration, rate_hz))
    if trace.status != "finished":
        return dict.fromkeys(COUPLED_AXES, math.inf)
    m = trace.metrics()["axes"]
    return {a: float(m[a]["itae"]) for a in COUPLED_AXES}


KD_FRACTION = 0.15
"""Coupled box: Kd * dt / M_ii at most this (unit steps on all axes diverge from about 0.3)."""


def coupled_box(rate_hz: float = 1000.0, kp_max: float = 5000.0) -> dict[str, tuple[float, float, float, float]]:
    """Gain box per axis for the discrete loop: Kp in [1, kp_max], Kd in [0.01, KD_FRACTION * M_ii * rate_hz].

    M_ii = the robot's mass-matrix diagonal at rest (kg*m^2 or kg). The linear
    zero-order-hold limit is Kd * dt / M ~ 2, but the coupled mass matrix and
    1 rad / 1 m steps on all five axes at once make the loop diverge from
    about 0.3 (measured), so the box stops at KD_FRACTION.
    """
    model, _ = model_and_tree("mobile_manipulator")
    m = np.diag(model.mass_matrix(np.zeros(model.nq)))
    return {a: (1.0, kp_max, 0.01, float(KD_FRACTION * m[i] * rate_hz)) for i, a in enumerate(COUPLED_AXES)}


def safe_coupled_gains(rate_hz: float = 1000.0) -> dict[str, tuple[float, float]]:
    """A start that holds on the coupled robot: Kp = 1000, Kd = 0.1 M_ii / dt."""
    box = coupled_box(rate_hz)
    return {a: (1000.0, b[3] * 0.1 / KD_FRACTION) for a, b in box.items()}


def cma_coupled(x0: dict[str, tuple[float, float]] | None = None, duration: float = 10.0, rate_hz: float = 1000.0,
                max_evals: int = 300, popsize: int = 10, sigma0: float = 0.4, seed: int = 1,
                on_generation: Callable[[int, float], None] | None = None) -> CmaResult:
    """CMA-ES on log10 of all ten gains, cost = sum of ITAEs of the coupled run (one run per candidate)."""
    import cma

    box = coupled_box(rate_hz)
    lows = [v for a in COUPLED_AXES for v in (math.log10(box[a][0]), math.log10(box[a][2]))]
    highs = [v for a in COUPLED_AXES for v in (math.log10(box[a][1]), math.log10(box[a][3]))]
    if x0 is None:
        start = 0.5 * (np.array(lows) + np.array(highs))
    else:
        start = np.clip([math.log10(max(v, 1e-3)) for a in COUPLED_AXES for v in x0[a]], lows, highs)

    def unpack(x: np.ndarray) -> dict[str, tuple[float, float]]:
        g = 10.0 ** np.asarray(x)
        return {a: (float(g[2 * i]), float(g[2 * i + 1])) for i, a in enumerate(COUPLED_AXES)}

    def cost(x: np.ndarray) -> float:
        total = sum(coupled_itae(unpack(x), duration, rate_hz).values())
        return total if math.isfinite(total) else PENALTY

    es = cma.CMAEvolutionStrategy(list(start), sigma0, {"bounds": [lows, highs], "popsize": popsize, "seed": seed,
                                                        "maxfevals": max_evals, "verbose": -9})
    t0 = time.perf_counter()
    gen = 0
    while not es.stop():
        X = es.ask()
        es.tell(X, [cost(np.asarray(x)) for x in X])
        gen += 1
        if on_generation is not None:
            on_generation(gen, float(es.result.fbest))
    best = unpack(es.result.xbest)
    itae = coupled_itae(best, duration, rate_hz)
    return CmaResult(best, itae, sum(itae.values()), int(es.result.evaluations), time.perf_counter() - t0)


# ----- LQR -------------------------------------------------------------------
def axis_linearisation(axis: str, controller: str = "pd", target: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the locked axis about th* = target, x = [th - th*, th'], u = tau (PD) or th'' (CTP)."""
    if controller == "ctp":
        return np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    model_name = "arm" if axis in AXES["arm"] else "base"
    model, _ = model_and_tree(model_name)
    pl = axis_plant(model, axis, np.zeros(model.nq))
    stiffness = -pl.alpha * math.sin(target) + pl.beta * math.cos(target)  # G'(th*), N*m/rad
    return (np.array([[0.0, 1.0], [-stiffness / pl.inertia, -pl.friction / pl.inertia]]),
            np.array([[0.0], [1.0 / pl.inertia]]))


def lqr_gains(A: np.ndarray, B: np.ndarray, q_pos: float, q_vel: float, r: float) -> tuple[float, float]:
    """(Kp, Kd) = R^-1 B^T P, P solving the continuous ARE with Q = diag(q_pos, q_vel), R = r."""
    P = solve_continuous_are(A, B, np.diag([q_pos, q_vel]), np.array([[r]]))
    K = (B.T @ P) / r
    return float(K[0, 0]), float(K[0, 1])


@dataclass
class LqrResult:
    """Best LQR gains of one axis by ITAE, the (rho, r) that gave them, and how many pairs were tried."""

    axis: str
    kp: float
    kd: float
    itae: float
    rho: float
    r: float
    candidates: int


def lqr_tune(spec: TuningSpec, r_values: np.ndarray | None = None, rho_values: Sequence[float] = (0.0, 1e-4, 1e-2, 1.0),
             ) -> LqrResult:
    """Sweep Q = diag(1, rho), R = r, keep gains inside the spec's box, return the lowest-ITAE pair."""
    r_values = np.logspace(-14, 2, 193) if r_values is None else np.asarray(r_values)
    A, B = axis_linearisation(spec.axis, spec.controller, (spec.reference.target if spec.reference else 1.0))
    cands = []
    for rho in rho_values:
        for r in r_values:
            try:
                kp, kd = lqr_gains(A, B, 1.0, float(rho), float(r))
            except (ValueError, np.linalg.LinAlgError):
                continue  # ARE too ill-conditioned at this (rho, r)
            if spec.kp_min <= kp <= spec.kp_max and spec.kd_min <= kd <= spec.kd_max:
                cands.append((kp, kd, float(rho), float(r)))
    if not cands:
        return LqrResult(spec.axis, math.nan, math.nan, math.inf, math.nan, math.nan, 0)
    arr = np.array(cands)
    itae = _itae(spec.problem(), arr[:, 0], arr[:, 1])
    j = int(np.argmin(itae))
    return LqrResult(spec.axis, float(arr[j, 0]), float(arr[j, 1]), float(itae[j]), float(arr[j, 2]), float(arr[j, 3]), len(cands))


# ----- comparison -------------------------------------------------------------
def compare_methods(axes: Sequence[str] = TUNING_AXES, controller: str = "pd", points: int = 30, rounds: int = 3,
                    kp_max: float = 10_000.0, kd_max: float = 10_000.0, duration: float = 20.0, noise_counts: int = 0,
                    cma_evals: int = 3000, coupled: bool = True, coupled_evals: int = 200, coupled_duration: float = 10.0,
                    on_step: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Rows comparing grid, joint CMA-ES and LQR on the same locked-axis ITAE scenario and box.

    One row per (scope, axis) with kp, kd, itae per method and the change of
    each method's ITAE against the grid's (percent, negative = better); a
    ``total`` row sums the axes. With ``coupled`` (PD, all five axes), rows of scope "coupled"
    evaluate on the full robot at 1 kHz (discrete): the grid's per-axis gains
    and CMA-ES run on the coupled robot from them (gains clipped to the
    discrete box of :func:`coupled_box`).
    """
    def note(msg: str) -> None:
        if on_step is not None:
            on_step(msg)

    specs = [TuningSpec(axis=a, controller=controller, kp_max=kp_max, kd_max=kd_max, kp_points=points, kd_points=points,
                        rounds=rounds, duration=duration, noise_counts=noise_counts) for a in axes]
    grid, lqr = {}, {}
    for s in specs:
        note(f"grid {s.axis}")
        g = tune_axis(s)
        grid[s.axis] = (g.best_kp, g.best_kd, g.best_itae)
        note(f"lqr {s.axis}")
        r = lqr_tune(s)
        lqr[s.axis] = (r.kp, r.kd, r.itae)
    note("cma (all axes jointly)")
    cm = cma_decoupled(specs, max_evals=cma_evals)
    rows: list[dict[str, Any]] = []

    def pct(x: float, ref: float) -> float:
        return 100.0 * (x - ref) / ref if ref > 0 and math.isfinite(x) else math.nan

    for a in axes:
        c = (*cm.gains[a], cm.itae[a])
        rows.append({"scope": "locked axis", "axis": a, "grid": grid[a], "cma": c, "lqr": lqr[a],
                     "cma_vs_grid_pct": pct(c[2], grid[a][2]), "lqr_vs_grid_pct": pct(lqr[a][2], grid[a][2])})
    tot = {m: sum(r[m][2] for r in rows) for m in ("grid", "cma", "lqr")}
    rows.append({"scope": "locked axis", "axis": "total", "grid": (math.nan, math.nan, tot["grid"]),
                 "cma": (math.nan, math.nan, tot["cma"]), "lqr": (math.nan, math.nan, tot["lqr"]),
                 "cma_vs_grid_pct": pct(tot["cma"], tot["grid"]), "lqr_vs_grid_pct": pct(tot["lqr"], tot["grid"]),
                 "cma_evaluations": cm.evaluations})
    if coupled and controller == "pd" and set(COUPLED_AXES) <= set(axes):
        box = coupled_box()
        clip = {a: (min(max(grid[a][0], box[a][0]), box[a][1]), min(max(grid[a][1], box[a][2]), box[a][3])) for a in COUPLED_AXES}
        lclip = {a: (min(max(lqr[a][0], box[a][0]), box[a][1]), min(max(lqr[a][1], box[a][2]), box[a][3])) for a in COUPLED_AXES}
        note("coupled: per-axis gains on the full robot")
        g_it, l_it = coupled_itae(clip, coupled_duration), coupled_itae(lclip, coupled_duration)
        note("coupled: cma on the full robot")
        start = clip if math.isfinite(sum(g_it.values())) else safe_coupled_gains()
        cc = cma_coupled(x0=start, duration=coupled_duration, max_evals=coupled_evals)
        for a in COUPLED_AXES:
            rows.append({"scope": "coupled", "axis": a, "grid": (*clip[a], g_it[a]), "cma": (*cc.gains[a], cc.itae[a]),
                         "lqr": (*lclip[a], l_it[a]), "cma_vs_grid_pct": pct(cc.itae[a], g_it[a]),
                         "lqr_vs_grid_pct": pct(l_it[a], g_it[a])})
        tg, tc, tl = sum(g_it.values()), cc.total, sum(l_it.values())
        rows.append({"scope": "coupled", "axis": "total", "grid": (math.nan, math.nan, tg), "cma": (math.nan, math.nan, tc),
                     "lqr": (math.nan, math.nan, tl), "cma_vs_grid_pct": pct(tc, tg), "lqr_vs_grid_pct": pct(tl, tg),
                     "cma_evaluations": cc.evaluations})
    return rows


def format_comparison(rows: list[dict[str, Any]]) -> str:
    """The comparison rows as a fixed-width text table."""
    head = f"{'scope':<12}{'axis':<14}" + "".join(f"{m + ' Kp':>11}{m + ' Kd':>10}{m + ' ITAE':>12}" for m in ("grid", "cma", "lqr"))
    lines = [head + f"{'cma vs grid':>13}{'lqr vs grid':>13}"]
    for r in rows:
        cells = ""
        for m in ("grid", "cma", "lqr"):
            kp, kd, it = r[m]
            cells += ("" if math.isnan(kp) else f"{kp:>11.5g}") or f"{'':>11}"
            cells += ("" if math.isnan(kd) else f"{kd:>10.4g}") or f"{'':>10}"
            cells += f"{it:>12.4e}"
        lines.append(f"{r['scope']:<12}{r['axis']:<14}{cells}{r['cma_vs_grid_pct']:>12.1f}%{r['lqr_vs_grid_pct']:>12.1f}%")
    return "\n".join(lines)

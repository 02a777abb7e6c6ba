"""Grid tuning of one axis's (Kp, Kd) by ITAE, as in chapter 3 of the thesis.

One axis at a time with the other axes held still (arm stretched out
horizontally, base at the origin), continuous control (controller inside the
ODE, fixed-step Radau IIA at 1/rate), ITAE = integral of t |e| dt (rad*s or
m*s). A first grid over [kp_min, kp_max] x [kd_min, kd_max] is followed by
``rounds - 1`` finer grids, each centred on the best point found so far and
``zoom`` cells of the previous grid wide on either side, clipped to the
first range (so at 0 below). A best point on the edge of the first range
(``at_edge``) means the optimum lies beyond it: widen the range, as the
thesis did for CTP. The best gains are the lowest ITAE over every point evaluated, so each round is at
least as good as the one before.

PD is tuned on a step 0 -> 1 at t = 1 s; CTP on the steep exponential
1 - exp(-(t - 1)/0.1) (a step has an infinite second derivative). Sweeps run
in chunks through an executor (:mod:`experiments.executors`) and every chunk
is stored as it finishes (:mod:`experiments.sweep_store`), so a stopped sweep
resumes without recomputing a point.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator

from experiments.executors import InlineExecutor, SweepExecutor, evaluate_chunk
from experiments.sweep_store import SweepStore
from robot.model.axes import AXES
from sim.batch import AxisTuningProblem, evaluate_gains
from sim.scenario import MAX_LAW_TEXT, MAX_SAMPLES, ReferenceSpec

AXIS_MODEL: dict[str, str] = {
    "waist": "arm", "shoulder": "arm", "elbow": "arm",
    "base_angular": "base", "base_linear": "base",
}
"""Model each axis is tuned on (the thesis tuned arm and base separately)."""

TUNING_AXES = tuple(AXIS_MODEL)
CONTROLLER_LABEL = {"pd": "PD", "ctp": "CTP", "custom": "custom law"}
"""How a tuning's controller is named on its plots."""
GAIN_LIMIT = 1.0e6
"""Largest gain a grid may reach (above the thesis's largest, 514,000)."""
MAX_GRID_POINTS = 250_000
"""Largest kp_points x kd_points of one grid."""
NOISE_COUNTS = 3
"""Encoder error of the thesis's noisy runs (3.4), counts per revolution."""
DEFAULT_CHUNK = 256
"""Candidates per executor task (and per stored transaction)."""

Gain = Annotated[float, Field(ge=0.0, le=GAIN_LIMIT, allow_inf_nan=False)]


def default_reference(controller: str) -> ReferenceSpec:
    """Step 0 -> 1 at 1 s for PD; exponential tau = 0.1 s from 1 s for CTP and a custom law (which may read
    ``qdd_ref``, infinite on a step)."""
    if controller in ("ctp", "custom"):
        return ReferenceSpec(kind="exponential", start=0.0, target=1.0, t0=1.0, tau=0.1)
    return ReferenceSpec(kind="step", start=0.0, target=1.0, t0=1.0)


def law_problem(axis: str, controller: str, law: str | None) -> str | None:
    """Why ``law`` cannot be tuned on ``axis`` (None: it can): a law is given exactly with ``controller``
    ``custom``, passes the language's checks for the axis's model and reads a gain to tune."""
    if (controller == "custom") != (law is not None):
        return "give a law exactly when the controller is 'custom'"
    if law is None:
        return None
    from sim.custom_law import LawError, check_law

    try:
        checked = check_law(law, len(AXES[AXIS_MODEL[axis]]))
    except LawError as exc:
        return str(exc)
    if not {"kp", "kd"} & set(checked.reads):
        return "it reads neither kp nor kd, so there is no gain to tune"
    return None


class TuningSpec(BaseModel):
    """One axis's grid tuning: ranges, grid sizes, narrowing, and the run (s, Hz, counts)."""

    model_config = ConfigDict(extra="forbid")

    axis: Literal["waist", "shoulder", "elbow", "base_angular", "base_linear"]
    controller: Literal["pd", "ctp", "custom"] = "pd"
    """``custom``: the law in ``law``, its ``kp``, ``kd`` of the axis tuned (discrete control only)."""
    law: Annotated[str, Field(max_length=MAX_LAW_TEXT)] | None = Field(default=None, exclude_if=lambda v: v is None)
    """``custom``: the law's text (docs/custom_law.md); it must read ``kp`` or ``kd``. Left out of the dump when
    None, so a built-in's spec (the key of stored sweeps and of the fair gains) is what it was."""
    kp_min: Gain = 0.0
    kp_max: Gain = 10_000.0
    kd_min: Gain = 0.0
    kd_max: Gain = 10_000.0
    kp_points: Annotated[int, Field(ge=2, le=MAX_GRID_POINTS // 2)] = 50
    kd_points: Annotated[int, Field(ge=2, le=MAX_GRID_POINTS // 2)] = 50
    rounds: Annotated[int, Field(ge=1, le=20)] = 3
    zoom: Annotated[float, Field(gt=0.0, le=1000.0, allow_inf_nan=False)] = 2.0
    """Half-width of the next round's window, in cells of the current grid."""
    duration: Annotated[float, Field(gt=0.0, le=600.0, allow_inf_nan=False)] = 20.0
    rate_hz: Annotated[float, Field(gt=0.0, le=100_000.0, allow_inf_nan=False)] = 1000.0
    noise_counts: Annotated[int, Field(ge=0, le=1000)] = 0
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = 0
    model_scale: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)] = 1.0
    """CTP's model = the plant's masses, inertias and friction times this (1 = perfect)."""
    reference: ReferenceSpec | None = None
    """None: the controller's default (see :func:`default_reference`)."""
    control: Literal["continuous", "discrete"] = "continuous"
    """``continuous``: controller inside the ODE (the thesis's simulations); ``discrete``: zero-order hold at rate_hz."""
    robot_torque_limits: bool = False
    """Saturate at the robot's actuator limits (params file); discrete only."""
    reading: Literal["ideal", "difference_quotient", "position_only", "sampled", "robot"] = "difference_quotient"
    """Sensor reading (:class:`sim.scenario.SensorSpec`); other than ``difference_quotient`` discrete only."""
    command_bound: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = None
    """With ``robot_torque_limits``: candidates whose commanded torque exceeds this many times the axis's
    limit at t >= ``settled_after`` are rejected (None: no bound; see :mod:`experiments.fair_protocol`)."""
    settled_after: Annotated[float, Field(ge=0.0, le=600.0, allow_inf_nan=False)] = 0.0
    """s: where the bound's window starts (the end of the first transient)."""
    spacing: Literal["linear", "log"] = "linear"
    """Grid spacing: ``linear`` (the thesis's), or ``log`` (geometric, for boxes spanning decades; the
    windows then narrow by factors, and kp_min, kd_min must be positive)."""

    @field_validator("kp_max", "kd_max")
    @classmethod
    def _range_not_empty(cls, v: float, info: ValidationInfo) -> float:
        lo_name = "kp_min" if info.field_name == "kp_max" else "kd_min"
        lo = info.data.get(lo_name)
        if lo is not None and v <= lo:
            raise ValueError(f"empty range: {info.field_name} = {v:g} must be greater than {lo_name} = {lo:g}")
        return v

    @field_validator("kd_points")
    @classmethod
    def _grid_size(cls, v: int, info: ValidationInfo) -> int:
        n = info.data.get("kp_points")
        if n is not None and n * v > MAX_GRID_POINTS:
            raise ValueError(f"kp_points x kd_points = {n} x {v} = {n * v} points, above the limit of {MAX_GRID_POINTS}")
        return v

    @model_validator(mode="after")
    def _samples(self) -> TuningSpec:
        self._law_tunable()
        if self.spacing == "log" and (self.kp_min <= 0.0 or self.kd_min <= 0.0):
            raise ValueError("spacing: a log grid needs kp_min > 0 and kd_min > 0")
        if self.control == "continuous" and self.robot_torque_limits:
            raise ValueError("robot_torque_limits: actuator saturation is tuned with control 'discrete' only")
        if self.control == "continuous" and self.reading != "difference_quotient":
            raise ValueError(f"reading: '{self.reading}' is tuned with control 'discrete' only")
        n = round(self.duration * self.rate_hz)
        if n < 1 or n + 1 > MAX_SAMPLES:
            raise ValueError(f"duration x rate_hz = {n} steps; give between 1 and {MAX_SAMPLES - 1}")
        return self

    def _law_tunable(self) -> None:
        problem = law_problem(self.axis, self.controller, self.law)
        if problem is not None:
            raise ValueError(f"law: {problem}")
        if self.law is not None and self.control != "discrete":
            raise ValueError("control: a custom law runs in the discrete loop; set control 'discrete'")

    @property
    def model(self) -> str:
        """Robot model the axis is tuned on."""
        return AXIS_MODEL[self.axis]

    def problem(self) -> AxisTuningProblem:
        """The batch simulator's problem for this spec."""
        return AxisTuningProblem(self.model, self.axis, self.controller, self.reference or default_reference(self.controller),
                                 duration=self.duration, rate_hz=self.rate_hz, noise_counts=self.noise_counts,
                                 seed=self.seed, model_scale=self.model_scale, control=self.control,
                                 robot_torque_limits=self.robot_torque_limits, reading=self.reading,
                                 command_bound=math.inf if self.command_bound is None else self.command_bound,
                                 settled_after=self.settled_after, law=self.law)


def describe_spec_error(exc: ValidationError) -> str:
    """One line naming the field(s) at fault."""
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "spec"
        parts.append(f"{loc}: {err['msg'].removeprefix('Value error, ')}")
    return "; ".join(parts)


@dataclass
class RoundResult:
    """One grid: axes (kp (n,), kd (m,)), integrals as (m, n) matrices (row = kd), best of the round."""

    index: int
    kp: np.ndarray
    kd: np.ndarray
    itae: np.ndarray
    iae: np.ndarray
    ise: np.ndarray
    diverged: np.ndarray
    best_kp: float
    best_kd: float
    best_itae: float
    computed: int
    reused: int


@dataclass
class TuningResult:
    """All rounds and the best point over them (ITAE in rad*s or m*s)."""

    spec: TuningSpec
    rounds: list[RoundResult] = field(default_factory=list)
    best_kp: float = math.nan
    best_kd: float = math.nan
    best_itae: float = math.inf
    best_iae: float = math.inf
    best_ise: float = math.inf
    sweep_id: int | None = None
    wall_s: float = 0.0
    cpu_s: float = 0.0
    """CPU seconds of the simulations of this call (summed over workers and threads)."""

    @property
    def at_edge(self) -> list[str]:
        """Which gains ended on the upper edge of the first range (``kp_max``/``kd_max``)."""
        s = self.spec
        return [name for name, v, hi in (("kp_max", self.best_kp, s.kp_max), ("kd_max", self.best_kd, s.kd_max)) if v >= hi]

    @property
    def computed(self) -> int:
        """Candidates simulated in this call (not read back from the store)."""
        return sum(r.computed for r in self.rounds)

    @property
    def reused(self) -> int:
        """Candidates read back from the store."""
        return sum(r.reused for r in self.rounds)

    def summary(self) -> dict[str, Any]:
        """JSON-ready best gains, ITAE and per-round bests."""
        return {
            "axis": self.spec.axis, "model": self.spec.model, "controller": self.spec.controller,
            "noise_counts": self.spec.noise_counts, "kp": self.best_kp, "kd": self.best_kd,
            "itae": self.best_itae, "iae": self.best_iae, "ise": self.best_ise, "at_edge": self.at_edge,
            "rounds": [{"round": r.index, "kp_range": [float(r.kp[0]), float(r.kp[-1])],
                        "kd_range": [float(r.kd[0]), float(r.kd[-1])], "best_kp": r.best_kp, "best_kd": r.best_kd,
                        "best_itae": r.best_itae} for r in self.rounds],
            "spec": self.spec.model_dump(mode="json"), "wall_s": self.wall_s, "cpu_s": self.cpu_s,
        }


class SweepStoppedError(RuntimeError):
    """Raised when a sweep is stopped on purpose (``max_chunks``); finished chunks are stored."""


def grid_axes(lo_kp: float, hi_kp: float, n_kp: int, lo_kd: float, hi_kd: float, n_kd: int,
              log: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Evenly (or, ``log``, geometrically) spaced kp and kd values (inclusive ends)."""
    space = np.geomspace if log else np.linspace
    return space(lo_kp, hi_kp, n_kp), space(lo_kd, hi_kd, n_kd)


def narrowed(best: float, lo: float, hi: float, n: int, zoom: float, bounds: tuple[float, float],
             log: bool = False) -> tuple[float, float]:
    """Next window around ``best``: ``zoom`` cells of the current grid each side (cells are ratios for
    ``log``), clipped to ``bounds`` (>= 0)."""
    if log:
        factor = (hi / lo) ** (zoom / (n - 1))
        return max(bounds[0], best / factor), min(bounds[1], best * factor)
    half = zoom * (hi - lo) / (n - 1)
    return max(bounds[0], best - half), min(bounds[1], best + half)


def run_grid(problem: AxisTuningProblem, kp: np.ndarray, kd: np.ndarray, executor: SweepExecutor,
             store: SweepStore | None = None, sweep_id: int | None = None, round_index: int = 0,
             chunk_size: int = DEFAULT_CHUNK, on_points: Callable[[int], None] | None = None,
             max_chunks: int | None = None) -> tuple[np.ndarray, int, int, float]:
    """Evaluate candidates (flat kp, kd) through ``executor``, storing chunks as they finish.

    Returns (rows (n, 5) = itae, iae, ise, final_error, diverged; computed; reused;
    CPU seconds of the evaluations, wherever they ran).
    Points already in the store are read back, not recomputed. ``max_chunks``
    stops (``SweepStoppedError``) after that many chunks were stored.
    """
    n = kp.shape[0]
    if store is not None and sweep_id is not None:
        found, rows = store.lookup(sweep_id, kp, kd)
    else:
        found, rows = np.zeros(n, dtype=bool), np.full((n, 5), np.nan)
    todo = np.flatnonzero(~found)
    if on_points is not None and found.any():
        on_points(int(found.sum()))
    chunks_idx = [todo[i : i + chunk_size] for i in range(0, todo.size, chunk_size)]
    chunks = [(kp[ix], kd[ix]) for ix in chunks_idx]
    cpu = 0.0
    for done, (ci, out, chunk_cpu) in enumerate(executor.run(problem, chunks), start=1):
        ix = chunks_idx[ci]
        cpu += chunk_cpu
        rows[ix] = out[:, :5]
        if store is not None and sweep_id is not None:
            store.add_points(sweep_id, kp[ix], kd[ix], out[:, :5], round_index)
        if on_points is not None:
            on_points(ix.size)
        if max_chunks is not None and done >= max_chunks and done < len(chunks):
            raise SweepStoppedError(f"stopped after {done} of {len(chunks)} chunks")
    return rows, int(todo.size), int(found.sum()), cpu


def tune_axis(spec: TuningSpec, executor: SweepExecutor | None = None, store: SweepStore | None = None,
              chunk_size: int = DEFAULT_CHUNK, on_round: Callable[[int, int], None] | None = None,
              on_points: Callable[[int], None] | None = None, max_chunks: int | None = None) -> TuningResult:
    """Grid search with narrowing for one axis (see module doc); resumes a stored sweep of the same spec.

    ``on_round(round, points)`` is called as each grid starts, ``on_points(n)``
    as candidates finish; ``max_chunks`` stops after that many computed chunks
    in total (to interrupt a sweep on purpose).
    """
    executor = executor or InlineExecutor()
    problem = spec.problem()
    sweep_id = store.open_sweep(spec.model_dump(mode="json")) if store is not None else None
    result = TuningResult(spec=spec, sweep_id=sweep_id)
    lo_kp, hi_kp, lo_kd, hi_kd = spec.kp_min, spec.kp_max, spec.kd_min, spec.kd_max
    t0 = time.perf_counter()
    budget = max_chunks
    for r in range(spec.rounds):
        log = spec.spacing == "log"
        kp_ax, kd_ax = grid_axes(lo_kp, hi_kp, spec.kp_points, lo_kd, hi_kd, spec.kd_points, log)
        KP, KD = np.meshgrid(kp_ax, kd_ax)
        if on_round is not None:
            on_round(r, KP.size)
        rows, computed, reused, cpu = run_grid(problem, KP.ravel(), KD.ravel(), executor, store, sweep_id, r, chunk_size,
                                          on_points, budget)
        result.cpu_s += cpu
        if budget is not None:
            budget -= math.ceil(computed / chunk_size)
            if budget <= 0 and r < spec.rounds - 1:
                raise SweepStoppedError(f"stopped after round {r}")
        itae = rows[:, 0].reshape(KP.shape)
        j = int(np.argmin(np.where(np.isfinite(rows[:, 0]) & (rows[:, 4] == 0.0), rows[:, 0], np.inf)))
        rr = RoundResult(r, kp_ax, kd_ax, itae, rows[:, 1].reshape(KP.shape), rows[:, 2].reshape(KP.shape),
                         rows[:, 4].reshape(KP.shape) != 0.0, float(KP.flat[j]), float(KD.flat[j]), float(rows[j, 0]),
                         computed, reused)
        result.rounds.append(rr)
        if rows[j, 4] == 0.0 and rows[j, 0] < result.best_itae:
            result.best_kp, result.best_kd = rr.best_kp, rr.best_kd
            result.best_itae, result.best_iae, result.best_ise = float(rows[j, 0]), float(rows[j, 1]), float(rows[j, 2])
        if not math.isfinite(result.best_itae):
            break  # every candidate diverged: nothing to narrow around
        lo_kp, hi_kp = narrowed(result.best_kp, kp_ax[0], kp_ax[-1], spec.kp_points, spec.zoom, (spec.kp_min, spec.kp_max), log)
        lo_kd, hi_kd = narrowed(result.best_kd, kd_ax[0], kd_ax[-1], spec.kd_points, spec.zoom, (spec.kd_min, spec.kd_max), log)
    result.wall_s = time.perf_counter() - t0
    if store is not None and sweep_id is not None:
        store.finish_sweep(sweep_id, {k: v for k, v in result.summary().items() if k != "spec"})
    return result


def write_outputs(result: TuningResult, out: str | Path, store: SweepStore | None = None) -> list[Path]:
    """Best gains (JSON), every point (CSV) and one heat-map per round (PNG) into ``out``."""
    from experiments.heatmaps import itae_heatmap

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = result.spec
    stem = f"{s.axis}_{s.controller}" + (f"_noise{s.noise_counts}" if s.noise_counts else "")
    written = [out / f"best_{stem}.json"]
    written[0].write_text(json.dumps(result.summary(), indent=2))
    csv_path = out / f"points_{stem}.csv"
    with csv_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["round", "kp", "kd", "itae", "iae", "ise", "diverged"])
        if store is not None and result.sweep_id is not None:
            pts = store.points(result.sweep_id)
            for i in range(pts["kp"].size):
                w.writerow([int(pts["round"][i]), *(repr(float(pts[k][i])) for k in ("kp", "kd", "itae", "iae", "ise")),
                            int(pts["diverged"][i])])
        else:
            for rr in result.rounds:
                KP, KD = np.meshgrid(rr.kp, rr.kd)
                for p, d, a, b, c, x in zip(KP.ravel(), KD.ravel(), rr.itae.ravel(), rr.iae.ravel(), rr.ise.ravel(),
                                            rr.diverged.ravel(), strict=True):
                    w.writerow([rr.index, *(repr(float(v)) for v in (p, d, a, b, c)), int(x)])
    written.append(csv_path)
    for rr in result.rounds:
        path = out / f"heatmap_{stem}_round{rr.index + 1}.png"
        label = CONTROLLER_LABEL[s.controller]
        noise = f", noise {s.noise_counts} counts" if s.noise_counts else ""
        itae_heatmap(rr.kp, rr.kd, rr.itae, path, best=(result.best_kp, result.best_kd, result.best_itae),
                     title=f"ITAE, {label}, {s.axis}{noise}: round {rr.index + 1} of {len(result.rounds)}",
                     units="m*s" if s.axis == "base_linear" else "rad*s")
        written.append(path)
    return written


def tuning_benchmark(points: int = 100, axis: str = "shoulder", controller: str = "pd", duration: float = 20.0,
                     rate_hz: float = 1000.0, kp_max: float = 10_000.0, kd_max: float = 10_000.0) -> dict[str, Any]:
    """Wall and CPU seconds of one ``points`` x ``points`` grid of closed-loop runs, in this process.

    Default: 100 x 100 = 10,000 runs of 20 s at 1 kHz (PD, shoulder), after a
    short warm-up that loads the compiled kernel. CPU time counts every
    thread of the process.
    """
    import numba

    spec = TuningSpec(axis=axis, controller=controller, kp_max=kp_max, kd_max=kd_max, kp_points=points, kd_points=points,
                      duration=duration, rate_hz=rate_hz, rounds=1)
    problem = spec.problem()
    evaluate_gains(AxisTuningProblem(problem.model_name, axis, controller, problem.reference, duration=0.01),
                   np.array([1.0, 2.0]), np.array([1.0, 2.0]))
    kp, kd = grid_axes(0.0, kp_max, points, 0.0, kd_max, points)
    KP, KD = np.meshgrid(kp, kd)
    t0, c0 = time.perf_counter(), time.process_time()
    rows = evaluate_chunk(problem, KP.ravel(), KD.ravel())
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    j = int(np.argmin(np.where(np.isfinite(rows[:, 0]), rows[:, 0], np.inf)))
    runs = KP.size
    return {
        "axis": axis, "controller": controller, "runs": runs, "duration_s": duration, "rate_hz": rate_hz,
        "steps_per_run": round(duration * rate_hz), "wall_s": wall, "cpu_s": cpu, "runs_per_s": runs / wall,
        "simulated_s_per_wall_s": runs * duration / wall, "threads": numba.get_num_threads(),
        "diverged": int(rows[:, 4].sum()), "best_kp": float(KP.flat[j]), "best_kd": float(KD.flat[j]),
        "best_itae": float(rows[j, 0]),
    }

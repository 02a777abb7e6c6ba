"""Monte-Carlo robustness to model errors: PD, decoupled CTP and whole-body CTP.

The robot (plant) is the params file. The controllers' model is the prior a
student would have: every inertial and friction number of the params file
off by a uniform error in [-X %, +X %] (``PERTURBED``), and so is where the
shoulder's and the elbow's COM lie along their links (``arm.com_fraction``,
mid-length in the params file: +-X % of it moves the COM by up to 0.15 of the
link at 30 %; the waist's COM lies on the waist axis, where it changes no
torque, and the lengths are geometry of the URDF: both stay exact). Each sample i draws one
direction u_i in [-1, 1]^k and uses X u_i at every level X (common random
numbers), and its own encoder-noise seed. PD uses no model, so its runs do
not depend on X (run once per sample). "identified": the same prior, then
every parameter the identification of :mod:`experiments.identification`
can tell (from logs of the robot: the arm excitation and two wheel-torque
runs of the base, COMs included: ``com=True``) replaces the prior's; what it
cannot tell (arm.m1) keeps the prior's error. Discrete control at 1 kHz, zero-order
hold, 3-count encoders, actuator saturation at the params file's limits
(:func:`sim.build.robot_torque_limits`, no other source).

Manoeuvres: (a) the thesis's single-axis steps (exponential, tau = 0.1 s,
as its CTP tests) on the shoulder and on the base's path, the other axes
holding; (b) a coupled manoeuvre: the base drives 1 m and turns 1.2 rad
while the arm moves (as ``mmlab reproduce``). Score: the sum of the axes'
ITAE (rad*s and m*s), per run; diverged runs are counted apart.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiments.thesis_values import GAINS
from robot.params import load_params
from sim.build import robot_torque_limits
from sim.ensemble import RunSummary, run_ensemble
from sim.scenario import Scenario

AXES = ("base_linear", "base_angular", "waist", "shoulder", "elbow")
LEVELS = (5.0, 10.0, 20.0, 30.0)
CONTROLLERS = ("pd", "ctp_decoupled", "ctp_wholebody")
CTP_GAINS = {"kp": 400.0, "kd": 40.0}
"""CTP gains of every axis: e'' + 40 e' + 400 e = 0 (double pole at -20 1/s), held by the 1 kHz loop."""
PD_GAINS = GAINS["pd_noise"]
"""PD gains the thesis tuned with sensor noise (tables 3.3, 3.4)."""
PERTURBED = ("arm.m1", "arm.m2", "arm.m3", "arm.friction.0", "arm.friction.1", "arm.friction.2", "arm.armature.0",
             "base.mass", "base.yaw_inertia", "base.linear_friction", "base.angular_friction",
             "arm.com_fraction.1", "arm.com_fraction.2")
"""Parameters given a relative error (list entries by index)."""
ARM_HOLD = {"waist": 0.0, "shoulder": 0.9, "elbow": -0.6}
"""rad: the arm's pose in the single-axis base step."""


def manoeuvres() -> dict[str, tuple[dict[str, Any], dict[str, float], float]]:
    """name -> (references, initial positions, duration s)."""
    exp = {"kind": "exponential", "t0": 0.5, "tau": 0.1}
    return {
        "step_shoulder": ({"shoulder": {**exp, "target": 1.0}}, {}, 4.0),
        "step_base_linear": ({"base_linear": {**exp, "target": 1.0}}, dict(ARM_HOLD), 4.0),
        "coupled": ({
            "base_linear": {"kind": "min_jerk", "target": 1.0, "t0": 0.5, "duration": 3.0},
            "base_angular": {"kind": "min_jerk", "target": 1.2, "t0": 0.5, "duration": 2.0},
            "waist": {"kind": "min_jerk", "target": 1.0, "t0": 1.0, "duration": 1.5},
            "shoulder": {"kind": "min_jerk", "target": 0.8, "t0": 1.0, "duration": 1.5},
            "elbow": {"kind": "min_jerk", "target": -0.9, "t0": 1.0, "duration": 1.5},
        }, {}, 10.0),
    }


def scenario_for(manoeuvre: str, controller: str, model_params: dict[str, Any], seed: int) -> dict[str, Any]:
    """Scenario mapping of one run (plant = params file; ``model_params`` = the CTP's model)."""
    refs, initial, duration = manoeuvres()[manoeuvre]
    gains = ({a: {"kp": PD_GAINS[a][0], "kd": PD_GAINS[a][1]} for a in AXES} if controller == "pd"
             else {a: dict(CTP_GAINS) for a in AXES})
    return {
        "name": f"robust_{manoeuvre}_{controller}", "model": "mobile_manipulator",
        "controller": {"kind": controller, "gains": gains, "robot_torque_limits": True,
                       "model_params": model_params if controller != "pd" else {}},
        "reference": refs, "initial": {"positions": initial},
        "sensor": {"kind": "encoder", "noise_counts": 3, "seed": seed},
        "timing": {"duration": duration, "control": "discrete", "rate_hz": 1000.0},
    }


def directions(samples: int, seed: int) -> np.ndarray:
    """(samples, len(PERTURBED)) uniform directions in [-1, 1]."""
    return np.random.default_rng([seed, 1]).uniform(-1.0, 1.0, (samples, len(PERTURBED)))


def perturbed(direction: np.ndarray, level_percent: float) -> dict[str, Any]:
    """Params overrides of the prior: each PERTURBED value times 1 + level * direction."""
    raw = load_params().model_dump()
    out: dict[str, Any] = {}
    for key, u in zip(PERTURBED, direction, strict=True):
        parts = key.split(".")
        if parts[-1].isdigit():
            name = ".".join(parts[:-1])
            vals = out.setdefault(name, list(raw[parts[0]][parts[1]]))
            vals[int(parts[-1])] = float(vals[int(parts[-1])] * (1.0 + level_percent / 100.0 * u))
        else:
            out[key] = float(raw[parts[0]][parts[1]] * (1.0 + level_percent / 100.0 * u))
    return out


# ----- the identified model ---------------------------------------------------------------
@dataclass
class IdentifiedRobot:
    """What identification told about the robot, to refine any prior."""

    overlay: dict[str, Any]
    report: dict[str, Any] = field(default_factory=dict)

    def refine(self, prior: dict[str, Any]) -> dict[str, Any]:
        """The prior with every identified parameter replaced (the rest, e.g. arm.m1, keeps the prior's error)."""
        return {**prior, **self.overlay}


def identification_logs(out: Path) -> list[Path]:
    """Simulate the robot's identification logs (3-count encoders, 1 kHz): the arm excitation on its mount, and
    the base alone with +1/+1 and +1/-1 N*m on the wheels (the thesis's tests 4 and 6).

    The base is identified alone: with the arm aboard and held by a 1 kHz PD, the arm sways and its reaction
    on the base biased the base's mass by -16 % and Jb by -23 % in a trial (the 1-DOF regression has no
    term for it).
    """
    from experiments.shipped_scenarios import load_named
    from sim.simulation import run_scenario

    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "excitation.csv"]
    run_scenario(load_named("identify_arm_excitation")).to_csv(paths[0])
    for name, torques in (("wheels_forward", {"tau_r": 1.0, "tau_l": 1.0}), ("wheels_turn", {"tau_r": 1.0, "tau_l": -1.0})):
        sc = Scenario.model_validate({
            "name": name, "model": "base", "controller": {"kind": "none", "open_loop_torques": torques},
            "sensor": {"kind": "encoder", "noise_counts": 3, "seed": 5},
            "timing": {"duration": 10.0, "control": "discrete", "rate_hz": 1000.0},
        })
        paths.append(out / f"{name}.csv")
        run_scenario(sc).to_csv(paths[-1])
    return paths


def identify_robot(out: Path) -> IdentifiedRobot:
    """Identify the robot from freshly simulated logs (see :func:`identification_logs`)."""
    from experiments.identification import identify_logs

    res = identify_logs(identification_logs(out), truth_overrides={}, com=True)
    return IdentifiedRobot(res.overlay(), res.as_dict())


# ----- running ------------------------------------------------------------------------
@dataclass
class RobustnessSpec:
    levels: tuple[float, ...] = LEVELS
    samples: int = 500
    seed: int = 0
    identified: dict[str, Any] | None = None
    """An identified overlay to use as is (every sample), instead of identifying the robot first."""

    def __post_init__(self) -> None:
        if not self.levels or any(not (0.0 < x < 100.0) for x in self.levels):
            raise ValueError("levels: each prior error must lie between 0 and 100 %")
        if not 1 <= self.samples <= 100_000:
            raise ValueError("samples: between 1 and 100000")


def run_chunk(items: list[dict[str, Any]]) -> list[tuple[str, float | None, tuple[float, ...]]]:
    """Run scenario mappings in this process (threads over the cores); plain tuples come back."""
    scenarios = [Scenario.model_validate(s) for s in items]
    return [(r.status, r.t_fail, r.itae) for r in run_ensemble(scenarios)]


def plan(spec: RobustnessSpec, ident: IdentifiedRobot | None) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """(row labels, scenario mapping) of every run of the study."""
    dirs = directions(spec.samples, spec.seed)
    runs = []
    for man in manoeuvres():
        for i in range(spec.samples):
            runs.append(({"level": 0.0, "model": "none", "controller": "pd", "manoeuvre": man, "sample": i},
                         scenario_for(man, "pd", {}, seed=i)))
            for ctrl in CONTROLLERS[1:]:
                runs.append(({"level": 0.0, "model": "perfect", "controller": ctrl, "manoeuvre": man, "sample": i},
                             scenario_for(man, ctrl, {}, seed=i)))
            for level in spec.levels:
                prior = perturbed(dirs[i], level)
                models = {"prior": prior}
                if spec.identified is not None:
                    models["identified"] = {**prior, **spec.identified}
                elif ident is not None:
                    models["identified"] = ident.refine(prior)
                for kind, params in models.items():
                    for ctrl in CONTROLLERS[1:]:
                        runs.append(({"level": level, "model": kind, "controller": ctrl, "manoeuvre": man, "sample": i},
                                     scenario_for(man, ctrl, params, seed=i)))
    return runs


def execute(runs: list[tuple[dict[str, Any], dict[str, Any]]], scheduler: str | None = None, chunk: int = 64,
            on_chunk: Callable[[int], None] | None = None) -> list[dict[str, Any]]:
    """Run every planned scenario (in this process, or on a Dask cluster) and return one row per run."""
    from experiments.executors import InlineExecutor, make_executor

    executor = make_executor(scheduler) if scheduler else InlineExecutor()
    chunks = [runs[k : k + chunk] for k in range(0, len(runs), chunk)]
    rows: list[dict[str, Any]] = [{} for _ in runs]
    try:
        for ci, results in executor.map(run_chunk, [[sc for _, sc in c] for c in chunks]):
            for j, (status, t_fail, itae) in enumerate(results):
                labels = chunks[ci][j][0]
                rows[ci * chunk + j] = {**labels, "status": status, "t_fail": t_fail,
                                        "itae_total": float(np.sum(itae)),
                                        **{f"itae_{a}": v for a, v in zip(AXES, itae, strict=True)}}
            if on_chunk:
                on_chunk(len(results))
    finally:
        executor.close()
    return rows


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (manoeuvre, controller, model, level): median and 5-95 % of the total ITAE, fraction diverged."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["manoeuvre"], r["controller"], r["model"], r["level"]), []).append(r)
    out = []
    for (man, ctrl, model, level), rs in sorted(groups.items(), key=lambda kv: tuple(map(str, kv[0]))):
        ok = np.array([r["itae_total"] for r in rs if r["status"] == "finished"])
        q = np.percentile(ok, [5, 50, 95]) if ok.size else [np.nan] * 3
        out.append({"manoeuvre": man, "controller": ctrl, "model": model, "level": level, "runs": len(rs),
                    "diverged_fraction": 1.0 - ok.size / len(rs), "itae_p05": float(q[0]),
                    "itae_median": float(q[1]), "itae_p95": float(q[2])})
    return out


def conclusions(summary: list[dict[str, Any]], level: float = 20.0) -> dict[str, Any]:
    """At ``level``: whole-body vs decoupled median ITAE (prior and identified), identified vs perfect."""
    def med(man: str, ctrl: str, model: str, lev: float) -> float | None:
        for s in summary:
            if (s["manoeuvre"], s["controller"], s["model"], s["level"]) == (man, ctrl, model, lev):
                return s["itae_median"]
        return None

    out: dict[str, Any] = {"level_percent": level}
    for man in manoeuvres():
        row: dict[str, Any] = {}
        for model in ("perfect", "prior", "identified"):
            lev = 0.0 if model == "perfect" else level
            wb, dec = med(man, "ctp_wholebody", model, lev), med(man, "ctp_decoupled", model, lev)
            if wb is not None and dec is not None:
                row[model] = {"wholebody": wb, "decoupled": dec, "wholebody_gain_percent": 100.0 * (dec - wb) / dec}
        pd = med(man, "pd", "none", 0.0)
        row["pd"] = pd
        if "identified" in row and "perfect" in row:
            row["wholebody_identified_vs_perfect_percent"] = (
                100.0 * (row["identified"]["wholebody"] - row["perfect"]["wholebody"]) / row["perfect"]["wholebody"])
        out[man] = row
    return out


def run_study(spec: RobustnessSpec, out: str | Path, scheduler: str | None = None, progress: bool = True) -> list[Path]:
    """The whole study: identification, runs, CSV, summary JSON, figures and report."""
    import csv

    from experiments.robustness_report import write_figures, write_report

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ident = None if spec.identified is not None else identify_robot(out / "identification_logs")
    runs = plan(spec, ident)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(runs), desc="robustness", unit="run", leave=False)
    start = time.perf_counter()
    rows = execute(runs, scheduler, on_chunk=bar.update if bar else None)
    wall = time.perf_counter() - start
    if bar:
        bar.close()
    with (out / "runs.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    summary = summarise(rows)
    concl = conclusions(summary)
    meta = {"runs": len(rows), "wall_s": wall, "samples": spec.samples, "levels": list(spec.levels),
            "torque_limits": robot_torque_limits("mobile_manipulator"), "perturbed": list(PERTURBED),
            "identified_overlay": spec.identified if spec.identified is not None else (ident.overlay if ident else None)}
    (out / "summary.json").write_text(json.dumps({"meta": meta, "summary": summary, "conclusions": concl}, indent=2))
    written = [out / "runs.csv", out / "summary.json"]
    written += write_figures(summary, out)
    written.append(write_report(meta, summary, concl, out))
    return written


def robustness_bench(runs: int = 1000, scheduler: str | None = None, threads: int | None = None) -> dict[str, Any]:
    """Time ``runs`` whole-body CTP coupled-manoeuvre runs (10 s, 1 kHz, noise, saturation), each with its own
    prior error (20 %) and noise seed, batched over samples. ``cpu_seconds``: this process's CPU time (all
    threads; with a scheduler, the cluster's is not counted); ``load_average_1min``: how busy the machine was;
    ``machine_baseline_s``: a fixed compiled workload on as many threads, timed just before the runs
    (:mod:`experiments.machine_baseline`: it moves with the machine, never with the code)."""
    from experiments.machine_baseline import machine_baseline

    dirs = directions(runs, 99)
    items = [scenario_for("coupled", "ctp_wholebody", perturbed(dirs[i], 20.0), seed=i) for i in range(runs)]
    run_chunk(items[:1])  # compile / load the kernel outside the timing
    n_threads = threads or os.cpu_count() or 1
    baseline = machine_baseline(n_threads)
    start = time.perf_counter()
    cpu0 = time.process_time()
    if scheduler:
        rows = execute([({"level": 20.0, "model": "prior", "controller": "ctp_wholebody", "manoeuvre": "coupled",
                          "sample": i}, it) for i, it in enumerate(items)], scheduler)
        finished = sum(r["status"] == "finished" for r in rows)
    else:
        scen = [Scenario.model_validate(s) for s in items]
        res: Sequence[RunSummary] = run_ensemble(scen, threads)
        finished = sum(r.status == "finished" for r in res)
    seconds = time.perf_counter() - start
    cpu = time.process_time() - cpu0
    return {"runs": runs, "seconds": seconds, "cpu_seconds": cpu, "runs_per_s": runs / seconds, "duration_s": 10.0, "rate_hz": 1000.0,
            "controller": "ctp_wholebody", "finished": finished, "threads": n_threads,
            "scheduler": scheduler, "load_average_1min": os.getloadavg()[0], "machine_baseline_s": baseline}

"""The ``fair`` protocol: PD and CTP on equal terms, as they would run on the robots.

Both controllers follow the same reference (the thesis's exponential,
tau = 0.1 s, and a minimum-jerk move of 1 s, each 0 -> 1 from t = 1 s), with
the actuators saturating at the robot's limits (params file), discrete
control at 1 kHz with zero-order hold, and the sensors read as on the robots
(``reading="robot"``: arm joints sampled at ``arm.sensor_rate_hz`` with a
difference quotient over that period, the base's velocity as the robot
reports it). Without noise the encoders still quantise; with noise they add
the thesis's 3 counts. Gains are tuned under exactly these conditions by the
project's tuner (:func:`experiments.tuning.tune_axis`, the discrete batch
simulator of :mod:`sim.batch`), one axis at a time with the others held, as
the thesis tuned.

The tuning box of each axis follows from its inertia and the control period:
a discrete PD loop is linearly stable only while Kd dt / I stays below 2, a
CTP loop while Kv dt does. Past that edge the saturation still bounds the
loop, which then chatters between the limits at the loop rate: its ITAE can
be low, but no engineer would run an actuator so. The box's Kd therefore ends
at 0.9 times the edge, and Kp at the gain that makes the loop critically
damped at that Kd (Kd^2 / 4I), capped at the tuner's largest gain (1e6). Tuned gains are
cached in ``fair_gains.json`` beside this module, keyed by the tuning spec
and the robot parameters; a cell whose spec or parameters changed is tuned
again. The grid is geometric (the box spans
five decades of Kp and four of Kd, from its top down), so low-gain optima
are found as surely as high-gain ones.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from experiments.tuning import AXIS_MODEL, GAIN_LIMIT, TuningSpec, tune_axis
from sim.axes import AXES
from sim.batch import axis_plant
from sim.build import model_and_tree
from sim.scenario import ReferenceSpec, Scenario

FAIR_RATE_HZ = 1000.0
FAIR_DURATION = 20.0
FAIR_READING = "robot"
NOISE_COUNTS = 3
SEED = 7
REFERENCES: dict[str, dict[str, Any]] = {
    "exponential": {"kind": "exponential", "start": 0.0, "target": 1.0, "t0": 1.0, "tau": 0.1},
    "min_jerk": {"kind": "min_jerk", "start": 0.0, "target": 1.0, "t0": 1.0, "duration": 1.0},
}
"""The two references both controllers are scored on (0 -> 1 rad or m from t = 1 s)."""
GAINS_FILE = Path(__file__).with_name("fair_gains.json")
KP_DECADES, KD_DECADES = 5, 4
"""The box's bottom: its top divided by 10 to these powers (a log grid has no zero)."""
STABILITY_MARGIN = 0.9
"""The box's Kd ends at this times the discrete loop's linear stability edge (Kd dt / I = 2)."""


@dataclass(frozen=True)
class TuningGrid:
    """Grid sizes and run length of the fair tuning (``quick`` for tests and a fast look)."""

    points: int = 21
    rounds: int = 4
    duration: float = FAIR_DURATION


FULL = TuningGrid()
QUICK = TuningGrid(points=9, rounds=2, duration=6.0)


def axis_inertia(axis: str) -> float:
    """Inertia (kg*m^2, or kg) of ``axis`` with the others held at zero (the tuning configuration)."""
    model, _ = model_and_tree(AXIS_MODEL[axis])
    return axis_plant(model, axis, np.zeros(model.nq)).inertia


def gain_box(axis: str, controller: str, rate_hz: float = FAIR_RATE_HZ) -> tuple[float, float]:
    """(kp_max, kd_max) of the tuning box (see module doc); gains start at 0."""
    dt = 1.0 / rate_hz
    inertia = 1.0 if controller == "ctp" else axis_inertia(axis)
    kd_max = STABILITY_MARGIN * 2.0 * inertia / dt
    kp_max = min(GAIN_LIMIT, kd_max**2 / (4.0 * inertia))
    return float(kp_max), float(kd_max)


def tuning_spec(axis: str, controller: str, reference: str, noise: bool, grid: TuningGrid = FULL,
                reading: str = FAIR_READING) -> TuningSpec:
    """The fair protocol's tuning spec of one cell."""
    kp_max, kd_max = gain_box(axis, controller)
    return TuningSpec(axis=axis, controller=controller, kp_min=kp_max / 10**KP_DECADES, kp_max=kp_max,
                      kd_min=kd_max / 10**KD_DECADES, kd_max=kd_max, spacing="log", kp_points=grid.points,
                      kd_points=grid.points, rounds=grid.rounds, duration=grid.duration, rate_hz=FAIR_RATE_HZ,
                      noise_counts=NOISE_COUNTS if noise else 0, seed=SEED,
                      reference=ReferenceSpec.model_validate(REFERENCES[reference]), control="discrete",
                      robot_torque_limits=True, reading=reading)


def _key(axis: str, controller: str, reference: str, noise: bool) -> str:
    return f"{axis}/{controller}/{reference}/{'noise' if noise else 'clean'}"


def fair_gains(grid: TuningGrid = FULL, use_cache: bool = True, progress: Any = None,
               cache_file: Path = GAINS_FILE) -> dict[str, dict[str, Any]]:
    """Tuned (kp, kd) of every fair cell: ``{key: {kp, kd, itae, at_edge, interior, spec}}``.

    Cached results are used when their spec equals today's; the others are
    tuned and, for the full grid, written back to ``cache_file``.
    """
    cached: dict[str, Any] = {}
    if use_cache and cache_file.exists():
        cached = json.loads(cache_file.read_text())
    robot = params_fingerprint()
    out: dict[str, dict[str, Any]] = {}
    changed = False
    for axis in AXIS_MODEL:
        for controller in ("pd", "ctp"):
            for reference in REFERENCES:
                for noise in (False, True):
                    key = _key(axis, controller, reference, noise)
                    spec = tuning_spec(axis, controller, reference, noise, grid)
                    dumped = spec.model_dump(mode="json")
                    hit = cached.get(key)
                    if hit is not None and hit.get("spec") == dumped and hit.get("params") == robot:
                        out[key] = hit
                        continue
                    if progress:
                        progress(f"tuning {key}")
                    res = tune_axis(spec)
                    last = res.rounds[-1]
                    out[key] = {"kp": res.best_kp, "kd": res.best_kd, "itae": res.best_itae, "at_edge": res.at_edge,
                                "interior": interior(res.best_kp, res.best_kd, spec, last.kp, last.kd), "spec": dumped,
                                "params": robot}
                    changed = True
    if changed and grid == FULL and use_cache:
        cache_file.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    return out


def params_fingerprint() -> str:
    """SHA-256 of the robot parameters a simulation reads (a cached tuning is stale when a limit or a mass changes;
    the numbers only the exports read do not count)."""
    import hashlib

    from robot.params import simulation_params

    return hashlib.sha256(json.dumps(simulation_params(), sort_keys=True).encode()).hexdigest()


def interior(kp: float, kd: float, spec: TuningSpec, kp_grid: np.ndarray | None = None,
             kd_grid: np.ndarray | None = None) -> str:
    """Where the optimum sits: 'interior', or which box edge it lies within one cell of the last
    round's grid (``kp_grid``, ``kd_grid``) of, and what that edge means."""
    def near(v: float, grid: np.ndarray | None, lo: float, hi: float) -> tuple[bool, bool]:
        bottom = grid[1] - grid[0] if grid is not None and grid.size > 1 else 0.0
        top = grid[-1] - grid[-2] if grid is not None and grid.size > 1 else 0.0
        return v <= lo + bottom * (1 + 1e-9), v >= hi - top * (1 - 1e-9)
    kp_low, kp_high = near(kp, kp_grid, spec.kp_min, spec.kp_max)
    kd_low, kd_high = near(kd, kd_grid, spec.kd_min, spec.kd_max)
    edges = []
    if kp_high:
        edges.append("kp at the box's top (the tuner's gain cap)" if spec.kp_max >= GAIN_LIMIT else "kp at the box's top")
    if kd_high:
        edges.append("kd at the box's top (0.9 x the discrete loop's stability edge: more would chatter)")
    if kp_low:
        edges.append("kp at the box's bottom (position feedback barely wanted)")
    if kd_low:
        edges.append("kd at the box's bottom (damping barely wanted)")
    return "interior" if not edges else "; ".join(edges)


def fair_scenario(axis: str, controller: str, reference: str, noise: bool, kp: float, kd: float,
                  duration: float = FAIR_DURATION, reading: str = FAIR_READING) -> Scenario:
    """One fair-protocol run: the axis alone, limits on, discrete 1 kHz, sensors as on the robots."""
    model = AXIS_MODEL[axis]
    return Scenario.model_validate({
        "name": f"fair_{axis}_{controller}_{reference}{'_noise' if noise else ''}", "model": model,
        "controller": {"kind": "pd" if controller == "pd" else "ctp_decoupled", "gains": {axis: {"kp": kp, "kd": kd}},
                       "robot_torque_limits": True},
        "reference": {axis: REFERENCES[reference]}, "locked": [a for a in AXES[model] if a != axis],
        "sensor": {"kind": "encoder", "noise_counts": NOISE_COUNTS if noise else 0, "seed": SEED, "reading": reading},
        "timing": {"duration": duration, "control": "discrete", "rate_hz": FAIR_RATE_HZ},
    })


def gains_key(axis: str, controller: str, reference: str, noise: bool) -> str:
    """Key of one cell in :func:`fair_gains`'s result."""
    return _key(axis, controller, reference, noise)

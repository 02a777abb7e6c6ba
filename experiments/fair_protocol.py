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
a discrete PD loop holds only while Kd dt / I stays below about 2, a CTP loop
while Kv dt does, so the box ends at 1.6 times those (a little past the
stability edge, so an optimum inside it is a real one) and Kp at the gain
that makes the loop critically damped at that Kd (Kd^2 / 4I), capped at the
tuner's largest gain (1e6). Tuned gains are
cached in ``fair_gains.json`` beside this module, keyed by the tuning spec;
a spec that changed is tuned again.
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
STABILITY_MARGIN = 1.6
"""The box's Kd ends at this times the discrete loop's stability edge (Kd dt / I = 2)."""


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
    return TuningSpec(axis=axis, controller=controller, kp_max=kp_max, kd_max=kd_max, kp_points=grid.points,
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
                    if hit is not None and hit.get("spec") == dumped:
                        out[key] = hit
                        continue
                    if progress:
                        progress(f"tuning {key}")
                    res = tune_axis(spec)
                    last = res.rounds[-1]
                    cells = (float(last.kp[1] - last.kp[0]), float(last.kd[1] - last.kd[0]))
                    out[key] = {"kp": res.best_kp, "kd": res.best_kd, "itae": res.best_itae, "at_edge": res.at_edge,
                                "interior": interior(res.best_kp, res.best_kd, spec, cells), "spec": dumped}
                    changed = True
    if changed and grid == FULL and use_cache:
        cache_file.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    return out


def interior(kp: float, kd: float, spec: TuningSpec, cells: tuple[float, float] = (0.0, 0.0)) -> str:
    """Where the optimum sits: 'interior', or which box edge it lies within one last-round grid cell
    (``cells`` = its kp and kd spacing) of, and what that edge means."""
    edges = []
    if kp >= spec.kp_max - cells[0]:
        edges.append("kp at the box's top (the tuner's gain cap)" if spec.kp_max >= GAIN_LIMIT else "kp at the box's top")
    if kd >= spec.kd_max - cells[1]:
        edges.append("kd at the box's top (past the linear discrete stability edge; saturation bounds the loop)")
    if kp <= spec.kp_min + cells[0]:
        edges.append("kp at 0 (position feedback not wanted)")
    if kd <= spec.kd_min + cells[1]:
        edges.append("kd at 0")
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

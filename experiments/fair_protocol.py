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
the thesis tuned. A student's custom law is tuned and run on the same terms
(:func:`tune_law_cell`, :func:`fair_scenario` with ``controller="custom"``).

The tuner's criterion: the least ITAE among the gains whose commanded torque
stays within the actuator's limit (``COMMAND_BOUND`` = 1: no saturation) once
the first transient is over (t >= ``SETTLED_AFTER``, 2 s after the reference
starts; both references are within 2 % of their end by then). Why: ITAE alone,
with the actuators saturating, rewards gains so high that the loop is a relay:
the applied torque then flips between the limits and the ITAE is set by the
torque available, not by the controller (shoulder PD had ended at Kp 1541,
commanding 623 N*m against 5.6; allowing twice the limit after the transient
still left it saturated 40 % of the time, its torque changing sign 35 times a
second). The first transient is left free: the references ask more than the
actuators have (the exponential's r'' = 1/tau^2 = 100 rad/s^2 at its start
times the shoulder's inertia is well above 5.6 N*m), so any controller that
follows them saturates there, and both may use the torque the robot has. Once
the reference has arrived the loop must be linear: the commanded torque holds
the load and answers the sensor's noise without driving the actuator into its
stops. The bound costs nothing where the loop is linear, and the tuner's batch
simulator checks it on every candidate (:func:`sim.batch.simulate_axis_batch_discrete`).
Each fair cell reports the peak commanded torque, the fraction of time
saturated and the chatter (sign changes of the commanded torque per second).

The tuning box of each axis follows from its inertia and the control period:
a discrete PD loop is linearly stable only while Kd dt / I stays below 2, a
CTP loop while Kv dt does. The box's Kd ends at 0.9 times the edge, and Kp at
the gain that makes the loop critically damped at that Kd (Kd^2 / 4I), capped
at the tuner's largest gain (1e6). The grid is geometric (the box spans five
decades of Kp and four of Kd, from its top down), so low-gain optima are found
as surely as high-gain ones.

Tuned gains ship in ``fair_gains.json`` beside this module (read only), keyed
by the tuning spec and a fingerprint of the robot parameters; a cell whose
spec or parameters changed is tuned again and kept in the user's cache
(``$MMLAB_CACHE_DIR`` or ``~/.cache/mmlab``, :func:`user_cache_file`), never
in the source tree. ``python -m experiments.fair_protocol --ship`` tunes every
cell afresh and rewrites the shipped file (for the project's maintainers, after
a change of the tuner or the robot's numbers; tests fail until it is done).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from experiments.tuning import AXIS_MODEL, GAIN_LIMIT, TuningSpec, tune_axis
from robot.model.axes import AXES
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
"""The shipped tuned gains (read only: the project never writes it at run time)."""
COMMAND_BOUND = 1.0
"""The tuner's bound: commanded torque at most this times the limit once the first transient is over."""
SETTLED_AFTER = 2.0
"""s after the reference's start where the first transient ends and the bound's window starts."""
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


def acceleration_gains(controller: str, law: str | None = None, n: int = 5) -> bool:
    """Whether a controller's gains act on acceleration (CTP's 1/s^2, 1/s) rather than force (PD's N*m/rad,
    N*m*s/rad): CTP's do; a custom law's (of ``n`` axes) do when it multiplies by the model's mass matrix ``M``."""
    if controller == "custom" and law is not None:
        from sim.custom_law import check_law

        return "M" in check_law(law, n).reads
    return controller == "ctp"


def gain_box(axis: str, controller: str, rate_hz: float = FAIR_RATE_HZ, law: str | None = None) -> tuple[float, float]:
    """(kp_max, kd_max) of the tuning box (see module doc); gains start at 0. A custom law's box is CTP's
    or PD's as its gains act (:func:`acceleration_gains`)."""
    dt = 1.0 / rate_hz
    inertia = 1.0 if acceleration_gains(controller, law, len(AXES[AXIS_MODEL[axis]])) else axis_inertia(axis)
    kd_max = STABILITY_MARGIN * 2.0 * inertia / dt
    kp_max = min(GAIN_LIMIT, kd_max**2 / (4.0 * inertia))
    return float(kp_max), float(kd_max)


def tuning_spec(axis: str, controller: str, reference: str, noise: bool, grid: TuningGrid = FULL,
                reading: str = FAIR_READING, law: str | None = None) -> TuningSpec:
    """The fair protocol's tuning spec of one cell (``controller`` ``custom``: the gains of ``law``)."""
    kp_max, kd_max = gain_box(axis, controller, law=law)
    return TuningSpec(axis=axis, controller=controller, kp_min=kp_max / 10**KP_DECADES, kp_max=kp_max,
                      kd_min=kd_max / 10**KD_DECADES, kd_max=kd_max, spacing="log", kp_points=grid.points,
                      kd_points=grid.points, rounds=grid.rounds, duration=grid.duration, rate_hz=FAIR_RATE_HZ,
                      noise_counts=NOISE_COUNTS if noise else 0, seed=SEED,
                      reference=ReferenceSpec.model_validate(REFERENCES[reference]), control="discrete",
                      robot_torque_limits=True, reading=reading, command_bound=COMMAND_BOUND,
                      settled_after=REFERENCES[reference]["t0"] + SETTLED_AFTER, law=law)


def tune_law_cell(law: str, axis: str, reference: str, noise: bool, grid: TuningGrid = FULL) -> dict[str, Any]:
    """A custom law's gains tuned in one fair cell, on the same terms as PD's and CTP's (same reference,
    limits, sensors, bound and tuner; whole-model runs, :mod:`sim.law_tuning`): the entry of
    :func:`tune_entry`. Not cached: a law is the student's, not the project's."""
    return tune_entry(tuning_spec(axis, "custom", reference, noise, grid, law=law), params_fingerprint())


def _key(axis: str, controller: str, reference: str, noise: bool) -> str:
    return f"{axis}/{controller}/{reference}/{'noise' if noise else 'clean'}"


def user_cache_file() -> Path:
    """Where retuned gains are kept: ``$MMLAB_CACHE_DIR/fair_gains.json``, else ``~/.cache/mmlab/``."""
    root = os.environ.get("MMLAB_CACHE_DIR")
    return Path(root) / "fair_gains.json" if root else Path.home() / ".cache" / "mmlab" / "fair_gains.json"


def cell_keys() -> list[tuple[str, str, str, bool]]:
    """(axis, controller, reference, noise) of every fair cell, in the report's order."""
    return [(axis, controller, reference, noise) for axis in AXIS_MODEL for controller in ("pd", "ctp")
            for reference in REFERENCES for noise in (False, True)]


def _read(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def valid_entry(entry: dict[str, Any] | None, spec: TuningSpec, robot: str) -> bool:
    """True when a cached ``entry`` was tuned with ``spec`` on the robot whose fingerprint is ``robot``."""
    return entry is not None and entry.get("spec") == spec.model_dump(mode="json") and entry.get("params") == robot


def fair_gains(grid: TuningGrid = FULL, use_cache: bool = True, progress: Any = None,
               cache_file: Path | None = None, shipped: Path = GAINS_FILE) -> dict[str, dict[str, Any]]:
    """Tuned (kp, kd) of every fair cell: ``{key: {kp, kd, itae, at_edge, interior, spec, params}}``.

    With ``use_cache``, an entry of the shipped file (``shipped``, read only) or of the user's cache
    (``cache_file``, default :func:`user_cache_file`) whose spec and robot fingerprint equal today's is
    used; the other cells are tuned and, for the full grid, written to the user's cache.
    """
    cache_file = cache_file or user_cache_file()
    sources = [_read(shipped), _read(cache_file)] if use_cache else []
    robot = params_fingerprint()
    out: dict[str, dict[str, Any]] = {}
    tuned = False
    for axis, controller, reference, noise in cell_keys():
        key = _key(axis, controller, reference, noise)
        spec = tuning_spec(axis, controller, reference, noise, grid)
        hit = next((src[key] for src in sources if valid_entry(src.get(key), spec, robot)), None)
        if hit is not None:
            out[key] = hit
            continue
        if progress:
            progress(f"tuning {key}")
        out[key] = tune_entry(spec, robot)
        tuned = True
    if tuned and grid == FULL and use_cache:
        try:
            cache_file.parent.mkdir(parents=True, exist_ok=True)
            cache_file.write_text(json.dumps({**_read(cache_file), **out}, indent=1, sort_keys=True) + "\n")
        except OSError:
            pass  # an unwritable cache only costs the next run its tuning
    return out


def tune_entry(spec: TuningSpec, robot: str) -> dict[str, Any]:
    """One cell tuned: the entry :func:`fair_gains` caches."""
    res = tune_axis(spec)
    last = res.rounds[-1]
    return {"kp": res.best_kp, "kd": res.best_kd, "itae": res.best_itae, "at_edge": res.at_edge,
            "interior": interior(res.best_kp, res.best_kd, spec, last.kp, last.kd),
            "spec": spec.model_dump(mode="json"), "params": robot}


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
                  duration: float = FAIR_DURATION, reading: str = FAIR_READING, law: str | None = None) -> Scenario:
    """One fair-protocol run: the axis alone, limits on, discrete 1 kHz, sensors as on the robots
    (``controller`` ``custom``: ``law`` with these gains)."""
    model = AXIS_MODEL[axis]
    kind = {"pd": "pd", "custom": "custom"}.get(controller, "ctp_decoupled")
    return Scenario.model_validate({
        "name": f"fair_{axis}_{controller}_{reference}{'_noise' if noise else ''}", "model": model,
        "controller": {"kind": kind, "gains": {axis: {"kp": kp, "kd": kd}}, "robot_torque_limits": True,
                       "law": law},
        "reference": {axis: REFERENCES[reference]}, "locked": [a for a in AXES[model] if a != axis],
        "sensor": {"kind": "encoder", "noise_counts": NOISE_COUNTS if noise else 0, "seed": SEED, "reading": reading},
        "timing": {"duration": duration, "control": "discrete", "rate_hz": FAIR_RATE_HZ},
    })


def gains_key(axis: str, controller: str, reference: str, noise: bool) -> str:
    """Key of one cell in :func:`fair_gains`'s result."""
    return _key(axis, controller, reference, noise)


def ship(path: Path = GAINS_FILE, progress: Any = print) -> None:
    """Tune every fair cell on the full grid, ignoring every cache, and write ``path`` (the shipped file)."""
    robot = params_fingerprint()
    out = {}
    for axis, controller, reference, noise in cell_keys():
        key = _key(axis, controller, reference, noise)
        progress(f"tuning {key}")
        out[key] = tune_entry(tuning_spec(axis, controller, reference, noise, FULL), robot)
    path.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["--ship"]:
        sys.exit("usage: python -m experiments.fair_protocol --ship   (retune every cell, rewrite fair_gains.json)")
    ship()

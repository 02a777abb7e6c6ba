"""What the console's widgets mean: labels, presets, parsing and checks.

Pure functions over :mod:`sim.scenario` types, no viser: every value a
browser sends passes through here before it reaches a session, and a bad
value raises :class:`InputError` with a message the student can act on.
"""

from __future__ import annotations

import html
import json
import math
import threading
from functools import lru_cache
from typing import Any

import numpy as np

from app.lab.labs import check_lines
from app.lab.run_record import OPEN_LOOP_NOTE, has_reference
from app.lab.session import SPEEDS, default_scenario
from robot.model import DynamicsModel, load_model
from robot.model.axes import AXES, AXIS_UNITS, BODIES
from sim.metrics import format_settling
from sim.scenario import MAX_GAIN, DisturbanceSpec, Gains, ReferenceSpec, Scenario, SensorSpec, joint_limits
from sim.stability import discrete_loop_stability

ALL_AXES: tuple[str, ...] = AXES["mobile_manipulator"]

CONTROLLERS: dict[str, str] = {
    "PD": "pd",
    "CTP decoupled (arm + base)": "ctp_decoupled",
    "CTP whole-body": "ctp_wholebody",
    "CTP whole-body, saturation-aware": "ctp_wholebody_saturation",
    "Open loop (no controller)": "none",
    "My law (see My controller)": "custom",
}
CONTROLLER_LABEL = {kind: label for label, kind in CONTROLLERS.items()}
CONTROLLER_SHORT = {"pd": "PD", "ctp_decoupled": "CTP dec.", "ctp_wholebody": "CTP whole",
                    "ctp_wholebody_saturation": "CTP whole sat.", "none": "open loop",
                    "custom": "my law"}

AXIS_LABEL = {
    "base_linear": "base linear",
    "base_angular": "base angular",
    "waist": "waist",
    "shoulder": "shoulder",
    "elbow": "elbow",
}

GAIN_PRESETS: dict[str, tuple[str, dict[str, tuple[float, float]]]] = {
    "PD tuned in simulation": ("pd", {
        "waist": (6630.0, 5740.0), "shoulder": (18000.0, 800.0), "elbow": (51400.0, 1040.0),
        "base_angular": (880.0, 72.0), "base_linear": (40.0, 68.0)}),
    "CTP used on hardware": ("ctp", {
        "waist": (331500.0, 28700.0), "shoulder": (90000.0, 514000.0), "elbow": (8000.0, 5200.0),
        "base_angular": (44000.0, 3600.0), "base_linear": (11110.0, 150.0)}),
    "PD tuned with noise": ("pd", {
        "waist": (1009.0, 88.0), "shoulder": (3490.0, 113.0), "elbow": (2000.0, 40.0),
        "base_angular": (17920.0, 100.0), "base_linear": (557.0, 89.0)}),
}
"""The thesis's gain tables (Kp, Kd), with the controller family they belong to."""

REFERENCE_SHAPES: dict[str, str] = {
    "step": "step", "exponential": "exponential", "min-jerk": "min_jerk", "waypoints": "waypoints", "hold": "hold"}
REFERENCE_LABEL = {kind: label for label, kind in REFERENCE_SHAPES.items()}

SPEED_LABELS: dict[str, float] = {f"{s:g}x": float(s) for s in SPEEDS}

GAIN_LOG_MIN = 0.0
"""Log slider floor: the slider at its left end reads 0 and means a gain of 0 (gains below 1 are typed in the
number field under it; the slider then rests at its left end)."""
GAIN_LOG_MAX = math.log10(MAX_GAIN)
MAX_DISTURBANCE = 1000.0
MAX_PULSE_S = 10.0
MAX_REFERENCE_DELAY_S = 300.0
MAX_REFERENCE = 100.0


class InputError(ValueError):
    """A value from the GUI that the console refuses; the message says why."""


# ----- numbers ---------------------------------------------------------------
def finite(value: Any, what: str, lo: float | None = None, hi: float | None = None) -> float:
    """``value`` as a finite float within [lo, hi], or InputError."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what}: '{value}' is not a number") from None
    if not math.isfinite(x):
        raise InputError(f"{what}: must be a finite number")
    if lo is not None and x < lo:
        raise InputError(f"{what}: {x:g} is below the minimum {lo:g}")
    if hi is not None and x > hi:
        raise InputError(f"{what}: {x:g} is above the maximum {hi:g}")
    return x


def whole(value: Any, what: str, lo: int, hi: int) -> int:
    """``value`` as an integer within [lo, hi] (no silent truncation)."""
    x = finite(value, what, lo, hi)
    if not x.is_integer():
        raise InputError(f"{what}: must be a whole number, got {x:g}")
    return int(x)


def gain_value(value: Any, axis: str, which: str) -> float:
    """A Kp or Kd entry, 0 to MAX_GAIN."""
    return finite(value, f"{which.capitalize()} of {AXIS_LABEL.get(axis, axis)}", 0.0, MAX_GAIN)


def slider_to_gain(position: Any, axis: str, which: str) -> float:
    """Log10 slider position to a gain, rounded to 3 significant digits; the floor is 0."""
    p = finite(position, f"{which.capitalize()} slider of {AXIS_LABEL.get(axis, axis)}", GAIN_LOG_MIN, GAIN_LOG_MAX)
    if p <= GAIN_LOG_MIN + 1e-9:
        return 0.0
    g = 10.0**p
    return float(f"{g:.3g}")


def gain_to_slider(gain: float) -> float:
    """Slider position (log10, 0.01 steps) showing ``gain``; 0 (and any gain under 1) at the left end."""
    if gain < 10.0**GAIN_LOG_MIN:
        return GAIN_LOG_MIN
    return round(min(math.log10(gain), GAIN_LOG_MAX), 2)


def gain_marks() -> tuple[tuple[float, str], ...]:
    return ((0.0, "0"), (1.0, "10"), (2.0, "100"), (4.0, "10k"), (6.0, "1M"))


# ----- choices ---------------------------------------------------------------
def controller_kind(label: Any) -> str:
    if label not in CONTROLLERS:
        raise InputError(f"controller: unknown choice '{label}'")
    return CONTROLLERS[label]


def speed_value(label: Any) -> float:
    if label not in SPEED_LABELS:
        raise InputError(f"speed: choose one of {', '.join(SPEED_LABELS)}")
    return SPEED_LABELS[label]


def speed_label(speed: float) -> str:
    return min(SPEED_LABELS, key=lambda k: abs(SPEED_LABELS[k] - speed))


def preset_gains(name: str, current_kind: str) -> tuple[str, dict[str, Gains]]:
    """(controller kind, gains) of a preset; 'reset' gives the console's defaults.

    A CTP preset keeps a CTP controller already chosen, else picks the
    decoupled one the thesis ran on the hardware."""
    if name == "reset":
        spec = default_scenario().controller
        kind = current_kind if current_kind != "none" else spec.kind
        return kind, dict(spec.gains)
    if name not in GAIN_PRESETS:
        raise InputError(f"preset: unknown preset '{name}'")
    family, table = GAIN_PRESETS[name]
    kind = "pd" if family == "pd" else (current_kind if current_kind.startswith("ctp") else "ctp_decoupled")
    return kind, {a: Gains(kp=kp, kd=kd) for a, (kp, kd) in table.items()}


def disturbance_targets(model: str) -> list[str]:
    """Dropdown entries: the model's axes, then its bodies."""
    return [f"axis: {a}" for a in AXES[model]] + [f"body: {b}" for b in BODIES[model]]


def disturbance_spec(model: str, target: Any, magnitude: Any, direction: Any, duration: Any) -> DisturbanceSpec:
    """A pulse of ``duration`` s from now; body forces point along ``direction`` (world)."""
    if target not in disturbance_targets(model):
        raise InputError(f"disturbance: '{target}' is not part of the '{model}' model")
    kind, name = str(target).split(": ", 1)
    mag = finite(magnitude, "disturbance magnitude", -MAX_DISTURBANCE, MAX_DISTURBANCE)
    width = finite(duration, "disturbance duration (s)", 1e-3, MAX_PULSE_S)
    if kind == "axis":
        return DisturbanceSpec(kind="axis", axis=name, magnitude=mag, t0=0.0, t1=width)
    try:
        d = np.array([finite(c, "disturbance direction", -1e6, 1e6) for c in direction], dtype=float)
    except TypeError:
        raise InputError("disturbance direction: give three numbers (x, y, z)") from None
    if d.shape != (3,) or np.linalg.norm(d) < 1e-9:
        raise InputError("disturbance direction: give a non-zero (x, y, z) vector")
    force = (mag * d / np.linalg.norm(d)).tolist()
    return DisturbanceSpec(kind="body", body=name, force=force, point="com", t0=0.0, t1=width)


def sensor_spec(noise_on: Any, counts: Any, seed: int) -> SensorSpec:
    n = whole(counts, "noise (encoder counts)", 0, 10_000)
    return SensorSpec(kind="encoder" if bool(noise_on) else "ideal", noise_counts=n, seed=seed)


def parse_waypoints(text: str, axes: tuple[str, ...]) -> dict[str, list[tuple[float, float]]]:
    """Lines ``axis: t q, t q, ...`` (times in s of run time) to waypoint lists."""
    out: dict[str, list[tuple[float, float]]] = {}
    for raw in str(text).splitlines():
        line = raw.strip()
        if not line:
            continue
        if ":" not in line:
            raise InputError(f"waypoints: write 'axis: t q, t q, ...', got '{line}'")
        name, rest = (s.strip() for s in line.split(":", 1))
        axis = name.replace(" ", "_")
        if axis not in axes:
            raise InputError(f"waypoints: unknown axis '{name}'; choose from {', '.join(axes)}")
        pairs = []
        for chunk in rest.split(","):
            parts = chunk.split()
            if len(parts) != 2:
                raise InputError(f"waypoints of {name}: each point is 't q', got '{chunk.strip()}'")
            pairs.append((finite(parts[0], f"waypoint time of {name}", 0.0, 3600.0),
                          finite(parts[1], f"waypoint of {name}", -MAX_REFERENCE, MAX_REFERENCE)))
        out[axis] = pairs
    return out


def within_joint_range(axis: str, value: float, what: str, limits: dict[str, tuple[float, float]] | None = None) -> float:
    """``value`` (rad) if it lies in the arm joint's range (any value for the base's axes), else InputError."""
    ranges = limits if limits is not None else joint_limits()
    if axis in ranges:
        lo, hi = ranges[axis]
        if not lo <= value <= hi:
            raise InputError(f"{what}: {value:g} rad is outside the {AXIS_LABEL.get(axis, axis)} joint's range "
                             f"{lo:.3g} to {hi:.3g} rad")
    return value


def reference_specs(shape: Any, axes: tuple[str, ...], targets: dict[str, Any], now: float, delay: Any, tau: Any,
                    move_time: Any, waypoints: str, current: dict[str, float],
                    limits: dict[str, tuple[float, float]] | None = None) -> dict[str, ReferenceSpec]:
    """New references for every axis (waypoints: the axes listed), starting ``delay`` s from ``now``.

    Before the run starts the move leaves from the axis's initial position;
    during a run it leaves from the reference's current value. Every value is
    checked before any is returned (arm targets within ``limits``, default the
    robot's ``arm.joint_limits``), so a refusal leaves every axis as it was."""
    if shape not in REFERENCE_SHAPES:
        raise InputError(f"reference: unknown shape '{shape}'")
    kind = REFERENCE_SHAPES[shape]
    wait = finite(delay, "reference: starts in (s)", 0.0, MAX_REFERENCE_DELAY_S)
    t0 = now + wait
    out: dict[str, ReferenceSpec] = {}
    if kind == "waypoints":
        lists = parse_waypoints(waypoints, axes)
        if not lists:
            raise InputError("waypoints: list at least one axis, e.g. 'waist: 1 0, 3 0.8'")
        for axis, pts in lists.items():
            for t, q in pts:
                within_joint_range(axis, q, f"waypoint of {AXIS_LABEL[axis]} at t = {t:g} s", limits)
            try:
                out[axis] = ReferenceSpec(kind="waypoints", waypoints=pts)
            except ValueError as exc:
                raise InputError(f"waypoints of {axis}: {_first_error(exc)}") from None
        return out
    tau_s = finite(tau, "exponential time constant (s)", 1e-3, 100.0)
    move_s = finite(move_time, "min-jerk move time (s)", 1e-2, 300.0)
    for axis in axes:
        target = finite(targets.get(axis), f"target of {AXIS_LABEL[axis]}", -MAX_REFERENCE, MAX_REFERENCE)
        if kind != "hold":
            within_joint_range(axis, target, f"target of {AXIS_LABEL[axis]}", limits)
        start = None if now <= 0.0 else float(current.get(axis, 0.0))
        if kind == "hold":
            out[axis] = ReferenceSpec(kind="hold", start=start)
        else:
            out[axis] = ReferenceSpec(kind=kind, start=start, target=target, t0=t0, tau=tau_s, duration=move_s)
    return out


def _first_error(exc: Exception) -> str:
    errors = getattr(exc, "errors", None)
    if callable(errors):
        return str(errors()[0]["msg"]).removeprefix("Value error, ")
    return str(exc)


# ----- stability -------------------------------------------------------------
_MODEL_LOCK = threading.Lock()


@lru_cache(maxsize=8)
def _private_model(name: str, overrides_json: str) -> DynamicsModel:
    """A model instance of the console's own: pinocchio's data buffers are not shared with other threads."""
    return load_model(name, overrides=json.loads(overrides_json))


def _configuration(has_base: bool, positions: list[float]) -> np.ndarray:
    """Model configuration ``q`` (x, y, phi, arm... or arm...) from axis positions; x = y = 0."""
    if has_base:
        return np.array([0.0, 0.0, *positions[1:]], dtype=float)
    return np.array(positions, dtype=float)


def reference_targets(scenario: Scenario, positions: list[float]) -> list[float]:
    """Where each axis's reference ends (its current position for hold/ramp)."""
    out = []
    for i, axis in enumerate(scenario.axes()):
        spec = scenario.reference.get(axis)
        if spec is None or spec.kind in ("hold", "ramp"):
            out.append(float(positions[i]))
        elif spec.kind == "waypoints":
            out.append(float(spec.waypoints[-1][1]))
        else:
            out.append(float(spec.target))
    return out


def loop_warning(scenario: Scenario, positions: list[float]) -> str:
    """Empty when the discrete loop holds the gains now and at the targets, else why not."""
    spec = scenario.controller
    if spec.kind == "none" or scenario.timing.control != "discrete":
        return ""
    axes = scenario.axes()
    if len(positions) != len(axes):
        return ""
    kp = np.array([spec.gains[a].kp if a in spec.gains else 0.0 for a in axes])
    kd = np.array([spec.gains[a].kd if a in spec.gains else 0.0 for a in axes])
    family = "pd" if spec.kind == "pd" else "ctp"
    encoder = scenario.sensor.kind == "encoder"
    targets = reference_targets(scenario, positions)
    with _MODEL_LOCK:
        model = _private_model(scenario.model, json.dumps(scenario.params, sort_keys=True))
        reports = [(where, discrete_loop_stability(model, _configuration(model.has_base, pos), kp, kd, scenario.timing.dt,
                                                   family, encoder))
                   for where, pos in (("now", positions), ("at the reference targets", targets))]
    for where, report in reports:
        if not report.stable:
            return f"{scenario.timing.rate_hz:g} Hz loop, {where}: {report.message()}"
    return ""


# ----- text ------------------------------------------------------------------
def status_markdown(snap: dict[str, Any]) -> str:
    """One status line: state, time, lag, what is loaded."""
    state = snap["status"]
    icon = {"running": "▶", "paused": "⏸", "ready": "●", "finished": "✔", "diverged": "✖"}.get(state, "")
    what = snap["test"] or CONTROLLER_SHORT.get(snap["controller"], snap["controller"])
    line = (f"{icon} **{state}** · t = {snap['t']:.2f} / {snap['duration']:.0f} s · lag {snap['lag']:.2f} s · "
            f"{snap['speed']:g}x · {what} · {snap['model'].replace('_', ' ')}")
    if snap.get("message"):
        line += f"  \n{snap['message']}"
    return line




def _fmt(x: Any) -> str:
    if x is None:
        return "—"
    x = float(x)
    return f"{x:.3g}" if 1e-3 <= abs(x) < 1e4 or x == 0 else f"{x:.2e}"


def results_html(results: list[dict[str, Any]], limit: int = 4) -> str:
    """The last ``limit`` runs side by side: one column per run, rows per axis metric."""
    if not results:
        return "<p style='font-size:0.85em;opacity:0.7'>No finished runs yet. Run a test or press Run.</p>"
    shown = list(enumerate(results, 1))[-limit:]
    axes = [a for a in ALL_AXES if any(a in r["metrics"] for _, r in shown)]
    head = "".join(f"<th>#{i}</th>" for i, _ in shown)
    rows = [
        ("run", [html.escape(str(r["name"])) for _, r in shown]),
        ("controller", [CONTROLLER_SHORT.get(r["controller"], r["controller"]) for _, r in shown]),
        ("status", [html.escape(str(r["status"])) for _, r in shown]),
        ("test", [_test_cell(r) for _, r in shown]),
    ]
    if any(r.get("test") for _, r in shown):
        rows.append(("measured", [_measured_cell(r) for _, r in shown]))
    if not any(has_reference(r["controller"]) for _, r in shown):
        axes = []  # open loop only: no reference, so no error, ITAE or settling to show, one row says so
        rows.append(("ITAE, t<sub>s</sub>", [f"<i>{OPEN_LOOP_NOTE}</i>" for _ in shown]))
    for a in axes:
        label = AXIS_LABEL[a]
        rows.append((f"{label} ITAE", [_metric_cell(r, a, lambda m: _fmt(m["itae"])) for _, r in shown]))
        rows.append((f"{label} t<sub>s</sub> (s)", [_metric_cell(r, a, lambda m: format_settling(m["settling_time"]))
                                                     for _, r in shown]))
        rows.append((f"{label} Kp / Kd", [_gains_cell(r, a) for _, r in shown]))
    body = "".join(f"<tr><th style='text-align:left'>{k}</th>{''.join(f'<td>{v}</td>' for v in vals)}</tr>" for k, vals in rows)
    note = f"<p style='font-size:0.75em;opacity:0.7'>Last {len(shown)} of {len(results)} runs; ITAE in rad·s² (m·s² for base linear)," \
           " t<sub>s</sub>: 2 % settling, N.E. = never" + (
               f"; ∅: {OPEN_LOOP_NOTE} (no error or ITAE)" if axes and any(r["controller"] == "none" for _, r in shown)
               else "") + ".</p>"
    style = "font-size:0.78em;border-collapse:collapse;width:100%"
    return f"<table style='{style}' border='1' cellpadding='3'><tr><th></th>{head}</tr>{body}</table>{note}"


def _metric_cell(result: dict[str, Any], axis: str, show: Any) -> str:
    if axis not in result["metrics"]:
        return "—"
    if not has_reference(result["controller"]):
        return "∅"
    return str(show(result["metrics"][axis]))


def _measured_cell(result: dict[str, Any]) -> str:
    lines = check_lines(result)
    return "<br>".join(html.escape(line) for line in lines) if lines else "—"


def verdict_line(result: dict[str, Any] | None) -> str:
    """A check's verdict and its measured numbers, for the status line (empty for a run that was no check)."""
    test = (result or {}).get("test")
    if not test:
        return ""
    head = "✅ **check passed**" if test["passed"] else "❌ **check FAILED**"
    return f"{head}: " + "; ".join(check_lines(result))


def _test_cell(result: dict[str, Any]) -> str:
    test = result.get("test")
    if not test:
        return "—"
    return "<b style='color:#2b8a3e'>pass</b>" if test["passed"] else "<b style='color:#c92a2a'>fail</b>"


def _gains_cell(result: dict[str, Any], axis: str) -> str:
    if result["controller"] == "none":
        return "—"
    g = result["gains"].get(axis)
    return "—" if g is None else f"{_fmt(g['kp'])} / {_fmt(g['kd'])}"


def unit(axis: str) -> str:
    return AXIS_UNITS[axis]


MIN_PLOT_SPAN = {"m": 0.02, "rad": 0.02, "error": 0.02, "itae": 0.02}
"""Smallest y span a live plot shows (its unit): a settled or flat signal gets readable, distinct ticks
instead of a 2e-5 zoom labelled "0.5", "0.5", or uPlot's 0-100 for no data. Not below 0.02: uPlot labels
ticks with at most three decimals, so a finer step (0.00025) would read "0", "0", "0"."""


def y_scale(min_span: float) -> dict[str, Any]:
    """uPlot's y scale: auto range with 10 % padding and soft limits at ±min_span/2, which the range
    always includes (uPlot's soft mode 1), so it spans at least ``min_span`` and includes 0. Set once
    when the plot is made: the browser fits every update without a scale message."""
    half = 0.5 * float(min_span)
    return {"auto": True, "range": {"min": {"pad": 0.1, "soft": -half, "mode": 1},
                                    "max": {"pad": 0.1, "soft": half, "mode": 1}}}

"""Reproduce tables 3.5 and 3.6 of the thesis under two protocols, plus two studies it could not run.

* ``thesis`` protocol, as the thesis wrote it: every axis alone (the others
  held still, as the thesis tuned them), continuous control as the thesis
  simulated, 20 s, no actuator limits; PD with the thesis's gains on the step
  0 -> 1 at t = 1 s, CTP with its hardware gains on the steep exponential
  (tau = 0.1 s); without and with 3-count encoder noise read as a difference
  quotient (PD then uses the gains the thesis tuned with noise). The readings
  of :data:`THESIS_READINGS`, declared here before anything runs, are each
  applied to every cell of their class and judged on that class
  (:mod:`experiments.gap_hypotheses`); every cell ends in one status. Each
  noise-free CTP cell also gets the closed-form ITAE of its error equation
  (:mod:`sim.analytic_itae`) under every declared reading that changes it.
* ``fair`` protocol (:mod:`experiments.fair_protocol`): the same reference
  for both controllers (the exponential and a minimum-jerk move), actuators
  saturating at the robot's limits, discrete control at 1 kHz, sensors read
  as on the robots, gains tuned under those conditions; its own readings
  (:data:`FAIR_READINGS`, runs and recomputations under the fair protocol only).
* Sensor readings (thesis 3.4 read four ways), on the fair protocol with noise.
* Robustness: CTP whose model's masses, inertias and friction are off by
  -20 % and +20 % (the plant stays nominal), thesis protocol.
* Coupling: decoupled CTP (arm model + base model, as on the thesis's
  hardware) against whole-body CTP on a manoeuvre where the base turns and
  drives while the arm moves.
* Monte-Carlo (a reduced :mod:`experiments.robustness`): ``MONTE_CARLO_SAMPLES``
  random priors at +-``MONTE_CARLO_LEVEL`` % error (masses, inertias, friction,
  COMs), PD, decoupled and whole-body CTP, discrete 1 kHz with noise and
  saturation, with the prior and with the identified model.

Checks of the project's own physics (every run finished, every fair run's
applied torque within its limit, the tuner's ITAE equal to the full
simulator's for the same gains) go to ``Report.physics_failures``; where CTP
does not beat PD is a verdict on the thesis's claim, not a failure.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from experiments import fair_protocol as fair
from experiments import gap_hypotheses as gh
from experiments.gap_hypotheses import Reading, in_band
from experiments.thesis_values import GAINS, RESULTS
from robot.model.axes import ARM_AXES
from robot.model.axes import BASE_AXES as _BASE
from sim.analytic_itae import ctp_itae
from sim.build import robot_torque_limits
from sim.scenario import Scenario
from sim.simulation import run_scenario
from sim.trace import Trace

BASE_AXES = _BASE[::-1]
"""base_angular first: the order of the thesis's base tables"""
DURATION = 20.0
AXIS_ACTUATORS = {"waist": ("tau1",), "shoulder": ("tau2",), "elbow": ("tau3",),
                  "base_angular": ("tau_r", "tau_l"), "base_linear": ("tau_r", "tau_l")}
"""Actuators that drive each axis alone."""
READINGS = ("difference_quotient", "position_only", "sampled", "robot")
TUNER_TOLERANCE = 1e-4
"""Largest relative gap between the tuner's ITAE and the full simulator's for a fair cell's gains, limits
and reference with an exact sensor. The two are the same discrete scheme; with quantised, sampled
readings the loop is chaotic (one count rounded the other way parts the trajectories, see
``Cell.sensitivity``), so the identity is checked where it is not."""
FAIR_TIE = 0.005
"""Fair cells whose ITAEs differ by less than this fraction are a tie (both controllers pinned at the limit)."""
OFFSET_COUNTS = 0.37
"""Clean fair cells: initial position moved by this many encoder counts to measure the ITAE's spread."""


def axis_scenario(axis: str, controller: str, noise: bool, model_scale: float = 1.0, duration: float = DURATION) -> Scenario:
    """One axis alone, continuous control, thesis gains; controller 'pd' or 'ctp'."""
    model = "arm" if axis in ARM_AXES else "base"
    axes = ARM_AXES if model == "arm" else ("base_linear", "base_angular")
    table = "pd_noise" if (controller == "pd" and noise) else controller
    kp, kd = GAINS[table][axis]
    reference = {"kind": "step", "target": 1.0, "t0": 1.0} if controller == "pd" else \
        {"kind": "exponential", "target": 1.0, "t0": 1.0, "tau": 0.1}
    return Scenario.model_validate({
        "name": f"{axis}_{controller}{'_noise' if noise else ''}", "model": model,
        "controller": {"kind": "pd" if controller == "pd" else "ctp_decoupled", "gains": {axis: {"kp": kp, "kd": kd}},
                       "model_scale": model_scale},
        "reference": {axis: reference}, "locked": [a for a in axes if a != axis],
        "sensor": {"kind": "encoder" if noise else "ideal", "noise_counts": 3, "seed": 7},
        "timing": {"duration": duration, "control": "continuous", "rate_hz": 1000.0},
    })


def thesis_values(axis: str, controller: str, noise: bool) -> tuple[float, float | None]:
    """(ITAE, settling time or None = N.E.) of one cell of tables 3.5/3.6."""
    idx = (0 if controller == "pd" else 1) + (4 if noise else 0)
    return RESULTS[axis][idx], RESULTS[axis][idx + 2]


@dataclass
class Cell:
    """One axis x controller x noise (x reference) result of one protocol.

    ITAE in rad*s (m*s for base_linear); settling times in s (None = N.E.);
    torques in N*m (peak over the axis's actuators: commanded in the thesis
    protocol, which has no limits, applied in the fair one).
    """

    protocol: str
    axis: str
    controller: str
    noise: bool
    reference: str
    itae: float
    settling: float | None
    tracking_settling: float | None
    reference_settling: float | None
    run_status: str
    peak_torque: float
    peak_commanded: float
    torque_limit: float
    kp: float
    kd: float
    thesis_itae: float
    thesis_settling: float | None
    hypotheses: list[dict[str, Any]] = field(default_factory=list)
    """Every declared reading of the cell's class: {name, ratio, passed (the class's verdict)}."""
    status: str = "not_reproduced"
    """One of :data:`experiments.gap_hypotheses.STATUSES`."""
    hypothesis: str | None = None
    """The reading that explains the cell (status ``explained``)."""
    explained_ratio: float | None = None
    inconsistency: str = ""
    """The proof from the thesis's own numbers (status ``thesis_inconsistent``)."""
    analytic_itae: dict[str, Any] | None = None
    """Noise-free CTP cells: the closed-form ITAE of e'' + Kd e' + Kp e = 0 per declared reading."""
    saturated_fraction: float = 0.0
    """Fraction of the samples where the axis's commanded torque exceeds what an actuator gives."""
    chatter_hz: float = 0.0
    """Sign changes of the commanded torque per second (largest over the axis's actuators)."""
    sensitivity: float = 0.0
    """Fair cells: relative change of the ITAE with another noise seed (noisy cells) or the initial
    position ``OFFSET_COUNTS`` of a count off (clean cells): the spread of a quantised, sampled loop."""

    @property
    def id(self) -> str:
        """The cell's name in the readings' tables."""
        return (f"{self.protocol}/{self.axis}/{self.controller}/" + (f"{self.reference}/" if self.protocol == "fair" else "")
                + ("noise" if self.noise else "clean"))

    @property
    def key(self) -> dict[str, Any]:
        """The fields a reading's class is defined on."""
        return {"protocol": self.protocol, "axis": self.axis, "controller": self.controller, "noise": self.noise,
                "reference": self.reference}

    @property
    def explanation(self) -> str:
        """The status in words."""
        shown = "diverged" if self.ratio is None else f"x{self.ratio:.3g}"
        if self.status == "reproduced":
            return f"reproduced: within {gh.BAND:g}x ({shown})"
        if self.status == "explained":
            return f"explained by '{self.hypothesis}' (a reading that passed its class): {shown} -> x{self.explained_ratio:.3g}"
        if self.status == "thesis_inconsistent":
            return f"thesis inconsistent ({shown}): {self.inconsistency}"
        return f"not reproduced ({shown}): no declared reading that passed its class brings it within {gh.BAND:g}x"

    @property
    def ratio(self) -> float | None:
        """Ours / thesis's ITAE (None when ours is not finite)."""
        return self.itae / self.thesis_itae if math.isfinite(self.itae) and self.thesis_itae > 0 else None

    @property
    def settling_is_reference(self) -> bool:
        """True when the final-value settling time is the reference's own time to enter the band."""
        return (self.settling is not None and self.reference_settling is not None
                and abs(self.settling - self.reference_settling) <= 0.005)

    def as_json(self) -> dict[str, Any]:
        """The cell as report.json writes it."""
        out = {"id": self.id, "axis": self.axis, "noise": self.noise, "controller": self.controller,
               "reference": self.reference, "kp": self.kp, "kd": self.kd,
               "itae": _finite(self.itae), "thesis_itae": self.thesis_itae, "ratio": self.ratio,
               "settling_s": self.settling, "tracking_settling_s": self.tracking_settling,
               "thesis_settling_s": self.thesis_settling, "peak_torque": self.peak_torque,
               "torque_limit": self.torque_limit, "run_status": self.run_status, "status": self.status,
               "explanation": self.explanation, "hypotheses": self.hypotheses,
               "explained_ratio": self.explained_ratio, "itae_sensitivity": self.sensitivity}
        if self.status == "explained":
            out["hypothesis"] = self.hypothesis
        if self.status == "thesis_inconsistent":
            out["inconsistency"] = self.inconsistency
        if self.analytic_itae is not None:
            out["analytic_itae"] = self.analytic_itae
        if self.protocol == "fair":
            out.update(peak_commanded_torque=self.peak_commanded, saturated_fraction=self.saturated_fraction,
                       chatter_hz=self.chatter_hz)
        return out


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


@dataclass
class Report:
    """Both protocols, the readings appendix, the two studies and the checks."""

    thesis: list[Cell] = field(default_factory=list)
    fair: list[Cell] = field(default_factory=list)
    fair_gains: dict[str, dict[str, Any]] = field(default_factory=dict)
    hypotheses: list[dict[str, Any]] = field(default_factory=list)
    """Every declared reading judged on its class (:func:`experiments.gap_hypotheses.judge`)."""
    readings: list[dict[str, Any]] = field(default_factory=list)
    robustness: list[dict[str, Any]] = field(default_factory=list)
    monte_carlo: dict[str, Any] | None = None
    """The reduced Monte-Carlo study (``run_monte_carlo``); None in a quick run."""
    coupling: dict[str, Any] = field(default_factory=dict)
    physics_failures: list[str] = field(default_factory=list)
    lab_protocol: dict[str, Any] | None = None
    lab_protocol_reason: str = ""
    quick: bool = False

    def cell(self, axis: str, controller: str, noise: bool, protocol: str = "thesis",
             reference: str = "exponential") -> Cell:
        """One cell (the thesis protocol's reference is fixed per controller)."""
        cells = self.thesis if protocol == "thesis" else self.fair
        return next(c for c in cells if c.axis == axis and c.controller == controller and c.noise == noise
                    and (protocol == "thesis" or c.reference == reference))

    def verdicts(self) -> list[str]:
        """Where CTP beats PD, per protocol (and reference)."""
        out = []
        groups: list[tuple[str, str | None]] = [("thesis", None)] + [("fair", r) for r in fair.REFERENCES]
        for protocol, ref in groups:
            cells = self.thesis if protocol == "thesis" else self.fair
            if not cells:
                continue
            wins, total, losses, ties = 0, 0, [], []
            for axis in (*ARM_AXES, *BASE_AXES):
                for noise in (False, True):
                    pd = self.cell(axis, "pd", noise, protocol, ref or "exponential")
                    ctp = self.cell(axis, "ctp", noise, protocol, ref or "exponential")
                    total += 1
                    margin = 2.0 * max(pd.sensitivity, ctp.sensitivity)
                    if protocol == "fair":
                        margin = max(margin, FAIR_TIE)
                    name = f"{axis}{' noise' if noise else ''} (CTP {ctp.itae:.3g} vs PD {pd.itae:.3g})"
                    if abs(ctp.itae - pd.itae) <= margin * max(pd.itae, ctp.itae):
                        ties.append(name)
                    elif ctp.itae < pd.itae:
                        wins += 1
                    else:
                        losses.append(name)
            label = protocol + (f", {ref}" if ref else "")
            out.append(f"{label}: CTP's ITAE below PD's in {wins} of {total} cells"
                       + (f"; not in {', '.join(losses)}" if losses else "")
                       + (f"; a tie (within 0.5 % or twice the measured chaotic spread) in {', '.join(ties)}" if ties else ""))
        return out

    def all_hypotheses(self) -> list[dict[str, Any]]:
        """Every judged reading: the thesis and fair protocols', then chapter 4's."""
        return [*self.hypotheses, *((self.lab_protocol or {}).get("hypotheses") or [])]

    def status_counts(self) -> dict[str, dict[str, int]]:
        """Cells per status, per protocol (and chapter 4 when it ran)."""
        out = {"thesis": gh.status_counts([c.status for c in self.thesis]),
               "fair": gh.status_counts([c.status for c in self.fair])}
        if self.lab_protocol:
            out["chapter4"] = gh.status_counts([c["status"] for c in self.lab_protocol["cells"]])
        return out

    @property
    def failures(self) -> list[str]:
        """Cells of the thesis protocol where CTP does not beat PD (a verdict on the thesis's claim)."""
        return [v for v in self.verdicts() if v.startswith("thesis") and "; not in" in v]


def _axis_peaks(trace: Trace, axis: str) -> tuple[float, float]:
    """(peak |applied|, peak |commanded|) torque over the actuators driving ``axis`` (N*m)."""
    peaks = trace.peak_torques()
    names = AXIS_ACTUATORS[axis]
    return max(float(peaks[n]["applied"]) for n in names), max(float(peaks[n]["commanded"]) for n in names)


def _axis_limit(axis: str) -> float:
    model = "arm" if axis in ARM_AXES else "base"
    from robot.params import load_params

    limits = robot_torque_limits(model, load_params())
    return min(limits[n] for n in AXIS_ACTUATORS[axis])


def _torque_figures(trace: Trace, axis: str) -> tuple[float, float]:
    """(fraction of samples saturated, sign changes of the commanded torque per s) over ``axis``'s actuators."""
    import numpy as np

    if trace.t.size < 2:
        return 0.0, 0.0
    cols = [trace.actuators.index(n) for n in AXIS_ACTUATORS[axis]]
    cmd = trace.commanded if trace.commanded is not None else trace.actuator
    saturated = np.any(np.abs(cmd[:, cols]) > np.abs(trace.actuator[:, cols]) * (1.0 + 1e-9) + 1e-12, axis=1)
    span = float(trace.t[-1] - trace.t[0])
    signs = np.sign(cmd[:, cols])
    flips = max(int(np.sum(signs[1:, j] * signs[:-1, j] < 0.0)) for j in range(len(cols)))
    return float(np.mean(saturated)), flips / span if span > 0 else 0.0


def _cell_from_trace(protocol: str, axis: str, controller: str, noise: bool, reference: str, trace: Trace,
                     kp: float, kd: float) -> Cell:
    m = trace.metrics()["axes"][axis]
    applied, commanded = _axis_peaks(trace, axis)
    th_itae, th_settling = thesis_values(axis, controller, noise)
    itae = m["itae"] if trace.status == "finished" else math.inf
    cell = Cell(protocol, axis, controller, noise, reference, itae, m["settling_time"], m["tracking_settling_time"],
                m["reference_settling_time"], trace.status, applied, commanded, _axis_limit(axis), kp, kd,
                th_itae, th_settling)
    cell.saturated_fraction, cell.chatter_hz = _torque_figures(trace, axis)
    return cell


def _itae_of(dump: dict[str, Any], axis: str) -> float:
    tr = run_scenario(Scenario.model_validate(dump))
    return tr.metrics()["axes"][axis]["itae"] if tr.status == "finished" else math.inf


@dataclass
class CellRun:
    """A cell with the run behind it: what a reading is applied to."""

    cell: Cell
    dump: dict[str, Any]
    trace: Trace


def _everywhere(_key: dict[str, Any]) -> bool:
    return True


THESIS_READINGS: tuple[Reading, ...] = (
    Reading("printed formula t|q_dot|", "ITAE as printed in 3.1, the integral of t |q_dot| instead of t |e|",
            "thesis protocol, every cell", _everywhere, "trace"),
    Reading("clock from the switch", "the ITAE clock started at the reference's switching time (1 s), not the "
            "run's start", "thesis protocol, every cell", _everywhere, "trace"),
    Reading("thesis in degrees", "the thesis's ITAE in degrees (its number / 57.3 compared with ours): a rescale "
            "of the thesis's number, no run", "thesis protocol, every angular cell (not base_linear)",
            lambda k: k["axis"] != "base_linear", "rescale"),
    Reading("reference at t = 0", "the step (PD) and the exponential (CTP) switching at t = 0 instead of 1 s",
            "thesis protocol, every cell", _everywhere, "run"),
    Reading("PD on the exponential", "PD on the exponential (tau 0.1 s) instead of the step",
            "thesis protocol, every PD cell", lambda k: k["controller"] == "pd", "run"),
    Reading("CTP on the step", "CTP on the step instead of the exponential", "thesis protocol, every CTP cell",
            lambda k: k["controller"] == "ctp", "run"),
    Reading("noise on the position only", "the 3 counts of 3.4 on the position only (the velocity exact, no "
            "difference quotient)", "thesis protocol, every noisy cell", lambda k: k["noise"], "run"),
)
"""The thesis protocol's readings, declared before any run (judged by :func:`experiments.gap_hypotheses.passes`)."""

FAIR_READINGS: tuple[Reading, ...] = (
    Reading("fair: no actuator limits", "the fair run again with the actuators unlimited (same gains, sensors, "
            "reference, rate)", "fair protocol, every cell", _everywhere, "run"),
    Reading("fair: clock from the switch", "the fair run's ITAE with the clock started at the reference's start (1 s)",
            "fair protocol, every cell", _everywhere, "trace"),
    Reading("fair: printed formula t|q_dot|", "the fair run's integral of t |q_dot| instead of t |e|",
            "fair protocol, every cell", _everywhere, "trace"),
)
"""The fair protocol's readings: each a run or a recomputation under the fair protocol (no borrowed ratio)."""

READING_NAMES = tuple(r.name for r in (*THESIS_READINGS, *FAIR_READINGS))


def _reading_ratio(reading: Reading, run: CellRun) -> float | None:
    """Ours / thesis's ITAE of one cell with ``reading`` applied (see the readings' descriptions)."""
    c, dump, tr = run.cell, run.dump, run.trace
    i = tr.axis(c.axis)
    if tr.status != "finished":
        return None
    name = reading.name.removeprefix("fair: ")
    if name == "printed formula t|q_dot|":
        return gh.ratio_of(gh.itae_of_speed(tr.t, tr.velocity[:, i]), c.thesis_itae)
    if name == "clock from the switch":
        return gh.ratio_of(gh.itae_from(tr.t, tr.error[:, i], float(dump["reference"][c.axis]["t0"])), c.thesis_itae)
    if name == "thesis in degrees":
        return gh.ratio_of(c.itae, c.thesis_itae / gh.DEGREES_PER_RADIAN)
    ref = dump["reference"][c.axis]
    if name == "reference at t = 0":
        changed = gh.with_value(dump, ("reference", c.axis, "t0"), 0.0)
    elif name == "PD on the exponential":
        changed = gh.with_value(dump, ("reference", c.axis), {**ref, "kind": "exponential", "tau": 0.1})
    elif name == "CTP on the step":
        changed = gh.with_value(dump, ("reference", c.axis), {**ref, "kind": "step"})
    elif name == "noise on the position only":
        changed = gh.with_value(dump, ("sensor", "reading"), "position_only")
    elif name == "no actuator limits":
        changed = gh.with_value(dump, ("controller", "robot_torque_limits"), False)
    else:  # every declared name is handled above; a new one must be
        raise ValueError(f"reading: no computation for {reading.name!r}")
    return gh.ratio_of(_itae_of(changed, c.axis), c.thesis_itae)


def apply_readings(report: Report, runs: list[CellRun], declared: tuple[Reading, ...],
                   names: list[str] | None, progress: Callable[[str], None] | None) -> None:
    """Apply every reading to every cell of its class, judge it on the class, and set each cell's status."""
    chosen = [r for r in declared if names is None or r.name in names]
    judged = []
    for reading in chosen:
        members = [run for run in runs if reading.applies(run.cell.key)]
        if progress:
            progress(f"reading '{reading.name}' on {len(members)} cells")
        after = {run.cell.id: _reading_ratio(reading, run) for run in members}
        judged.append(gh.judge(reading, {run.cell.id: run.cell.ratio for run in members}, after))
    report.hypotheses += [{k: v for k, v in j.items() if k != "ratios"} for j in judged]
    for run in runs:
        c = run.cell
        c.hypotheses = [{"name": j["name"], "ratio": j["ratios"][c.id], "class_passed": j["passed"]}
                        for j in judged if c.id in j["ratios"]]
        c.status, c.hypothesis, c.explained_ratio = gh.cell_status(c.id, c.ratio, judged, c.inconsistency or None)


ANALYTIC_READINGS = {"as written (exponential from 1 s, clock from 0)": ("exponential", 1.0, 0.0, 1.0),
                     "clock from the switch": ("exponential", 1.0, 1.0, 1.0),
                     "reference at t = 0": ("exponential", 0.0, 0.0, 1.0),
                     "CTP on the step": ("step", 1.0, 0.0, 1.0),
                     "thesis in degrees": ("exponential", 1.0, 0.0, gh.DEGREES_PER_RADIAN)}
"""Declared readings that change a perfect-model CTP's error equation or its units: (reference, t0 s,
clock s, factor on ours); the printed formula and the noise readings are not ITAEs of that equation."""


def analytic_anchor(cell: Cell) -> None:
    """Closed-form ITAE of a noise-free CTP cell under each reading of ``ANALYTIC_READINGS``; when none is
    within 3x of the thesis's number the cell's inconsistency is that computation."""
    values = {}
    for name, (reference, t0, clock, factor) in ANALYTIC_READINGS.items():
        declared = next((r for r in THESIS_READINGS if r.name == name), None)
        if declared is not None and not declared.applies(cell.key):
            continue  # not a reading of this cell's class (degrees on the linear axis)
        itae = ctp_itae(cell.kp, cell.kd, reference, t0=t0, clock=clock)
        values[name] = {"itae": itae, "ratio": factor * itae / cell.thesis_itae}
    cell.analytic_itae = {"equation": "e'' + Kd e' + Kp e = 0", "kp": cell.kp, "kd": cell.kd,
                          "thesis_itae": cell.thesis_itae, "readings": values}
    if not any(in_band(v["ratio"]) for v in values.values()):
        shown = "; ".join(f"{n}: {v['itae']:.4g} (x{v['ratio']:.3g})" for n, v in values.items())
        cell.inconsistency = (f"with a perfect model the error obeys e'' + {cell.kd:g} e' + {cell.kp:g} e = 0, whose "
                              f"ITAE in closed form is, per declared reading, {shown}: none within {gh.BAND:g}x of the "
                              f"printed {cell.thesis_itae:.4g}")


def run_thesis_protocol(report: Report, duration: float, progress: Callable[[str], None] | None,
                        readings: list[str] | None = None) -> None:
    """Tables 3.5/3.6 as the thesis wrote them; the declared readings judged on their classes."""
    runs = []
    for axis in (*ARM_AXES, *BASE_AXES):
        for noise in (False, True):
            for controller in ("pd", "ctp"):
                if progress:
                    progress(f"thesis {axis} {controller}{' noise' if noise else ''}")
                sc = axis_scenario(axis, controller, noise, duration=duration)
                tr = run_scenario(sc)
                kp, kd = sc.controller.gains[axis].kp, sc.controller.gains[axis].kd
                ref = "step" if controller == "pd" else "exponential"
                cell = _cell_from_trace("thesis", axis, controller, noise, ref, tr, kp, kd)
                if controller == "pd":
                    cell.inconsistency = gh.settling_inconsistency(cell.thesis_itae, cell.thesis_settling, 1.0, 1.0) or ""
                elif not noise:
                    analytic_anchor(cell)
                report.thesis.append(cell)
                runs.append(CellRun(cell, sc.model_dump(mode="json"), tr))
    apply_readings(report, runs, THESIS_READINGS, readings, progress)


def _thesis_proof(report: Report, axis: str, controller: str, noise: bool) -> str:
    """The thesis cell's inconsistency (a property of the thesis's number, which a fair cell compares with)."""
    th = next((c for c in report.thesis if (c.axis, c.controller, c.noise) == (axis, controller, noise)), None)
    return f"the thesis's number itself: {th.inconsistency}" if th is not None and th.inconsistency else ""


def run_fair_protocol(report: Report, grid: fair.TuningGrid, use_cache: bool,
                      progress: Callable[[str], None] | None, readings: list[str] | None = None) -> None:
    """Both controllers on both references, limits on, discrete 1 kHz, robot sensors, gains tuned so."""
    report.fair_gains = fair.fair_gains(grid, use_cache=use_cache, progress=progress)
    runs = []
    for axis in (*ARM_AXES, *BASE_AXES):
        for reference in fair.REFERENCES:
            for noise in (False, True):
                for controller in ("pd", "ctp"):
                    if progress:
                        progress(f"fair {axis} {controller} {reference}{' noise' if noise else ''}")
                    g = report.fair_gains[fair.gains_key(axis, controller, reference, noise)]
                    sc = fair.fair_scenario(axis, controller, reference, noise, g["kp"], g["kd"], grid.duration)
                    tr = run_scenario(sc)
                    cell = _cell_from_trace("fair", axis, controller, noise, reference, tr, g["kp"], g["kd"])
                    cell.sensitivity = _spread(sc, axis, noise, cell.itae)
                    cell.inconsistency = _thesis_proof(report, axis, controller, noise)
                    _check_fair_cell(report, cell, g)
                    _check_tuner(report, sc, cell)
                    report.fair.append(cell)
                    runs.append(CellRun(cell, sc.model_dump(mode="json"), tr))
    apply_readings(report, runs, FAIR_READINGS, readings, progress)


def _check_fair_cell(report: Report, cell: Cell, gains: dict[str, Any]) -> None:
    label = f"fair {cell.axis} {cell.controller} {cell.reference}{' noise' if cell.noise else ''}"
    if cell.run_status != "finished":
        report.physics_failures.append(f"{label}: the run {cell.run_status}")
    if cell.peak_torque > cell.torque_limit * (1.0 + 1e-9):
        report.physics_failures.append(f"{label}: applied torque {cell.peak_torque:.6g} N*m above the limit "
                                       f"{cell.torque_limit:.6g} N*m")


def _spread(sc: Scenario, axis: str, noise: bool, itae: float) -> float:
    """Relative ITAE change with another noise draw (noisy) or a fraction of a count of initial offset (clean)."""
    from sim.build import model_and_tree, sensor_quantum

    moved = sc.model_dump(mode="json")
    if noise:
        moved["sensor"]["seed"] += 1
    else:
        model, _ = model_and_tree(sc.model)
        quantum = sensor_quantum(sc.model, model.params)[sc.axes().index(axis)]
        moved["initial"]["positions"][axis] = OFFSET_COUNTS * float(quantum)
    return abs(_itae_of(moved, axis) - itae) / itae if math.isfinite(itae) and itae > 0 else 0.0


def _check_tuner(report: Report, sc: Scenario, cell: Cell) -> None:
    """The tuner's batch simulator against the full simulator for this cell's gains, exact sensor."""
    import numpy as np

    from sim.batch import AxisTuningProblem, evaluate_gains

    exact = sc.model_dump(mode="json")
    exact["sensor"] = {"kind": "ideal"}
    full = _itae_of(exact, cell.axis)
    problem = AxisTuningProblem(sc.model, cell.axis, cell.controller, sc.reference[cell.axis],
                                duration=sc.timing.duration, rate_hz=sc.timing.rate_hz, control="discrete",
                                robot_torque_limits=True, reading="ideal")
    batch = float(evaluate_gains(problem, np.array([cell.kp]), np.array([cell.kd]))[0, 0])
    if not (math.isfinite(full) and abs(batch - full) <= TUNER_TOLERANCE * abs(full)):
        report.physics_failures.append(
            f"fair {cell.axis} {cell.controller} {cell.reference}{' noise' if cell.noise else ''}: the tuner's ITAE "
            f"{batch:.9g} differs from the full simulator's {full:.9g} (exact sensor, same gains and limits)")


def run_readings(report: Report, duration: float, progress: Callable[[str], None] | None) -> None:
    """Appendix: the four readings of 3.4 on the fair protocol (exponential, noise, fair gains)."""
    for reading in READINGS:
        for axis in (*ARM_AXES, *BASE_AXES):
            row: dict[str, Any] = {"reading": reading, "protocol": "fair", "reference": "exponential", "axis": axis}
            for controller in ("pd", "ctp"):
                if progress:
                    progress(f"reading {reading} {axis} {controller}")
                g = report.fair_gains[fair.gains_key(axis, controller, "exponential", True)]
                tr = run_scenario(fair.fair_scenario(axis, controller, "exponential", True, g["kp"], g["kd"], duration,
                                                     reading=reading))
                row[f"{controller}_itae"] = _finite(tr.metrics()["axes"][axis]["itae"]) if tr.status == "finished" else None
            row["ctp_better"] = (row["ctp_itae"] is not None and row["pd_itae"] is not None
                                 and row["ctp_itae"] < row["pd_itae"])
            report.readings.append(row)
    for reading in ("difference_quotient", "position_only"):  # the thesis protocol allows the continuous readings
        for axis in (*ARM_AXES, *BASE_AXES):
            row = {"reading": reading, "protocol": "thesis", "reference": "step (PD) / exponential (CTP)", "axis": axis}
            for controller in ("pd", "ctp"):
                if progress:
                    progress(f"reading {reading} {axis} {controller} (thesis)")
                dump = axis_scenario(axis, controller, True, duration=duration).model_dump(mode="json")
                dump["sensor"]["reading"] = reading
                row[f"{controller}_itae"] = _finite(_itae_of(dump, axis))
            row["ctp_better"] = (row["ctp_itae"] is not None and row["pd_itae"] is not None
                                 and row["ctp_itae"] < row["pd_itae"])
            report.readings.append(row)


def coupled_scenario(kind: str, duration: float = 10.0, base_model: str | None = None) -> Scenario:
    """Base turns and drives while the arm moves: the thesis's CTP hardware gains. ``base_model``: the
    plant's base, ``no_slip`` or ``slip`` (None: the parameter file's); the CTPs keep the no-slip model."""
    gains = {a: {"kp": kp, "kd": kd} for a, (kp, kd) in GAINS["ctp"].items()}
    ref = {
        "base_linear": {"kind": "min_jerk", "target": 1.0, "t0": 0.5, "duration": 3.0},
        "base_angular": {"kind": "min_jerk", "target": 1.2, "t0": 0.5, "duration": 2.0},
        "waist": {"kind": "min_jerk", "target": 1.0, "t0": 1.0, "duration": 1.5},
        "shoulder": {"kind": "min_jerk", "target": 0.8, "t0": 1.0, "duration": 1.5},
        "elbow": {"kind": "min_jerk", "target": -0.9, "t0": 1.0, "duration": 1.5},
    }
    return Scenario.model_validate({
        "name": f"coupled_{kind}", "model": "mobile_manipulator", "base_model": base_model,
        "controller": {"kind": kind, "gains": gains}, "reference": ref,
        "timing": {"duration": duration, "control": "continuous", "rate_hz": 1000.0},
    })


def run_studies(report: Report, traces: dict[str, Trace], duration: float,
                progress: Callable[[str], None] | None) -> None:
    """Model-error robustness and decoupled vs whole-body CTP (thesis protocol)."""
    for axis in (*ARM_AXES, *BASE_AXES):
        row: dict[str, Any] = {"axis": axis, "nominal": report.cell(axis, "ctp", False).itae,
                               "pd": report.cell(axis, "pd", False).itae}
        for scale in (0.8, 1.2):
            if progress:
                progress(f"{axis} ctp model x{scale}")
            tr = run_scenario(axis_scenario(axis, "ctp", False, model_scale=scale, duration=duration))
            row[f"x{scale}"] = tr.metrics()["axes"][axis]["itae"] if tr.status == "finished" else float("inf")
        report.robustness.append(row)
    from experiments.coupling_study import coupling_study

    if progress:
        progress("whole-body coupling study (experiments.coupling_study)")
    report.coupling = coupling_study()


MONTE_CARLO_SAMPLES = 20
"""Samples of the reduced Monte-Carlo in the report (``mmlab robustness`` runs 500 per level)."""
MONTE_CARLO_LEVEL = 20.0
"""Its prior error, +-% (the issue's target level)."""


def run_monte_carlo(report: Report, progress: Callable[[str], None] | None,
                    samples: int = MONTE_CARLO_SAMPLES, level: float = MONTE_CARLO_LEVEL) -> None:
    """The robustness study of :mod:`experiments.robustness` at one level and ``samples`` samples: the robot
    identified from its simulated logs first, then every run (3 manoeuvres x (PD, 2 CTPs perfect, 2 CTPs with
    the prior, 2 with the identified model)); median and 5-95 % of the total ITAE, fraction diverged."""
    import tempfile
    import time
    from pathlib import Path

    from experiments import robustness as rb

    spec = rb.RobustnessSpec(levels=(level,), samples=samples, seed=0)
    if progress:
        progress("Monte-Carlo: identifying the robot from its simulated logs")
    with tempfile.TemporaryDirectory(prefix="mmlab-mc-") as tmp:
        ident = rb.identify_robot(Path(tmp))
    runs = rb.plan(spec, ident)
    if progress:
        progress(f"Monte-Carlo: {len(runs)} runs")
    start = time.perf_counter()
    rows = rb.execute(runs)
    summary = rb.summarise(rows)
    report.monte_carlo = {"samples": samples, "level_percent": level, "runs": len(rows),
                          "wall_s": time.perf_counter() - start, "perturbed": list(rb.PERTURBED),
                          "torque_limits": robot_torque_limits("mobile_manipulator"), "identified_overlay": ident.overlay,
                          "summary": summary, "conclusions": rb.conclusions(summary, level)}
    for r in rows:
        if r["status"] not in ("finished", "diverged"):
            report.physics_failures.append(f"Monte-Carlo {r['manoeuvre']} {r['controller']} sample {r['sample']}: "
                                           f"the run {r['status']}")


def all_reading_names() -> tuple[str, ...]:
    """Names of every declared reading: the thesis protocol's, the fair protocol's and chapter 4's."""
    from experiments.lab_protocol_gaps import HYPOTHESES

    return (*READING_NAMES, *(h.name for h in HYPOTHESES))


def check_reading_names(names: list[str] | None) -> None:
    """ValueError naming the field ``reading`` for a name that is not a declared reading."""
    if names is None:
        return
    declared = all_reading_names()
    unknown = [n for n in names if n not in declared]
    if unknown:
        raise ValueError(f"reading: unknown reading {unknown[0]!r} (declared: {'; '.join(declared)})")


def run_reproduction(duration: float = DURATION, progress: Callable[[str], None] | None = None, quick: bool = False,
                     use_cache: bool = True, readings: list[str] | None = None) -> tuple[Report, dict[str, Trace]]:
    """Both protocols, the readings appendix and (unless ``quick``) the studies and the reduced Monte-Carlo.

    ``quick``: a coarse fair tuning of 6 s runs (not cached) and no studies,
    for tests and a first look; ``use_cache=False`` tunes the fair gains again.
    ``readings``: names of the declared readings to apply (None: all; ValueError for an unknown name).
    """
    check_reading_names(readings)
    report = Report(quick=quick)
    traces: dict[str, Trace] = {}
    run_thesis_protocol(report, duration, progress, readings)
    grid = fair.QUICK if quick else fair.FULL
    run_fair_protocol(report, grid, use_cache and not quick, progress, readings)
    run_readings(report, grid.duration, progress)
    if not quick:
        run_studies(report, traces, duration, progress)
        run_monte_carlo(report, progress)
    for c in report.thesis:
        if c.run_status != "finished":
            report.physics_failures.append(f"thesis {c.axis} {c.controller}{' noise' if c.noise else ''}: the run {c.run_status}")
    if quick:
        report.lab_protocol_reason = "quick run: the chapter-4 protocol on the emulators was not run"
    else:
        if progress:
            progress("chapter-4 protocol on the emulators (simulated clock)")
        run_lab_protocol(report, readings)
    return report, traces


LAB_REPEATS = 1
"""Repeats of the chapter-4 protocol in the report (the thesis ran 7; `mmlab lab-protocol` does)."""


def run_lab_protocol(report: Report, readings: list[str] | None = None) -> None:
    """Tables 4.1/4.2 on the emulated robots (simulated clock), a ratio in every cell and the tested
    cause of every gap over 3x (:func:`experiments.lab_protocol.lab_protocol_results`)."""
    try:
        from experiments.lab_protocol_gaps import HYPOTHESES, lab_protocol_results

        chosen = tuple(h for h in HYPOTHESES if readings is None or h.name in readings)
        lab = lab_protocol_results(repeats=LAB_REPEATS, hypothesis_repeats=1, log=lambda _line: None, hypotheses=chosen)
    except Exception as exc:  # the emulators live in another layer; their failure must not hide the rest
        report.lab_protocol_reason = f"the emulated chapter-4 protocol failed: {type(exc).__name__}: {exc}"
        return
    lab.pop("report", None)  # the runs' samples: in `mmlab lab-protocol`'s own report
    report.lab_protocol = {"repeats": LAB_REPEATS, "hardware": "emulated, simulated clock", **lab}


def progress_steps(quick: bool) -> int:
    """Number of progress calls :func:`run_reproduction` makes at most (for a progress bar)."""
    fair_runs = 5 * 2 * 2 * 2
    tuning = fair_runs  # at most: cached gains are not tuned again
    readings = 4 * 5 * 2 + 2 * 5 * 2
    studies = 0 if quick else 5 * 2 + 2 + 1 + 2
    return 20 + tuning + fair_runs + readings + studies + len(READING_NAMES)


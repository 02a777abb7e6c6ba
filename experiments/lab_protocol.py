"""The chapter-4 protocol on the robots: N runs to the camera goal with CTP and with PD.

Each run: the robot starts at rest (base at the run frame's origin, arm at
:data:`ARM_START`); the camera finds the red object (median of a few frames)
and :mod:`robot.vision.reference` turns it into the base's references (2 m
from the object, heading -40 deg to it); the arm is sent from its start pose
to :data:`ARM_GOAL` (waist pointing at where the object will be, +40 deg) as
a set-point while the base turns and drives; then the
:class:`~sim.plants.robot_loop.RobotLoop` runs the controller to the end and
the run's Trace gives ITAE and settling time per axis (:mod:`sim.metrics`).
The robots run as the thesis drove them (:data:`~sim.plants.robot_loop.THESIS_LOOP`):
both controllers end as position targets for the Katana, which moves along
its own speed/acceleration profile, and as VEL/RVEL for the Pioneer, ramped
at its own accelerations. Averages over the runs are written in the layout
of the thesis's tables 4.1 (arm) and 4.2 (base), the thesis's values beside
ours, with figures of the averaged running ITAE (figs. 4.10-4.20) and of the
first run of each controller; :func:`chapter4_summary` adds the ratio of
every cell and the tested cause of every gap over 3x.

Settling times are averaged over the runs that settled ("N.E." if none did;
the count is given).
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiments import thesis_values
from robot.hardware.katana import KatanaDriver
from robot.hardware.pioneer import PioneerDriver
from robot.hardware.safety import SafetyLimits
from robot.model.axes import ARM_AXES, BASE_AXES
from robot.vision import BaseGoal, Detection, Frame, RedDetector, TargetLost, base_goal, base_waypoints, schedule
from sim.plants.robot_gains import hardware_controller
from sim.plants.robot_loop import THESIS_LOOP, LoopConfig, RobotLoop
from sim.scenario import ControllerSpec, ReferenceSpec, Scenario
from sim.trace import Trace

ARM_START = (0.0, 1.0, -1.5)
"""rad: arm folded up, as carried"""
ARM_GOAL = (math.radians(40.0), 0.3, -0.5)
"""rad: reaching out, waist turned to the object (which ends 40 deg to the left)"""

THESIS_TABLE_4_1 = {"waist": (7.8021, 7.8531, 17.6008, 17.1884), "shoulder": (2.7793, 2.8098, 10.8030, 10.7823),
                    "elbow": (3.8800, 3.9514, 13.8637, 13.7791)}
"""Arm: (ITAE CTP, ITAE PD [rad s], settling CTP, settling PD [s])."""
THESIS_TABLE_4_2 = {"base_linear": (4.49, 6.3094, 4.43, 4.9784), "base_angular": (11.6472, 50.0046, 1.4664, 3.9736)}
"""Base: (ITAE CTP, ITAE PD [m s or rad s], settling CTP, settling PD [s])."""

SETPOINT_TAU = 0.1
"""s: time constant of CTP's exponential set-point reference (as the simulations, thesis 3.3)"""

CONTROLLER_LABELS = {"ctp_decoupled": "CTP", "pd": "PD", "ctp_wholebody": "CTP whole-body"}


@dataclass
class RunResult:
    """One run of one controller."""

    controller: str
    repeat: int
    status: str
    metrics: dict[str, dict[str, Any]] = field(default_factory=dict)
    goal: dict[str, Any] | None = None
    message: str = ""
    trace: Trace | None = None


@dataclass
class LabReport:
    """All runs and their averages."""

    runs: list[RunResult]
    controllers: tuple[str, ...]
    loop: dict[str, Any] = field(default_factory=dict)

    def average(self, controller: str, axis: str) -> dict[str, Any]:
        """Mean ITAE and mean settling time (over the runs that settled) of one axis."""
        ok = [r for r in self.runs if r.controller == controller and r.status == "finished"]
        itae = [r.metrics[axis]["itae"] for r in ok]
        settled = [r.metrics[axis]["settling_time"] for r in ok if r.metrics[axis]["settling_time"] is not None]
        return {"itae": statistics.fmean(itae) if itae else None,
                "settling_time": statistics.fmean(settled) if settled else None,
                "settled": len(settled), "runs": len(ok)}

    def as_dict(self) -> dict[str, Any]:
        return {
            "controllers": list(self.controllers),
            "averages": {c: {a: self.average(c, a) for a in (*ARM_AXES, *BASE_AXES)} for c in self.controllers},
            "runs": [{"controller": r.controller, "repeat": r.repeat, "status": r.status, "message": r.message,
                      "goal": r.goal, "metrics": r.metrics} for r in self.runs],
            "loop": {k: v for k, v in self.loop.items() if not k.endswith("_times")},
            "measured_rates": measured_rates(self),
        }


def measure(read: Callable[[], Frame | None], detector: RedDetector, frames: int = 3) -> Detection | TargetLost:
    """Median bearing and distance over a few frames; TargetLost if no frame shows the object."""
    found: list[Detection] = []
    last: TargetLost = TargetLost("no frame from the camera")
    for _ in range(frames):
        frame = read()
        if frame is None:
            continue
        det = detector.detect(frame)
        if isinstance(det, TargetLost):
            last = det
        else:
            found.append(det)
    if not found:
        return last
    return sorted(found, key=lambda d: d.distance)[len(found) // 2]


def _setpoint(controller: str, target: float, t0: float) -> ReferenceSpec:
    """The thesis's set-point references (3.2, 3.3): PD a step, CTP (finite second derivative) an exponential."""
    if controller == "pd":
        return ReferenceSpec(kind="step", target=target, t0=t0)
    return ReferenceSpec(kind="exponential", target=target, t0=t0, tau=SETPOINT_TAU)


def _controller(kind: str, gains: dict[str, dict[str, tuple[float, float]]] | None) -> ControllerSpec:
    spec = hardware_controller(kind)
    table = (gains or {}).get("pd" if kind == "pd" else "ctp")
    if not table:
        return spec
    return ControllerSpec.model_validate({**spec.model_dump(), "gains": {a: {"kp": kp, "kd": kd} for a, (kp, kd) in table.items()}})


def lab_scenario(goal: BaseGoal, controller: str, duration: float | None = None, *, arm_reference: str = "step",
                 base_reference: str = "waypoints", gains: dict[str, dict[str, tuple[float, float]]] | None = None) -> Scenario:
    """The run's Scenario: camera references for the base, ARM_START -> ARM_GOAL for the arm.

    ``duration`` (s) shortens the motion to fit (phases scaled, 1.5 s left to settle);
    default: the nominal schedule plus 3 s. ``arm_reference``: ``"step"`` (the goal at
    ``t0``: a step for PD, the exponential for CTP, as the thesis's tuning references) or
    ``"min_jerk"`` (a planned move over the base's turn and drive); ``base_reference``:
    ``"waypoints"`` (turn, drive, turn) or ``"step"`` (the camera's goal at once). ``gains``:
    (Kp, Kd) per axis under ``"pd"`` / ``"ctp"`` instead of :data:`~sim.plants.robot_gains.HARDWARE_GAINS`.
    """
    if arm_reference not in ("step", "min_jerk") or base_reference not in ("waypoints", "step"):
        raise ValueError(f"arm_reference {arm_reference!r} / base_reference {base_reference!r}: "
                         "step or min_jerk / waypoints or step")
    nominal = schedule(goal, t0=0.5)
    if duration is None:
        sched, length = nominal, nominal.end + 3.0
    else:
        scale = min(1.0, max(0.2, (duration - 1.5 - nominal.t0) / (nominal.end - nominal.t0)))
        sched, length = schedule(goal, t0=0.5, time_scale=scale), duration
    if base_reference == "step":
        refs = {"base_linear": _setpoint(controller, goal.path_length, sched.t0),
                "base_angular": _setpoint(controller, goal.heading, sched.t0)}
    else:
        refs = {axis: ReferenceSpec(kind="waypoints", waypoints=w) for axis, w in base_waypoints(goal, sched).items()}
    arm_time = sched.turn1 + sched.drive
    for axis, target in zip(ARM_AXES, ARM_GOAL, strict=True):
        refs[axis] = (_setpoint(controller, target, sched.t0) if arm_reference == "step"
                      else ReferenceSpec(kind="min_jerk", target=target, t0=sched.t0, duration=arm_time))
    return Scenario(name=f"lab-{controller}", description="thesis ch. 4 protocol run", model="mobile_manipulator",
                    controller=_controller(controller, gains), reference=refs,
                    timing={"duration": length, "control": "discrete", "rate_hz": 25.0})


def run_protocol(arm: KatanaDriver, base: PioneerDriver, read_frame: Callable[[], Frame | None], *,
                 repeats: int = 7, controllers: Sequence[str] = ("ctp_decoupled", "pd"),
                 before_run: Callable[[int, str], None] | None = None, detector: RedDetector | None = None,
                 mount: Sequence[float] = (0.15, 0.0, 0.35), duration: float | None = None,
                 config: LoopConfig | None = None, limits: SafetyLimits | None = None, arm_reference: str = "step",
                 base_reference: str = "waypoints", gains: dict[str, dict[str, tuple[float, float]]] | None = None,
                 true_pose: Callable[[], tuple[float, float, float]] | None = None,
                 log: Callable[[str], None] = print) -> LabReport:
    """Run the protocol; ``before_run(repeat, controller)`` puts the robot at its start (operator or emulator).
    ``true_pose``: the base's (x, y, heading) as a camera sees it in the run's frame (emulators); each run then
    records where it truly ended beside where its odometry says (``camera_final_xy``).

    ``config`` defaults to :data:`~sim.plants.robot_loop.THESIS_LOOP` (the robots' own speed and
    acceleration profiles); references as :func:`lab_scenario`."""
    config = config or THESIS_LOOP
    detector = detector or RedDetector()
    runs: list[RunResult] = []
    rates: list[float] = []
    backend: RobotLoop | None = None
    for rep in range(repeats):
        for ctrl in controllers:
            if before_run is not None:
                before_run(rep, ctrl)
            det = measure(read_frame, detector)
            if isinstance(det, TargetLost):
                runs.append(RunResult(ctrl, rep, "target_lost", message=det.reason))
                log(f"run {rep + 1} {ctrl}: target lost ({det.reason}); skipped")
                continue
            goal = base_goal(det, mount)
            scenario = lab_scenario(goal, ctrl, duration, arm_reference=arm_reference, base_reference=base_reference,
                                    gains=gains)
            if backend is None:
                backend = RobotLoop(scenario, arm=arm, base=base, config=config, limits=limits, holder="lab-protocol")
                backend.connect()
            else:
                backend.load(scenario)
            trace = backend.run()
            metrics = trace.metrics()["axes"] if trace.t.size else {}  # a fault before the first sample leaves none
            stats = backend.loop_stats()
            if trace.t.size and stats["rate_hz"] > 0.0:
                rates.append(stats["rate_hz"])
            status = "finished" if backend.status == "finished" else backend.status
            msg = backend.fault.message if backend.fault else ""
            if not metrics and status == "finished":
                status = "no_samples"
            goal_d = {"object_xy": goal.object_xy, "distance": goal.distance, "bearing_deg": math.degrees(det.bearing),
                      "goal_xy": goal.position, "heading_deg": math.degrees(goal.heading), "path_length": goal.path_length,
                      "final_xy": trace.base_xy[-1].tolist() if trace.t.size else None,
                      "final_heading_deg": math.degrees(trace.position[-1, 1]) if trace.t.size else None}
            if true_pose is not None:
                x, y, heading = true_pose()
                goal_d.update({"camera_final_xy": [x, y], "camera_final_heading_deg": math.degrees(heading)})
            runs.append(RunResult(ctrl, rep, status, metrics, goal_d, msg, trace))
            itae = (", ".join(f"{a} {metrics[a]['itae']:.3f}" for a in (*ARM_AXES, *BASE_AXES) if a in metrics)
                    if metrics else "no samples")
            log(f"run {rep + 1} {CONTROLLER_LABELS.get(ctrl, ctrl)}: {status} at {stats['rate_hz']:.1f} Hz; ITAE "
                + itae + (f"; {msg}" if msg else ""))
            if backend.fault is not None and backend.fault.kind != "joint_limit":
                log("stopping the protocol: the robots faulted")
                backend.lock.release(backend.holder)
                return LabReport(runs, tuple(controllers), _loop_summary(rates))
    if backend is not None:
        backend.lock.release(backend.holder)
    return LabReport(runs, tuple(controllers), _loop_summary(rates))


def _loop_summary(rates: list[float]) -> dict[str, Any]:
    """Loop rates of the runs that produced samples; the mean is None when none did."""
    return {"rates_hz": rates, "mean_rate_hz": statistics.fmean(rates) if rates else None}


def rate_from_times(times: Sequence[float] | np.ndarray) -> dict[str, Any] | None:
    """What a loop achieved, from the times (s) its periods started: rate (Hz) = periods / span, and the
    shortest, median and longest period (s). None with fewer than two times."""
    t = np.asarray(times, dtype=float)
    if t.size < 2 or t[-1] <= t[0]:
        return None
    d = np.diff(t)
    return {"rate_hz": float((t.size - 1) / (t[-1] - t[0])), "period_min_s": float(d.min()),
            "period_median_s": float(np.median(d)), "period_max_s": float(d.max()), "periods": int(d.size)}


def measured_rates(report: LabReport) -> dict[str, Any]:
    """The rates achieved, measured on the (simulated) clock: the host loop's, from every finished run's
    sample timestamps (pooled periods), and, when the emulator recorded them, the Katana's: the arrival
    of motor 1's targets (``C`` requests) and its firmware's control ticks."""
    out: dict[str, Any] = {}
    loops = [rate_from_times(r.trace.t) for r in report.runs if r.trace is not None and r.trace.t.size > 1]
    loops = [x for x in loops if x is not None]
    if loops:
        out["host_loop"] = {"rate_hz": statistics.fmean(x["rate_hz"] for x in loops),
                            "period_min_s": min(x["period_min_s"] for x in loops),
                            "period_median_s": statistics.median(x["period_median_s"] for x in loops),
                            "period_max_s": max(x["period_max_s"] for x in loops), "runs": len(loops)}
    for key in ("katana_targets", "katana_firmware"):
        series = [x for x in (rate_from_times(ts) for ts in report.loop.get(f"{key}_times", [])) if x is not None]
        if series:
            out[key] = {"rate_hz": statistics.fmean(x["rate_hz"] for x in series),
                        "period_min_s": min(x["period_min_s"] for x in series),
                        "period_max_s": max(x["period_max_s"] for x in series), "runs": len(series)}
    return out


def _rate_text(rates: dict[str, Any]) -> str:
    parts = []
    names = {"host_loop": "control loop (sample timestamps)", "katana_targets": "Katana targets received (motor 1's C)",
             "katana_firmware": "Katana firmware ticks"}
    for key, name in names.items():
        x = rates.get(key)
        if x:
            parts.append(f"{name} {x['rate_hz']:.2f} Hz (periods {1e3 * x['period_min_s']:.1f}-"
                         f"{1e3 * x['period_max_s']:.1f} ms)")
    return "; ".join(parts)


def _fmt(x: float | None, digits: int = 3) -> str:
    return "N.E." if x is None else f"{x:.{digits}f}"


def tables_markdown(report: LabReport) -> str:
    """Tables 4.1 and 4.2, ours beside the thesis's."""
    ctp, pd = "ctp_decoupled", "pd"
    n = max((report.average(c, "waist")["runs"] for c in report.controllers), default=0)
    lines = [f"# Chapter-4 protocol: {n} run(s) per controller", ""]
    lines += ["## Table 4.1: arm (ITAE rad·s, settling time s)", "",
              "| joint | ITAE CTP | ITAE PD | thesis ITAE CTP | thesis ITAE PD | t CTP | t PD | thesis t CTP | thesis t PD |",
              "|---|---|---|---|---|---|---|---|---|"]
    for axis, name in zip(ARM_AXES, ("waist", "shoulder", "elbow"), strict=True):
        a, b, th = report.average(ctp, axis), report.average(pd, axis), THESIS_TABLE_4_1[axis]
        lines.append(f"| {name} | {_fmt(a['itae'])} | {_fmt(b['itae'])} | {th[0]:.2f} | {th[1]:.2f} | "
                     f"{_fmt(a['settling_time'], 2)} | {_fmt(b['settling_time'], 2)} | {th[2]:.2f} | {th[3]:.2f} |")
    lines += ["", "## Table 4.2: base (ITAE m·s / rad·s, settling time s)", "",
              "| axis | ITAE CTP | ITAE PD | thesis ITAE CTP | thesis ITAE PD | t CTP | t PD | thesis t CTP | thesis t PD |",
              "|---|---|---|---|---|---|---|---|---|"]
    for axis, name in zip(BASE_AXES, ("linear", "angular"), strict=True):
        a, b, th = report.average(ctp, axis), report.average(pd, axis), THESIS_TABLE_4_2[axis]
        lines.append(f"| {name} | {_fmt(a['itae'])} | {_fmt(b['itae'])} | {th[0]:.2f} | {th[1]:.2f} | "
                     f"{_fmt(a['settling_time'], 2)} | {_fmt(b['settling_time'], 2)} | {th[2]:.2f} | {th[3]:.2f} |")
    extra = [c for c in report.controllers if c not in (ctp, pd)]
    for c in extra:
        lines += ["", f"## {CONTROLLER_LABELS.get(c, c)} (no thesis value: future work 5.1)", "",
                  "| axis | ITAE | settling time |", "|---|---|---|"]
        for axis in (*ARM_AXES, *BASE_AXES):
            a = report.average(c, axis)
            lines.append(f"| {axis} | {_fmt(a['itae'])} | {_fmt(a['settling_time'], 2)} |")
    lost = [r for r in report.runs if r.status != "finished"]
    rate_text = _rate_text(measured_rates(report)) or "n/a (no run produced samples)"
    servo = report.loop.get("arm_servo")
    lines += ["", f"Settling: 2 % band of each axis's reference change (final-value settling), averaged over the runs "
              f"that settled. Rates measured on the run's clock (configured {report.loop.get('target_rate_hz', 25.0):g} Hz): "
              f"{rate_text}." + (f" Emulated Katana servo: {servo}." if servo else "")]
    seen = [r for r in report.runs if r.goal and r.goal.get("camera_final_xy") and r.goal.get("final_xy")]
    if seen:
        gap = statistics.fmean(math.dist(r.goal["camera_final_xy"], r.goal["final_xy"]) for r in seen if r.goal)
        turn = statistics.fmean(abs(r.goal["camera_final_heading_deg"] - r.goal["final_heading_deg"])
                                for r in seen if r.goal)
        lines.append(f"Odometry against the camera's true pose at the end of a run: {gap:.3f} m and {turn:.2f} deg apart "
                     f"(mean of {len(seen)} runs).")
    if lost:
        lines.append(f"Runs not finished: {', '.join(f'{r.controller} #{r.repeat + 1} ({r.status})' for r in lost)}.")
    return "\n".join(lines) + "\n"


def write_report(report: LabReport, out: str | Path) -> Path:
    """lab_protocol.md, lab_protocol.json, itae_<axis>.png, run1_<controller>.png; returns the .md path."""
    from experiments.figures import trace_figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "lab_protocol.json").write_text(json.dumps(report.as_dict(), indent=2))
    md = out / "lab_protocol.md"
    md.write_text(tables_markdown(report))
    _itae_figure(report, out / "itae_average.png")
    for c in report.controllers:
        first = next((r for r in report.runs if r.controller == c and r.trace is not None), None)
        if first is not None and first.trace is not None:
            trace_figure(first.trace, out / f"run1_{c}.png", title=f"first run, {CONTROLLER_LABELS.get(c, c)}")
    return md


def _itae_figure(report: LabReport, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = (*ARM_AXES, *BASE_AXES)
    fig, axs = plt.subplots(1, len(axes), figsize=(3.2 * len(axes), 3.2))
    for k, axis in enumerate(axes):
        for c in report.controllers:
            traces = [r.trace for r in report.runs if r.controller == c and r.trace is not None and r.status == "finished"]
            if not traces:
                continue
            t = traces[0].t
            curves = [np.interp(t, tr.t, tr.running_itae()[:, tr.axis(axis)]) for tr in traces]
            axs[k].plot(t, np.mean(curves, axis=0), label=CONTROLLER_LABELS.get(c, c))
        axs[k].set_title(axis)
        axs[k].set_xlabel("t [s]")
        axs[k].grid(alpha=0.3)
    axs[0].set_ylabel("mean running ITAE")
    if axs[0].get_lines():
        axs[0].legend(fontsize=8)
    else:  # no run finished: say so on the figure instead of an empty legend
        axs[0].text(0.5, 0.5, "no finished run", transform=axs[0].transAxes, ha="center", va="center")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_emulated(*, repeats: int = 7, controllers: Sequence[str] = ("ctp_decoupled", "pd"),
                 object_xyz: Sequence[float] = (4.0, 1.2, 0.3), duration: float | None = None,
                 base_baud: int = 9600, switch_baud: int | None = 38400, seed: int = 0,
                 limits: SafetyLimits | None = None, simulated_time: bool = True, config: LoopConfig | None = None,
                 arm_reference: str = "step", base_reference: str = "waypoints",
                 gains: dict[str, dict[str, tuple[float, float]]] | None = None, base_model: str = "no_slip",
                 arm_servo: str = "profile", firmware: dict[str, float] | None = None,
                 log: Callable[[str], None] = print) -> LabReport:
    """The protocol against both emulators over pty at their real baud rates (Katana 57600,
    Pioneer 9600 switched to ``switch_baud``), moved by the project's dynamics; a synthetic
    camera renders the red ball at ``object_xyz`` (m, world) from the robot's true pose.

    ``simulated_time`` (default): the emulators run in this process on ``sim://`` links and
    everything (loop, watchdog, drivers, wire, physics) on one :class:`~robot.hardware.clock.SimClock`:
    the same runs, deterministic whatever the machine does (a host's scheduling stall cannot
    trip the watchdog). False: the emulators in a child process over pty, in real time.
    ``config``, ``arm_reference``, ``base_reference``, ``gains``: as :func:`run_protocol`. ``base_model``:
    the emulated base's dynamics, ``no_slip`` or ``slip`` (the skid-steer whose wheels slide sideways:
    the Pioneer still reports its wheel odometry, the camera sees the true pose). ``arm_servo``: the emulated
    Katana's servo, ``profile`` (a stiff PD on its trapezoidal setpoint) or ``firmware`` (its own position
    controller as the KNI configuration sets it, :mod:`robot.hardware.firmware`); ``firmware``: factors on
    the firmware's estimated constants (e.g. ``{"position_scale": 2.0}``; simulated time only)."""
    import sys

    from robot.hardware.clock import SimClock
    from robot.hardware.motion_sim import EmulatedRobots, EmulatorProcess

    opts = {"repeats": repeats, "controllers": controllers, "object_xyz": object_xyz, "duration": duration,
            "base_baud": base_baud, "switch_baud": switch_baud, "seed": seed, "limits": limits, "log": log,
            "config": config, "arm_reference": arm_reference, "base_reference": base_reference, "gains": gains}
    if simulated_time:
        clock = SimClock()  # this thread takes part until the runs end
        try:
            from robot.hardware.firmware import load_firmware_params

            fw = load_firmware_params().scaled(**(firmware or {}))
            with EmulatedRobots(arm=ARM_START, base_baud=base_baud, transport="sim", clock=clock,
                                base_model=base_model, arm_servo=arm_servo, firmware=fw) as robots:
                def pose() -> tuple[float, float, float]:
                    s = robots.plant.base_state
                    return (s.x, s.y, s.theta)

                return _protocol_on_emulators(robots, pose, clock.sleep, **opts)  # type: ignore[arg-type]
        finally:
            clock.detach()
    import time

    previous = sys.getswitchinterval()
    sys.setswitchinterval(0.001)  # drivers and the loop share this interpreter: switch often
    try:
        if firmware:
            raise ValueError("firmware: factors on the firmware's constants need simulated_time")
        with EmulatorProcess(arm=ARM_START, base_baud=base_baud, base_model=base_model, arm_servo=arm_servo) as process:
            return _protocol_on_emulators(process, lambda: process.state()["pose"], time.sleep, **opts)  # type: ignore[arg-type]
    finally:
        sys.setswitchinterval(previous)


def _protocol_on_emulators(emu: Any, pose: Callable[[], Any], sleep: Callable[[float], None], *, repeats: int,
                           controllers: Sequence[str], object_xyz: Sequence[float], duration: float | None,
                           base_baud: int, switch_baud: int | None, seed: int, limits: SafetyLimits | None,
                           log: Callable[[str], None], config: LoopConfig | None, arm_reference: str,
                           base_reference: str, gains: dict[str, dict[str, tuple[float, float]]] | None) -> LabReport:
    """The protocol on running emulators: ``pose()`` is the base's true (x, y, heading) for the
    synthetic camera, ``sleep`` waits in the emulators' time."""
    from robot.hardware.connect import open_drivers
    from robot.vision import RedSphere, SyntheticCamera

    arm, base = open_drivers(emu.arm_url, emu.base_url, base_baud=base_baud, switch_baud=switch_baud)
    assert arm is not None and base is not None
    camera = SyntheticCamera(target=RedSphere(center=tuple(object_xyz)), seed=seed)  # type: ignore[arg-type]

    def read() -> Frame:
        return camera.render(pose())

    targets: list[list[float]] = []
    ticks: list[list[float]] = []

    def harvest() -> None:
        """Motor 1's target arrivals and the firmware's ticks since the last call (in-process emulators only)."""
        katana, plant = getattr(emu, "arm", None), getattr(emu, "plant", None)
        if katana is None or plant is None or not hasattr(katana, "requests"):
            return
        with katana._lock:
            got = [t for t, c in katana.requests if c[:2] == b"C\x01"]
            katana.requests.clear()
        with plant.lock:
            fw = list(plant.ticks)
            plant.ticks.clear()
        if len(got) > 1:
            targets.append(got)
        if len(fw) > 1:
            ticks.append(fw)

    def place(rep: int, ctrl: str) -> None:
        harvest()
        emu.place(ARM_START)
        sleep(0.35)  # a fresh SIP after the teleport
        harvest()  # the runs' own commands only

    try:
        report = run_protocol(arm, base, read, repeats=repeats, controllers=controllers, before_run=place,
                              mount=camera.mount, duration=duration, limits=limits, config=config,
                              arm_reference=arm_reference, base_reference=base_reference, gains=gains,
                              true_pose=pose, log=log)
        harvest()
        plant = getattr(emu, "plant", None)
        report.loop.update({"katana_targets_times": targets, "katana_firmware_times": ticks,
                            "arm_servo": getattr(plant, "arm_servo", None),
                            "target_rate_hz": (config or THESIS_LOOP).rate_hz})
        return report
    finally:
        arm.close()
        base.close()


def run_hardware(arm_port: str, base_port: str, camera: str, *, repeats: int = 7,
                 controllers: Sequence[str] = ("ctp_decoupled", "pd"), duration: float | None = None,
                 base_baud: int = 9600, switch_baud: int | None = 38400, confirm: bool = True,
                 log: Callable[[str], None] = print) -> LabReport:
    """The protocol on the real robots: before each run the arm moves to ARM_START and, with
    ``confirm``, the operator puts the base at the start and presses Enter."""
    from robot.hardware.connect import open_drivers
    from robot.vision import CaptureSource

    source = CaptureSource(camera)
    arm, base = open_drivers(arm_port, base_port, base_baud=base_baud, switch_baud=switch_baud)
    assert arm is not None and base is not None

    def place(rep: int, ctrl: str) -> None:
        arm.move_joints(ARM_START, timeout=30.0)
        if confirm:
            input(f"run {rep + 1} ({CONTROLLER_LABELS.get(ctrl, ctrl)}): put the base at the start, facing the "
                  "object, then press Enter ")

    try:
        return run_protocol(arm, base, source.read, repeats=repeats, controllers=controllers, before_run=place,
                            duration=duration, log=log)
    finally:
        source.close()
        arm.close()
        base.close()


# ----- tables 4.1/4.2 against the thesis, and the tested cause of every gap -------------------------------

GAP = 3.0
"""a cell whose ITAE ratio (ours / thesis) lies outside [1/GAP, GAP] needs a tested cause"""

THESIS_RUN_LENGTH = 20.6
"""s: the thesis's longest mean settling time (17.6 s, waist CTP) plus 3 s, for the run-length hypothesis"""


@dataclass(frozen=True)
class Hypothesis:
    """A candidate cause of a gap to the thesis, tested by running the protocol with it applied.

    ``run``: :func:`run_emulated` overrides (a new set of runs); None: recomputed from the default
    runs' traces (``time_origin`` s: ITAE with t counted from there; NaN: from each cell's settling
    time minus the thesis's)."""

    name: str
    description: str
    run: dict[str, Any] | None = None
    time_origin: float | None = None
    cells: str = "all"
    """The class of cells where the reading is meaningful: ``all``, ``arm`` or ``base`` (every cell of it,
    both controllers); the reading is judged on that whole class (:mod:`experiments.gap_hypotheses`)."""

    def applies(self, axis: str) -> bool:
        """True when ``axis``'s cells belong to this reading's class."""
        return self.cells == "all" or (axis in ARM_AXES) == (self.cells == "arm")


HYPOTHESES: tuple[Hypothesis, ...] = (
    Hypothesis("servo profile off", "the robots' own profiles raised to the ROS driver's limits (Katana 180 counts/10 ms, "
               "2 counts/(10 ms)^2; Pioneer 1 m/s^2, 300 deg/s^2), so the controllers, not the servos, shape the motion",
               run={"config": LoopConfig()}),
    Hypothesis("arm reference min-jerk", "the arm on a planned min-jerk move over the base's turn and drive instead of "
               "the set-point (step for PD, exponential for CTP)", run={"arm_reference": "min_jerk"}, cells="arm"),
    Hypothesis("base reference set-point", "the base on the camera's goal at once (step for PD, exponential for CTP) "
               "instead of the turn-drive-turn waypoints", run={"base_reference": "step"}, cells="base"),
    Hypothesis("run length", f"each run {THESIS_RUN_LENGTH} s long (the thesis's longest settling time + 3 s)",
               run={"duration": THESIS_RUN_LENGTH}),
    Hypothesis("gains units", "the thesis's gains as printed (PD tuned in simulation, N*m/rad and N*m*s/rad; CTP "
               "tables 3.1/3.2) taken as the loop's gains (PD: 1/s and -; CTP: 1/s^2 and 1/s)",
               run={"gains": {"pd": thesis_values.GAINS["pd"], "ctp": thesis_values.GAINS["ctp"]}}),
    Hypothesis("wheel slip", "the base as the skid-steer it is (base_model slip: the wheels slide sideways under "
               "Coulomb friction, mu and slip speed from the parameter file), its servo turning against the four "
               "wheels' friction moment; the odometry the controllers read still integrates the wheel speeds, so "
               "the sliding shows in the lag of the turn, not in a heading the odometry misses",
               run={"base_model": "slip"}, cells="base"),
    Hypothesis("time origin at the motion start", "ITAE with t counted from the references' start (0.5 s), "
               "not from the run's start", time_origin=0.5),
    Hypothesis("time origin from the thesis's settling time", "t counted from (thesis's settling time - ours) before "
               "the run's start, the offset that makes the settling times agree: does the same offset close the ITAE?",
               time_origin=math.nan),
)


def _thesis(axis: str, controller: str) -> tuple[float, float]:
    """(ITAE, settling s) of one cell of tables 4.1/4.2."""
    row = {**THESIS_TABLE_4_1, **THESIS_TABLE_4_2}[axis]
    return (row[0], row[2]) if controller != "pd" else (row[1], row[3])


def _ratio(ours: float | None, thesis: float) -> float | None:
    return None if ours is None or thesis == 0.0 else ours / thesis


def itae_from(t: np.ndarray, error: np.ndarray, origin: float) -> float:
    """ITAE of one axis (``error`` (N,) over run times ``t`` (N,), s) with t counted from ``origin``
    (s; negative: before the run's start); samples before the origin dropped."""
    from sim.metrics import itae_increment

    keep = t >= max(origin, 0.0)
    return float(itae_increment(t[keep] - origin, error[keep][:, None])[0])


def _shifted_itae(report: LabReport, controller: str, axis: str, origin: float) -> float | None:
    """Mean :func:`itae_from` over the finished runs that kept their trace (None if none did)."""
    values = [itae_from(r.trace.t, r.trace.error[:, r.trace.axis(axis)], origin) for r in report.runs
              if r.controller == controller and r.status == "finished" and r.trace is not None]
    return statistics.fmean(values) if values else None


def run_hypotheses(*, repeats: int = 1, controllers: Sequence[str] = ("ctp_decoupled", "pd"),
                   hypotheses: Sequence[Hypothesis] = HYPOTHESES, log: Callable[[str], None] = print,
                   **emulated: Any) -> dict[str, LabReport]:
    """The protocol on the emulators once per hypothesis that needs runs (``emulated``: :func:`run_emulated` options)."""
    out: dict[str, LabReport] = {}
    for h in hypotheses:
        if h.run is None:
            continue
        log(f"hypothesis {h.name!r}: {h.description}")
        out[h.name] = run_emulated(**{"repeats": repeats, "controllers": controllers, "log": log, **emulated, **h.run})
    return out


def _reading_value(report: LabReport, variants: dict[str, LabReport], h: Hypothesis, ctrl: str, axis: str,
                   settling: float | None, thesis_settling: float) -> tuple[bool, float | None]:
    """(tested, mean ITAE) of one cell with reading ``h`` applied; not tested when its runs are missing."""
    if h.time_origin is not None:
        origin = h.time_origin
        if math.isnan(origin):  # from the settling times: ours + offset = the thesis's
            if settling is None:  # no settling time of ours: the reading does not apply to the cell
                return False, None
            origin = settling - thesis_settling
        value = _shifted_itae(report, ctrl, axis, origin)
        return value is not None, value
    if h.name in variants:
        return True, variants[h.name].average(ctrl, axis)["itae"]
    return False, None


def chapter4_summary(report: LabReport, variants: dict[str, LabReport] | None = None,
                     hypotheses: Sequence[Hypothesis] = HYPOTHESES) -> dict[str, Any]:
    """Tables 4.1/4.2 beside the thesis's, a ratio in every cell, every reading applied to every cell of its
    class and judged on that class (:func:`experiments.gap_hypotheses.judge`), and each cell's status.

    ``variants``: the reports of :func:`run_hypotheses` by hypothesis name (missing: not run, not judged)."""
    from experiments import gap_hypotheses as gh

    variants = variants or {}
    cells: list[dict[str, Any]] = []
    tables: dict[str, dict[str, Any]] = {"4.1": {}, "4.2": {}}
    for axis in (*ARM_AXES, *BASE_AXES):
        table = "4.1" if axis in ARM_AXES else "4.2"
        row: dict[str, Any] = {}
        for ctrl in ("ctp_decoupled", "pd"):
            if ctrl not in report.controllers:
                continue
            avg = report.average(ctrl, axis)
            thesis_itae, thesis_settling = _thesis(axis, ctrl)
            ratio = _ratio(avg["itae"], thesis_itae)
            cell: dict[str, Any] = {
                "id": f"chapter4/{axis}/{ctrl}", "axis": axis, "controller": ctrl, "itae": avg["itae"],
                "thesis_itae": thesis_itae, "ratio": ratio,
                "settling_s": avg["settling_time"], "thesis_settling_s": thesis_settling,
                "settling_ratio": _ratio(avg["settling_time"], thesis_settling),
                "runs": avg["runs"], "settled": avg["settled"], "hypotheses": [], "explained_ratio": None}
            row[ctrl] = cell
            cells.append(cell)
        if "ctp_decoupled" in row and "pd" in row:
            a, b = row["pd"]["itae"], row["ctp_decoupled"]["itae"]
            row["pd_over_ctp"] = None if a is None or not b else a / b
            row["thesis_pd_over_ctp"] = row["pd"]["thesis_itae"] / row["ctp_decoupled"]["thesis_itae"]
        tables[table][axis] = row
    judged = []
    for h in hypotheses:
        members = [c for c in cells if h.applies(c["axis"])]
        after: dict[str, float | None] = {}
        for c in members:
            tested, value = _reading_value(report, variants, h, c["controller"], c["axis"], c["settling_s"],
                                           c["thesis_settling_s"])
            if tested:
                after[c["id"]] = _ratio(value, c["thesis_itae"])
        if not after:
            continue  # not run: not judged
        reading = gh.Reading(h.name, h.description, f"chapter 4, {h.cells} cells", lambda _k: True,
                             "trace" if h.time_origin is not None else "run")
        judged.append(gh.judge(reading, {c["id"]: c["ratio"] for c in members}, after))
    for c in cells:
        c["hypotheses"] = [{"name": j["name"], "ratio": j["ratios"][c["id"]], "class_passed": j["passed"]}
                           for j in judged if c["id"] in j["ratios"]]
        c["status"], name, c["explained_ratio"] = gh.cell_status(c["id"], c["ratio"], judged)
        if name is not None:
            c["hypothesis"] = name
        c["explanation"] = _status_words(c)
    return {"tables": tables, "cells": cells, "gap_factor": GAP, "criterion": gh.CRITERION,
            "hypotheses": [{k: v for k, v in j.items() if k != "ratios"} for j in judged],
            "status_counts": gh.status_counts([c["status"] for c in cells]),
            "loop": {"arm_servo": report.loop.get("arm_servo"), "measured_rates": measured_rates(report)}}


def _status_words(cell: dict[str, Any]) -> str:
    r = cell["ratio"]
    shown = "no finished run" if r is None else f"ratio {r:.3g}"
    if cell["status"] == "reproduced":
        return f"within {GAP:g}x of the thesis ({shown})"
    if cell["status"] == "explained":
        return f"explained by '{cell['hypothesis']}' (passed its class): {shown} -> {cell['explained_ratio']:.3g}"
    return f"not reproduced ({shown}): no reading that passed its class brings it within {GAP:g}x"


def lab_protocol_results(*, repeats: int = 7, hypothesis_repeats: int = 1, log: Callable[[str], None] = print,
                         hypotheses: Sequence[Hypothesis] = HYPOTHESES, **emulated: Any) -> dict[str, Any]:
    """The protocol on the emulators (simulated clock), the readings (``hypotheses``), and
    :func:`chapter4_summary` (JSON-able; ``report`` holds the default runs' :meth:`LabReport.as_dict`)."""
    report = run_emulated(repeats=repeats, log=log, **emulated)
    variants = run_hypotheses(repeats=hypothesis_repeats, log=log, hypotheses=hypotheses, **emulated)
    return {**chapter4_summary(report, variants, hypotheses), "report": report.as_dict()}


def _g(x: float | None, digits: int = 3) -> str:
    return "N.E." if x is None else f"{x:.{digits}g}"


def summary_markdown(summary: dict[str, Any]) -> str:
    """Tables 4.1/4.2 (ours, thesis, ratio per cell; PD/CTP per axis) and the causes of the gaps."""
    lines: list[str] = []
    heads = {"4.1": "Table 4.1: arm (ITAE rad·s, settling time s)", "4.2": "Table 4.2: base (ITAE m·s / rad·s, settling time s)"}
    for table, rows in summary["tables"].items():
        lines += [f"## {heads[table]}, ours / thesis = ratio", "",
                  "| axis | ITAE CTP | ITAE PD | PD/CTP | t CTP | t PD |", "|---|---|---|---|---|---|"]
        for axis, row in rows.items():
            c, p = row.get("ctp_decoupled"), row.get("pd")

            def itae(x: dict[str, Any] | None) -> str:
                return "-" if x is None else f"{_g(x['itae'])} / {x['thesis_itae']:.3g} = {_g(x['ratio'], 2)}"

            def settle(x: dict[str, Any] | None) -> str:
                return "-" if x is None else f"{_g(x['settling_s'])} / {x['thesis_settling_s']:.3g} = {_g(x['settling_ratio'], 2)}"

            ratio = f"{_g(row.get('pd_over_ctp'))} / {_g(row.get('thesis_pd_over_ctp'))}"
            lines.append(f"| {axis} | {itae(c)} | {itae(p)} | {ratio} | {settle(c)} | {settle(p)} |")
        lines.append("")
    from experiments.gap_hypotheses import readings_table

    lines += ["## Readings, each judged on its whole class", "", *readings_table(summary["hypotheses"]), ""]
    lines += ["## Status of every cell", ""]
    for cell in summary["cells"]:
        tried = ", ".join(f"{h['name']} {_g(h['ratio'], 2)}" for h in cell["hypotheses"])
        lines.append(f"- {cell['axis']} {CONTROLLER_LABELS.get(cell['controller'], cell['controller'])}: "
                     f"**{cell['status']}**, {cell['explanation']}" + (f" (readings: {tried})" if tried else ""))
    lines += ["", "Readings: " + "; ".join(f"**{h['name']}** ({h['class']}): {h['description']}"
                                          for h in summary["hypotheses"]), ""]
    loop = summary.get("loop") or {}
    if loop.get("measured_rates"):
        lines += [f"Rates measured on the run's clock: {_rate_text(loop['measured_rates'])}"
                  + (f"; emulated Katana servo: {loop['arm_servo']}" if loop.get("arm_servo") else "") + ".", ""]
    return "\n".join(lines)


def write_summary(summary: dict[str, Any], out: str | Path) -> Path:
    """chapter4.json (the summary) and chapter4.md (:func:`summary_markdown`) in ``out``; returns the .md path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "chapter4.json").write_text(json.dumps(summary, indent=2))
    md = out / "chapter4.md"
    md.write_text(summary_markdown(summary))
    return md

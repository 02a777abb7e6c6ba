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
first run of each controller (:mod:`experiments.lab_protocol_report`);
:func:`experiments.lab_protocol_gaps.chapter4_summary` adds the ratio of every cell and the tested cause of
every gap over 3x. This module runs the protocol; those two read its runs.

Settling times are averaged over the runs that settled ("N.E." if none did;
the count is given).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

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

"""``mmlab lab-protocol``: the thesis's chapter-4 runs to the camera goal, on the emulators or the robots."""

from __future__ import annotations

import argparse

from app.cli.errors import EXIT_FAILED, UserError
from app.cli.inputs import comma_floats


def cmd_lab_protocol(args: argparse.Namespace) -> int:
    from experiments.lab_protocol import run_emulated, run_hardware
    from experiments.lab_protocol_gaps import chapter4_summary, run_hypotheses, write_summary
    from experiments.lab_protocol_report import write_report

    if args.repeats < 1:
        raise UserError("--repeats must be at least 1")
    if args.duration is not None and args.duration < 3.0:
        raise UserError("--duration must be at least 3 s")
    controllers = ("ctp_decoupled", "pd", "ctp_wholebody") if args.wholebody else ("ctp_decoupled", "pd")
    if args.hypothesis_repeats < 0:
        raise UserError("--hypothesis-repeats must be 0 or more")
    if args.base_model not in ("no_slip", "slip"):
        raise UserError(f"--base-model: 'no_slip' or 'slip', not {args.base_model!r}")
    if args.arm_servo not in ("profile", "firmware"):
        raise UserError(f"--arm-servo: 'profile' or 'firmware', not {args.arm_servo!r}")
    if args.arm_servo != "profile" and args.hardware != "emulated":
        raise UserError("--arm-servo: only with --hardware emulated (the real Katana runs its own firmware)")
    variants: dict = {}  # hypothesis name -> its runs
    if args.simulated_time and args.real_time:
        raise UserError("--simulated-time and --real-time: choose one")
    if args.simulated_time and args.hardware != "emulated":
        raise UserError("--simulated-time: only with --hardware emulated (the real robots run in real time)")
    if args.hardware == "emulated":
        obj = comma_floats(args.object, 3, "--object")
        from robot.hardware.safety import SafetyLimits

        if args.watchdog_periods < 1:
            raise UserError("--watchdog-periods must be at least 1")
        report = run_emulated(repeats=args.repeats, controllers=controllers, object_xyz=obj, duration=args.duration,
                              switch_baud=args.switch_baud or None, limits=SafetyLimits(late_periods=args.watchdog_periods),
                              simulated_time=not args.real_time, base_model=args.base_model, arm_servo=args.arm_servo)
        if args.hypothesis_repeats:
            variants = run_hypotheses(repeats=args.hypothesis_repeats, controllers=controllers, object_xyz=obj,
                                      duration=args.duration, switch_baud=args.switch_baud or None,
                                      simulated_time=not args.real_time, base_model=args.base_model,
                                      limits=SafetyLimits(late_periods=args.watchdog_periods), arm_servo=args.arm_servo)
    else:
        if args.base_model != "no_slip":
            raise UserError("--base-model: only with --hardware emulated (the real base slips as it does)")
        ports = args.hardware.split(",")
        if len(ports) != 2 or not all(ports):
            raise UserError("--hardware: 'emulated' or ARM_PORT,BASE_PORT")
        if args.camera == "synthetic":
            raise UserError("--camera: the real robots need a camera (device index, URL or video file)")
        report = run_hardware(ports[0], ports[1], args.camera, repeats=args.repeats, controllers=controllers,
                              duration=args.duration, base_baud=args.base_baud, switch_baud=args.switch_baud or None,
                              confirm=not args.yes)
    path = write_report(report, args.out)
    print(path.read_text())
    print(write_summary(chapter4_summary(report, variants), args.out).read_text())
    print(f"wrote {args.out}/lab_protocol.md, lab_protocol.json, chapter4.md, chapter4.json, itae_average.png, run1_*.png")
    return 0 if all(r.status == "finished" for r in report.runs) else EXIT_FAILED

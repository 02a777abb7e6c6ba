"""``mmlab run``, ``validate``, ``export``, ``crosscheck``, ``schema`` and ``scenarios``: one scenario run, the
model's verification tests, the robot for other tools and the scenario format."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from app.cli.errors import EXIT_FAILED, UserError
from app.cli.inputs import load_scenario


def cmd_run(args: argparse.Namespace) -> int:
    from experiments.figures import base_path_figure, trace_figure
    from sim.simulation import run_scenario

    scenario = load_scenario(args.scenario)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    trace = run_scenario(scenario)
    metrics = trace.metrics()
    trace.to_csv(out / "trace.csv")
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (out / "scenario.yaml").write_text(scenario.dump_yaml())
    trace_figure(trace, out / "figure.png")
    written = ["trace.csv", "metrics.json", "scenario.yaml", "figure.png"]
    if "base_linear" in trace.axes:
        base_path_figure(trace, out / "base_path.png")
        written.append("base_path.png")
    print(f"{scenario.name}: {trace.status}" + (f" at t = {trace.t_fail:.6g} s" if trace.t_fail is not None else ""))
    _print_metrics(metrics)
    print(f"wrote {out}/" + ", ".join(written))
    return 0 if trace.status == "finished" else EXIT_FAILED


def _print_metrics(metrics: dict) -> None:
    from sim.metrics import format_settling

    print(f"{'axis':<14}{'ITAE':>12}{'IAE':>12}{'ISE':>12}{'t_s final [s]':>15}{'t_s track [s]':>15}{'overshoot %':>13}")
    for axis, m in metrics["axes"].items():
        over = "-" if m["overshoot_percent"] is None else f"{m['overshoot_percent']:.2f}"
        print(f"{axis:<14}{m['itae']:>12.4e}{m['iae']:>12.4e}{m['ise']:>12.4e}{format_settling(m['settling_time']):>15}"
              f"{format_settling(m.get('tracking_settling_time')):>15}{over:>13}")
    print("t_s final: |q - r_final| within 2 % of the change from then on; t_s track: |r(t) - q(t)| within 2 %.")


def cmd_validate(args: argparse.Namespace) -> int:
    from experiments.figures import trace_figure
    from experiments.validation import VALIDATION_TESTS, get_test, run_test

    try:
        tests = [get_test(n) for n in args.only] if args.only else list(VALIDATION_TESTS)
    except KeyError as exc:
        raise UserError(str(exc).strip("'\"")) from None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = []
    width = max(len(t.title) for t in tests) + 2
    print(f"{'test':<22}{'what it checks':<{width}}{'result':<8}key numbers")
    for test in tests:
        res = run_test(test)
        report.append(res.as_dict())
        trace_figure(res.trace, out / f"{test.name}.png", title=f"{test.name}: {test.title}")
        key = ", ".join(f"{k}={v:.4g}" for k, v in list(res.numbers.items())[:3])
        print(f"{test.name:<22}{test.title:<{width}}{'PASS' if res.passed else 'FAIL':<8}{key}")
        for c in res.checks:
            if not c.passed:
                print(f"    failed: {c.what}: {c.value:.6g} (expected {c.kind} {c.expected:.6g} ± {c.tolerance:.3g})")
    (out / "validation.json").write_text(json.dumps(report, indent=2))
    failed = sum(not r["passed"] for r in report)
    print(f"{len(report) - failed} passed, {failed} failed   (report: {out}/validation.json, figures: {out}/*.png)")
    return 0 if failed == 0 else EXIT_FAILED


def cmd_export(args: argparse.Namespace) -> int:
    from robot.description import build_mjcf, build_urdf, export_urdf

    if args.simulator_model and args.format != "urdf":
        raise UserError("--simulator-model: only with --format urdf (the simulator's own model is a URDF)")
    if args.format == "mjcf":
        text, what = build_mjcf(variant=args.variant), "joint ranges, force ranges, damping, armature"
    elif args.simulator_model:
        text, what = build_urdf(variant=args.variant), "the simulator's own model: thesis's thin rods"
    else:
        text, what = export_urdf(variant=args.variant), "limits, damping, transmissions, collisions, wheels, ros2_control"
    try:
        Path(args.out).write_text(text)
    except OSError as exc:
        raise UserError(f"--out {args.out}: {exc.strerror or exc}") from None
    print(f"wrote {args.out} ({args.format}, {args.variant}: {what})")
    return 0


def cmd_crosscheck(args: argparse.Namespace) -> int:
    from experiments.crosscheck_mujoco import report

    try:
        text, ok = report(args.only or None, engine=args.engine)
    except ImportError as exc:
        raise UserError(str(exc)) from None
    print(text)
    return 0 if ok else EXIT_FAILED


def cmd_schema(args: argparse.Namespace) -> int:
    from sim.scenario import scenario_json_schema

    text = json.dumps(scenario_json_schema(), indent=2)
    if args.out:
        Path(args.out).write_text(text)
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    import textwrap

    from experiments.shipped_scenarios import load_named, scenario_names

    for name in scenario_names():
        lines = textwrap.wrap(" ".join(load_named(name).description.split()), 76) or [""]
        print(f"{name:<24}{lines[0]}")
        for line in lines[1:]:
            print(f"{'':<24}{line}")
    return 0

"""``mmlab``: the command line. Every error reaches the user as one readable line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

EXIT_FAILED = 1
EXIT_USAGE = 2


class UserError(Exception):
    """A problem the user can fix (bad file, bad field); printed without a traceback."""


def _load_scenario(ref: str):
    from pydantic import ValidationError

    from experiments.library import load_named, scenario_names
    from sim.scenario import Scenario, describe_validation_error

    path = Path(ref)
    try:
        if path.exists():
            return Scenario.load(path)
        if ref in scenario_names():
            return load_named(ref)
    except ValidationError as exc:
        raise UserError(f"{ref}: {describe_validation_error(exc)}") from None
    except (ValueError, OSError) as exc:
        raise UserError(f"{ref}: {exc}") from None
    raise UserError(f"{ref}: no such file, and not a shipped scenario ({', '.join(scenario_names())})")


def cmd_run(args: argparse.Namespace) -> int:
    from experiments.figures import base_path_figure, trace_figure
    from sim.simulation import run_scenario

    scenario = _load_scenario(args.scenario)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    trace = run_scenario(scenario)
    metrics = trace.metrics()
    trace.to_csv(out / "trace.csv")
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (out / "scenario.yaml").write_text(scenario.dump_yaml())
    trace_figure(trace, out / "figure.png")
    if "base_linear" in trace.axes:
        base_path_figure(trace, out / "base_path.png")
    print(f"{scenario.name}: {trace.status}" + (f" at t = {trace.t_fail:.6g} s" if trace.t_fail is not None else ""))
    _print_metrics(metrics)
    print(f"wrote {out}/trace.csv, metrics.json, figure.png")
    return 0 if trace.status == "finished" else EXIT_FAILED


def _print_metrics(metrics: dict) -> None:
    from sim.metrics import format_settling

    print(f"{'axis':<14}{'ITAE':>12}{'IAE':>12}{'ISE':>12}{'settling [s]':>14}{'overshoot %':>13}")
    for axis, m in metrics["axes"].items():
        over = "-" if m["overshoot_percent"] is None else f"{m['overshoot_percent']:.2f}"
        print(f"{axis:<14}{m['itae']:>12.4e}{m['iae']:>12.4e}{m['ise']:>12.4e}{format_settling(m['settling_time']):>14}{over:>13}")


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
    print(f"{'test':<22}{'':<36}{'result':>8}   key numbers")
    for test in tests:
        res = run_test(test)
        report.append(res.as_dict())
        trace_figure(res.trace, out / f"{test.name}.png", title=f"{test.name}: {test.title}")
        key = ", ".join(f"{k}={v:.4g}" for k, v in list(res.numbers.items())[:3])
        print(f"{test.name:<22}{test.title:<36}{'PASS' if res.passed else 'FAIL':>8}   {key}")
        for c in res.checks:
            if not c.passed:
                print(f"    failed: {c.what}: {c.value:.6g} (expected {c.kind} {c.expected:.6g} ± {c.tolerance:.3g})")
    (out / "validation.json").write_text(json.dumps(report, indent=2))
    failed = sum(not r["passed"] for r in report)
    print(f"{len(report) - failed} passed, {failed} failed   (report: {out}/validation.json, figures: {out}/*.png)")
    return 0 if failed == 0 else EXIT_FAILED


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
    from experiments.library import load_named, scenario_names

    for name in scenario_names():
        print(f"{name:<24}{load_named(name).description[:90]}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from experiments.benchmark import run_benchmark

    result = run_benchmark(toolbox_seconds=args.toolbox_seconds, repeats=args.repeats)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"whole-body CTP, full robot, 1 kHz, noise, metrics: {result['realtime_factor_wholebody_ctp']:8.1f} x real time")
    print(f"PD, arm alone, 1 kHz, noise, metrics:              {result['realtime_factor_arm_pd']:8.1f} x real time")
    if result["speedup_vs_roboticstoolbox"] is None:
        print(f"Robotics Toolbox comparison: {result.get('roboticstoolbox')}")
    else:
        print(f"vs Robotics Toolbox (arm PD, ideal sensors): {result['speedup_vs_roboticstoolbox']:8.1f} x faster "
              f"(toolbox {result['realtime_factor_roboticstoolbox_arm_pd_ideal']:.2f} x real time, "
              f"final states differ by {result['max_state_difference_vs_roboticstoolbox']:.2e})")
    return 0


def cmd_serve(args: argparse.Namespace) -> int:
    import logging

    import uvicorn

    from app.server import Settings, create_app

    try:
        settings = Settings.from_env(host=args.host, port=args.port, viser_port=args.viser_port, data_dir=args.data)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s:     %(name)s: %(message)s")
    print(f"mmlab: REST API on http://{settings.host}:{settings.port} (docs at /docs); data in {settings.data_dir}")
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, workers=1, reload=False,
                log_level=args.log_level)
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from experiments.reproduce import run_reproduction, write_report

    out = Path(args.out)
    bar = tqdm(total=32, desc="reproduce", unit="run", disable=args.quiet)

    def step(label: str) -> None:
        bar.set_postfix_str(label)
        bar.update(1)

    report, traces = run_reproduction(progress=step)
    bar.close()
    path = write_report(report, traces, out)
    print(path.read_text())
    if report.failures:
        print(f"{len(report.failures)} cell(s) where CTP does not beat PD although the thesis says it does", file=sys.stderr)
        return EXIT_FAILED
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mmlab", description="Mobile manipulator control lab")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run a scenario (file or shipped name) and write trace, metrics and figure")
    p.add_argument("scenario")
    p.add_argument("--out", default="out/run", help="output folder (default: out/run)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("validate", help="run the thesis's nine model verification tests")
    p.add_argument("--out", default="out/validation", help="output folder (default: out/validation)")
    p.add_argument("--only", nargs="*", help="run only these tests")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("reproduce", help="reproduce tables 3.5/3.6, the model-error and coupling studies")
    p.add_argument("--out", default="report", help="output folder (default: report)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("schema", help="print the Scenario JSON schema")
    p.add_argument("--out", help="write to this file instead")
    p.set_defaults(func=cmd_schema)

    p = sub.add_parser("scenarios", help="list the shipped scenarios")
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("bench", help="real-time factors and the Robotics Toolbox ratio")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--toolbox-seconds", type=float, default=2.0, help="simulated seconds for the toolbox run")
    p.add_argument("--repeats", type=int, default=5)
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("serve", help="serve the REST API and the browser console (one process, two ports)")
    p.add_argument("--host", help="interface for both (default 127.0.0.1; env MMLAB_HOST)")
    p.add_argument("--port", type=int, help="REST API port (default 8000; env MMLAB_PORT)")
    p.add_argument("--viser-port", type=int, help="console port (default 8080, 0 = any; env MMLAB_VISER_PORT)")
    p.add_argument("--data", help="data folder for runs.db (default ./data; env MMLAB_DATA_DIR)")
    p.add_argument("--log-level", default="info", choices=("critical", "error", "warning", "info", "debug"))
    p.set_defaults(func=cmd_serve)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if args.debug:
            raise
        print(f"error: {type(exc).__name__}: {exc} (run with --debug for details)", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())

"""``mmlab``: the command line. Every error reaches the user as one readable line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from experiments.store_errors import StoreError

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


def cmd_tune(args: argparse.Namespace) -> int:
    from pydantic import ValidationError
    from tqdm import tqdm

    from experiments.tuning import NOISE_COUNTS, TUNING_AXES, TuningSpec, describe_spec_error, tune_axis, tuning_benchmark, write_outputs

    if args.bench:
        r = tuning_benchmark(points=args.bench_points)
        if args.json:
            print(json.dumps(r))
            return 0
        print(f"{r['runs']} closed-loop runs ({args.bench_points} x {args.bench_points} grid, {r['axis']}, {r['controller'].upper()}), "
              f"{r['duration_s']:g} s each at {r['rate_hz']:g} Hz, {r['threads']} threads:")
        print(f"wall {r['wall_s']:.2f} s, CPU {r['cpu_s']:.2f} s, {r['runs_per_s']:.0f} runs/s, "
              f"{r['simulated_s_per_wall_s']:.0f} simulated s per wall s; best Kp = {r['best_kp']:.6g}, "
              f"Kd = {r['best_kd']:.6g}, ITAE = {r['best_itae']:.4e}")
        return 0
    noise = args.noise_counts if args.noise_counts is not None else (NOISE_COUNTS if args.noise else 0)
    axes = list(TUNING_AXES) if "all" in args.axis else args.axis
    specs = []
    for axis in axes:
        fields = {"axis": axis, "controller": args.controller, "kp_min": args.kp_min, "kp_max": args.kp_max,
                  "kd_min": args.kd_min, "kd_max": args.kd_max, "kp_points": args.points, "kd_points": args.points,
                  "rounds": args.rounds, "zoom": args.zoom, "duration": args.duration, "rate_hz": args.rate,
                  "noise_counts": noise, "seed": args.seed}
        try:
            specs.append(TuningSpec.model_validate(fields))
        except ValidationError as exc:
            raise UserError(describe_spec_error(exc)) from None
    if args.compare:
        from experiments.optimize import compare_methods, format_comparison

        bar = tqdm(desc="compare", unit="step", leave=False)

        def step(msg: str) -> None:
            bar.set_description(msg)
            bar.update(1)

        s0 = specs[0]
        rows = compare_methods(axes, args.controller, points=args.points, rounds=args.rounds, kp_max=s0.kp_max,
                               kd_max=s0.kd_max, duration=args.duration, noise_counts=noise, cma_evals=args.cma_evals,
                               coupled=not args.no_coupled, coupled_evals=args.coupled_evals, on_step=step)
        bar.close()
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "compare.json").write_text(json.dumps(rows, indent=2))
        print(format_comparison(rows))
        print(f"(ITAE in rad*s, base_linear in m*s; negative % = lower ITAE than the grid; wrote {out}/compare.json)")
        return 0
    from experiments.executors import make_executor
    from experiments.sweep_store import SweepStore

    out = Path(args.out)
    try:
        executor = make_executor(args.scheduler, args.workers, "inline" if args.inline else "processes")
    except ValueError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        raise UserError(f"scheduler: cannot reach {args.scheduler}: {exc}") from None
    store = SweepStore(args.db or out / "sweeps.db")
    summary = {}
    try:
        for spec in specs:
            bars: list = []

            def on_round(r: int, n: int, spec: TuningSpec = spec, bars: list = bars) -> None:
                if bars:
                    bars.pop().close()
                bars.append(tqdm(total=n, desc=f"{spec.axis} {spec.controller} round {r + 1}/{spec.rounds}", unit="run", leave=False))

            def on_points(n: int, bars: list = bars) -> None:
                bars[-1].update(n)

            res = tune_axis(spec, executor, store, chunk_size=args.chunk, on_round=on_round, on_points=on_points)
            for b in bars:
                b.close()
            write_outputs(res, out, store)
            summary[spec.axis] = res.summary()
            edge = f"  (on the edge: {', '.join(res.at_edge)}; widen the range)" if res.at_edge else ""
            print(f"{spec.axis:<14}Kp = {res.best_kp:<12.6g}Kd = {res.best_kd:<12.6g}ITAE = {res.best_itae:.4e}   "
                  f"[{res.computed} run, {res.reused} from {store.path}; {res.wall_s:.1f} s wall, {res.cpu_s:.1f} s CPU]{edge}")
    finally:
        executor.close()
        store.close()
    stem = f"{args.controller}" + (f"_noise{noise}" if noise else "")
    (out / f"best_gains_{stem}.json").write_text(json.dumps({a: {"kp": v["kp"], "kd": v["kd"], "itae": v["itae"]}
                                                             for a, v in summary.items()}, indent=2))
    print(f"wrote {out}/best_gains_{stem}.json, best_*.json, points_*.csv, heatmap_*.png")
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
    settings.open_store().close()  # a locked, full or unwritable data folder: one line, not a start-up traceback
    print(f"mmlab: REST API on http://{settings.host}:{settings.port} (docs at /docs); data in {settings.data_dir}")
    app = create_app(settings, hardware=args.hardware) if getattr(args, "hardware", None) else create_app(settings)
    uvicorn.run(app, host=settings.host, port=settings.port, workers=1, reload=False,
                log_level=args.log_level, timeout_graceful_shutdown=settings.shutdown_timeout)
    return 0


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        values = ()
    if len(values) != n:
        raise UserError(f"{what}: give {n} comma-separated numbers, got {text!r}")
    return values


def cmd_lab_protocol(args: argparse.Namespace) -> int:
    from experiments.lab_protocol import run_emulated, run_hardware, write_report

    if args.repeats < 1:
        raise UserError("--repeats must be at least 1")
    if args.duration is not None and args.duration < 3.0:
        raise UserError("--duration must be at least 3 s")
    controllers = ("ctp_decoupled", "pd", "ctp_wholebody") if args.wholebody else ("ctp_decoupled", "pd")
    if args.simulated_time and args.hardware != "emulated":
        raise UserError("--simulated-time: only with --hardware emulated (the real robots run in real time)")
    if args.hardware == "emulated":
        obj = _floats(args.object, 3, "--object")
        from robot.hardware.safety import SafetyLimits

        if args.watchdog_periods < 1:
            raise UserError("--watchdog-periods must be at least 1")
        report = run_emulated(repeats=args.repeats, controllers=controllers, object_xyz=obj, duration=args.duration,
                              switch_baud=args.switch_baud or None, limits=SafetyLimits(late_periods=args.watchdog_periods),
                              simulated_time=args.simulated_time)
    else:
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
    print(f"wrote {args.out}/lab_protocol.md, lab_protocol.json, itae_average.png, run1_*.png")
    return 0 if all(r.status == "finished" for r in report.runs) else EXIT_FAILED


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

    p = sub.add_parser("tune", help="grid-tune (Kp, Kd) per axis by ITAE (thesis ch. 3); --bench, --compare")
    p.add_argument("--axis", nargs="+", default=["all"],
                   choices=("all", "waist", "shoulder", "elbow", "base_angular", "base_linear"))
    p.add_argument("--controller", choices=("pd", "ctp"), default="pd")
    p.add_argument("--noise", action="store_true", help="encoder noise of 3 counts (thesis 3.4)")
    p.add_argument("--noise-counts", type=int, help="encoder noise in counts (overrides --noise)")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument("--kp-min", type=float, default=0.0)
    p.add_argument("--kp-max", type=float, default=10_000.0)
    p.add_argument("--kd-min", type=float, default=0.0)
    p.add_argument("--kd-max", type=float, default=10_000.0)
    p.add_argument("--points", type=int, default=50, help="grid points per gain and round (default 50)")
    p.add_argument("--rounds", type=int, default=3, help="first grid + narrowed grids (default 3)")
    p.add_argument("--zoom", type=float, default=2.0, help="next window half-width in cells of the current grid")
    p.add_argument("--duration", type=float, default=20.0, help="run length (s)")
    p.add_argument("--rate", type=float, default=1000.0, help="integration/output rate (Hz)")
    p.add_argument("--out", default="out/tune", help="output folder (default: out/tune)")
    p.add_argument("--db", help="SQLite file of sweeps (default: OUT/sweeps.db); a rerun resumes")
    p.add_argument("--scheduler", help="Dask scheduler address tcp://host:port (default: local processes)")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    p.add_argument("--inline", action="store_true", help="run in this process instead of worker processes")
    p.add_argument("--chunk", type=int, default=256, help="candidates per task")
    p.add_argument("--bench", action="store_true", help="time a grid of closed-loop runs (default 100 x 100, shoulder PD)")
    p.add_argument("--bench-points", type=int, default=100)
    p.add_argument("--json", action="store_true", help="--bench: print one JSON object")
    p.add_argument("--compare", action="store_true", help="grid vs CMA-ES vs LQR table")
    p.add_argument("--cma-evals", type=int, default=3000, help="--compare: CMA-ES evaluations (locked axes)")
    p.add_argument("--coupled-evals", type=int, default=200, help="--compare: CMA-ES evaluations on the coupled robot")
    p.add_argument("--no-coupled", action="store_true", help="--compare: skip the coupled-robot rows")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("serve", help="serve the REST API and the browser console (one process, two ports)")
    p.add_argument("--host", help="interface for both (default 127.0.0.1; env MMLAB_HOST)")
    p.add_argument("--port", type=int, help="REST API port (default 8000; env MMLAB_PORT)")
    p.add_argument("--viser-port", type=int, help="console port (default 8080, 0 = any; env MMLAB_VISER_PORT)")
    p.add_argument("--data", help="data folder for runs.db (default ./data; env MMLAB_DATA_DIR)")
    p.add_argument("--log-level", default="info", choices=("critical", "error", "warning", "info", "debug"))
    p.add_argument("--hardware", help="'emulated' (both emulators over pty) or ARM_PORT,BASE_PORT: "
                   "the /hardware endpoints drive the robots")
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("lab-protocol", help="thesis ch. 4: N runs to the camera goal with CTP and PD (tables 4.1/4.2)")
    p.add_argument("--repeats", type=int, default=7, help="runs per controller (default 7, as the thesis)")
    p.add_argument("--hardware", default="emulated", help="'emulated' (default) or ARM_PORT,BASE_PORT")
    p.add_argument("--out", default="out/lab_protocol", help="output folder (default: out/lab_protocol)")
    p.add_argument("--duration", type=float, help="seconds per run (motion shortened to fit; default: as planned + 3 s)")
    p.add_argument("--camera", default="synthetic", help="'synthetic' (emulated only), a device index, URL or video file")
    p.add_argument("--object", default="4.0,1.2,0.3", help="emulated: red ball centre x,y,z in m (default 4.0,1.2,0.3)")
    p.add_argument("--base-baud", type=int, default=9600, help="Pioneer power-on baud (default 9600)")
    p.add_argument("--switch-baud", type=int, default=38400, help="switch the Pioneer to this baud (0 = stay)")
    p.add_argument("--wholebody", action="store_true", help="also run whole-body CTP (thesis future work 5.1)")
    p.add_argument("--watchdog-periods", type=int, default=5,
                   help="emulated: stop when the loop is this many periods late (default 5, as on the robots)")
    p.add_argument("--yes", action="store_true", help="real robots: do not wait for Enter before each run")
    p.add_argument("--simulated-time", action="store_true",
                   help="emulated: run the emulators in this process on a simulated clock (deterministic, no real-time limits)")
    p.set_defaults(func=cmd_lab_protocol)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except StoreError as exc:  # a run or sweep store locked by another connection, or full
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILED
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

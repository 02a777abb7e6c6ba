"""``mmlab``: the command line. Every error reaches the user as one readable line."""

from __future__ import annotations

import argparse
import json
import sys
import time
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

    from experiments.library import load_named, scenario_names

    for name in scenario_names():
        lines = textwrap.wrap(" ".join(load_named(name).description.split()), 76) or [""]
        print(f"{name:<24}{lines[0]}")
        for line in lines[1:]:
            print(f"{'':<24}{line}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from experiments.benchmark import run_benchmark

    if not 0.0 < args.peer_seconds <= 3600.0:  # also refuses nan
        raise UserError(f"--peer-seconds: must be positive and at most 3600, got {args.peer_seconds:g}")
    result = run_benchmark(toolbox_seconds=args.toolbox_seconds, repeats=args.repeats, peers=not args.no_peers,
                           peer_seconds=args.peer_seconds)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"whole-body CTP, full robot, 1 kHz, noise, metrics: {result['realtime_factor_wholebody_ctp']:8.1f} x real time")
    print(f"  the same on the slipping base (base_model slip):  {result['realtime_factor_wholebody_ctp_slip']:8.1f} x real time")
    print(f"  ... with spinning wheels (base.slip_longitudinal): "
          f"{result['realtime_factor_wholebody_ctp_slip_longitudinal']:7.1f} x real time")
    print(f"PD, arm alone, 1 kHz, noise, metrics:              {result['realtime_factor_arm_pd']:8.1f} x real time")
    print(f"custom law (the whole-body CTP by hand), same run:  {result['realtime_factor_custom_ctp']:8.1f} x real time "
          f"({result['custom_ctp_vs_builtin']:.2f} x the built-in CTP per CPU second; a new law compiles in "
          f"{result['custom_law_compile_s']:.2f} s)")
    if result["speedup_vs_roboticstoolbox"] is None:
        print(f"Robotics Toolbox comparison: {result.get('roboticstoolbox')}")
    else:
        print(f"vs Robotics Toolbox (arm PD, ideal sensors): {result['speedup_vs_roboticstoolbox']:8.1f} x faster "
              f"(toolbox {result['realtime_factor_roboticstoolbox_arm_pd_ideal']:.2f} x real time, "
              f"final states differ by {result['max_state_difference_vs_roboticstoolbox']:.2e})")
    print(f"per CPU second of this process: whole-body CTP {result['cpu_realtime_factor_wholebody_ctp']:.1f} x, slipping "
          f"base {result['cpu_realtime_factor_wholebody_ctp_slip']:.1f} x, arm PD {result['cpu_realtime_factor_arm_pd']:.1f} x")
    if "peers" in result:
        from experiments.peer_bench import peer_lines

        print("\n".join(peer_lines(result["peers"])))
    print(f"machine baseline (fixed compiled workload, same run): {1e3 * result['machine_baseline_s']:.1f} ms")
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

    from app.server import Settings, create_app, uvicorn_config

    try:
        settings = Settings.from_env(host=args.host, port=args.port, viser_port=args.viser_port, data_dir=args.data)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s:     %(name)s: %(message)s")
    settings.open_store().close()  # a locked, full or unwritable data folder: one line, not a start-up traceback
    _compile_simulator()
    base = f"http://{settings.host}:{settings.port}"
    print(f"mmlab: REST API on {base} (docs at /docs); data in {settings.data_dir}")
    print(f"mmlab: instructor's class view on {base}/class/view (it asks for the instructor token)")
    app = create_app(settings, hardware=args.hardware) if getattr(args, "hardware", None) else create_app(settings)
    uvicorn.Server(uvicorn_config(app, settings, log_level=args.log_level)).run()
    return 0


def _compile_simulator() -> None:
    """Every simulation entry point compiled before the first request (a first start compiles for
    about two minutes; later starts load numba's disk cache in a few seconds)."""
    from sim.warmup import compile_kernel

    print("mmlab: loading the compiled simulator (the first start on a machine compiles it: a few minutes)", flush=True)
    started = time.perf_counter()
    compile_kernel()
    print(f"mmlab: simulator ready in {time.perf_counter() - started:.0f} s", flush=True)


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        values = ()
    if len(values) != n:
        raise UserError(f"{what}: give {n} comma-separated numbers, got {text!r}")
    return values


def cmd_lab_protocol(args: argparse.Namespace) -> int:
    from experiments.lab_protocol import chapter4_summary, run_emulated, run_hardware, run_hypotheses, write_report, write_summary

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
        obj = _floats(args.object, 3, "--object")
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


def cmd_reproduce(args: argparse.Namespace) -> int:
    import time

    from tqdm import tqdm

    from experiments.reproduce import check_reading_names, progress_steps, run_reproduction
    from experiments.reproduce_report import write_report

    try:
        check_reading_names(args.reading)
    except ValueError as exc:
        raise UserError(f"--{exc}") from None
    out = Path(args.out)
    bar = tqdm(total=progress_steps(args.quick), desc="reproduce", unit="run", disable=args.quiet)

    def step(label: str) -> None:
        bar.set_postfix_str(label)
        bar.update(1)

    start = time.perf_counter()
    report, traces = run_reproduction(progress=step, quick=args.quick, use_cache=not args.retune, readings=args.reading)
    bar.close()
    path = write_report(report, traces, out)
    print(path.read_text())
    print(f"wrote {out}/report.md, report.json, tables_3_5_3_6.csv and figures in {time.perf_counter() - start:.0f} s")
    for verdict in report.verdicts():
        print(f"verdict: {verdict}")
    if report.physics_failures:
        for failure in report.physics_failures:
            print(f"physics check failed: {failure}", file=sys.stderr)
        return EXIT_FAILED
    return 0


# ----- identification and robustness ------------------------------------------------------


def _overrides_file(ref: str | None, what: str) -> dict | None:
    """A params overlay YAML (dotted keys), ``default`` for the params file as is, or None."""
    import yaml

    if ref is None:
        return None
    if ref == "default":
        return {}
    try:
        data = yaml.safe_load(Path(ref).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise UserError(f"{what}: cannot read {ref}: {exc}") from None
    if not isinstance(data, dict):
        raise UserError(f"{what}: {ref} must hold a mapping of dotted parameter keys")
    return data


def cmd_identify(args: argparse.Namespace) -> int:
    from experiments.identification import identify_logs
    from experiments.identification.logs import LogError
    from experiments.identification.report import write_outputs

    try:
        res = identify_logs(args.logs, prior_overrides=_overrides_file(args.prior, "--prior"),
                            truth_overrides=_overrides_file(args.truth, "--truth"), coulomb=args.coulomb,
                            cutoff_hz=args.cutoff, torques_applied=not args.robot_log, com=args.com)
    except LogError as exc:
        raise UserError(str(exc)) from None
    except KeyError as exc:
        raise UserError(str(exc.args[0])) from None
    except ValueError as exc:
        raise UserError(str(exc)) from None
    written = write_outputs(res, args.out)
    print(f"{'parameter':<22}{'identified':>14}{'std. error':>12}{'truth':>10}{'error %':>10}")
    for e in res.estimates():
        d = e.as_dict()
        val = "not identifiable" if e.value is None else f"{e.value:.6g}"
        se = "" if e.std_error is None else f"{e.std_error:.2g}"
        truth = "" if e.truth is None else f"{e.truth:.5g}"
        rel = "" if d["relative_error"] is None else f"{100 * d['relative_error']:+.3f}"
        print(f"{e.name:<22}{val:>14}{se:>12}{truth:>10}{rel:>10}")
    if res.arm is not None:
        print(f"arm regressor condition number {res.arm.condition_physical:.4g} ({res.arm.rows} rows)")
    failed = [c for c in res.diagnostics() if not c.passed]
    if failed:
        print(f"diagnostics: {len(failed)} of {len(res.diagnostics())} checks failed (report.md lists them): "
              "do not use the overlay as a model")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def cmd_excitation(args: argparse.Namespace) -> int:
    import yaml

    from experiments.identification.excitation import excitation_scenario, optimise_excitation

    try:
        exc = optimise_excitation(harmonics=args.harmonics, period=args.period, seed=args.seed)
    except ValueError as err:
        raise UserError(str(err)) from None
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(yaml.safe_dump(excitation_scenario(exc, duration=args.duration), sort_keys=False))
    print(f"condition number {exc.initial_condition:.4g} -> {exc.condition:.4g}; wrote {args.out}")
    return 0


def cmd_robustness(args: argparse.Namespace) -> int:
    from experiments.robustness import RobustnessSpec, robustness_bench, run_study

    if args.bench:
        r = robustness_bench(runs=args.bench_runs, scheduler=args.scheduler)
        if args.json:
            print(json.dumps(r))
        else:
            print(f"{r['runs']} whole-body CTP runs of {r['duration_s']:g} s at {r['rate_hz']:g} Hz: "
                  f"{r['seconds']:.1f} s wall ({r['runs_per_s']:.1f} runs/s, {r['threads']} threads); machine baseline "
                  f"(fixed compiled workload on as many threads) {1e3 * r['machine_baseline_s']:.1f} ms")
        return 0
    try:
        spec = RobustnessSpec(levels=tuple(args.levels), samples=args.samples, seed=args.seed,
                              identified=_overrides_file(args.identified, "--identified"))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    written = run_study(spec, args.out, scheduler=args.scheduler, progress=not args.quiet)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


def add_study_parsers(sub: argparse._SubParsersAction) -> None:
    """``identify``, ``excitation`` and ``robustness`` subcommands."""
    p = sub.add_parser("identify", help="identify the robot's parameters from logs (trace CSVs)",
                       description="Identify the robot's parameters from logs (trace CSVs).")
    p.add_argument("logs", nargs="+", help="trace CSVs (mmlab run / REST) or CSVs with t, positions and torques")
    p.add_argument("--out", default="out/identify", help="output folder (default: out/identify)")
    p.add_argument("--truth", help="the parameters a simulated log was made with: an overlay YAML or 'default'")
    p.add_argument("--prior", help="overlay YAML of the prior (geometry and fallback values)")
    p.add_argument("--coulomb", action="store_true", help="also identify Coulomb friction")
    p.add_argument("--com", action="store_true",
                   help="also identify where the shoulder's and elbow's COM lie along their links (slower)")
    p.add_argument("--cutoff", type=float, default=8.0, help="zero-phase low-pass cut-off (Hz, default 8)")
    p.add_argument("--robot-log", action="store_true",
                   help="logs of the real or emulated robots: their torque columns were never applied (ignored)")
    p.set_defaults(func=cmd_identify)

    p = sub.add_parser("excitation", help="optimise a Fourier excitation trajectory and write its scenario",
                       description="Optimise a Fourier excitation trajectory and write its scenario.")
    p.add_argument("--out", default="out/identify_arm_excitation.yaml", help="scenario file to write")
    p.add_argument("--harmonics", type=int, default=5, help="harmonics per joint (default 5)")
    p.add_argument("--period", type=float, default=10.0, help="base period (s)")
    p.add_argument("--duration", type=float, default=30.0, help="scenario length (s)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the optimiser's start")
    p.set_defaults(func=cmd_excitation)

    p = sub.add_parser("robustness", help="Monte-Carlo over model errors: PD vs decoupled vs whole-body CTP",
                       description="Monte-Carlo over model errors: PD vs decoupled vs whole-body CTP.")
    p.add_argument("--out", default="out/robustness", help="output folder (default: out/robustness)")
    p.add_argument("--levels", type=float, nargs="+", default=[5.0, 10.0, 20.0, 30.0], help="prior errors, +-%%")
    p.add_argument("--samples", type=int, default=500, help="samples per level (default 500)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the parameter samples")
    p.add_argument("--identified", help="overlay YAML of an identified model (default: identify it first)")
    p.add_argument("--scheduler", help="Dask scheduler address tcp://host:port (default: this process)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--bench", action="store_true", help="time whole-body CTP runs batched over samples")
    p.add_argument("--bench-runs", type=int, default=1000, help="--bench: number of runs (default 1000)")
    p.add_argument("--json", action="store_true", help="--bench: print one JSON object")
    p.set_defaults(func=cmd_robustness)


def package_version() -> str:
    """The installed package's version (its metadata), or a note that it is not installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mmlab")
    except PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mmlab", description="Mobile manipulator control lab")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    parser.add_argument("--version", action="version", version=f"mmlab {package_version()}",
                        help="print the installed package's version and exit")
    sub = parser.add_subparsers(dest="command", required=True)

    def command(name: str, help: str) -> argparse.ArgumentParser:
        """A subcommand whose --help page opens with what it does."""
        return sub.add_parser(name, help=help, description=help[0].upper() + help[1:] + ".")

    p = command("run", help="run a scenario (file or shipped name) and write trace, metrics and figure")
    p.add_argument("scenario", help="a scenario file (YAML or JSON) or the name of a shipped scenario "
                   "('mmlab scenarios' lists them)")
    p.add_argument("--out", default="out/run", help="output folder (default: out/run)")
    p.set_defaults(func=cmd_run)

    p = command("validate", help="run the thesis's nine model verification tests")
    p.add_argument("--out", default="out/validation", help="output folder (default: out/validation)")
    p.add_argument("--only", nargs="*", help="run only these tests")
    p.set_defaults(func=cmd_validate)

    p = command("reproduce", help="tables 3.5/3.6 under the thesis's and a fair protocol, every gap tested, "
                                  "the model-error and coupling studies")
    p.add_argument("--out", default="report", help="output folder (default: report)")
    p.add_argument("--quick", action="store_true",
                   help="coarse fair tuning of 6 s runs, no studies, no chapter-4 run (about a minute)")
    p.add_argument("--retune", action="store_true",
                   help="tune the fair protocol's gains again instead of reading experiments/fair_gains.json "
                        "(the retuned gains go to ~/.cache/mmlab or $MMLAB_CACHE_DIR)")
    p.add_argument("--reading", action="append", metavar="NAME",
                   help="apply only this declared reading (repeatable; default: every one, see docs/science.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_reproduce)

    p = command("export", help="write the robot as URDF or MJCF (MuJoCo) for other tools")
    p.add_argument("--format", required=True, choices=("urdf", "mjcf"), help="file format")
    p.add_argument("--variant", default="mobile_manipulator", choices=("arm", "mobile_manipulator", "base"),
                   help="which robot (default: mobile_manipulator)")
    p.add_argument("--simulator-model", action="store_true",
                   help="URDF: the simulator's own model instead (the thesis's ideal thin rods, which MuJoCo and Drake "
                   "refuse; no limits, damping, wheels or ros2_control)")
    p.add_argument("--interop", action="store_true", help=argparse.SUPPRESS)  # the default since the export carries it all
    p.add_argument("--out", required=True, help="file to write")
    p.set_defaults(func=cmd_export)

    p = command("crosscheck", help="the nine verification tests and a CTP run in another engine, side by side")
    p.add_argument("engine", choices=("mujoco", "drake"), help="the other engine (MuJoCo from the MJCF, Drake from the URDF)")
    p.add_argument("--only", nargs="*", help="run only these tests (and skip the closed-loop and drive-and-turn runs)")
    p.set_defaults(func=cmd_crosscheck)

    p = command("schema", help="print the Scenario JSON schema")
    p.add_argument("--out", help="write to this file instead")
    p.set_defaults(func=cmd_schema)

    p = command("scenarios", help="list the shipped scenarios")
    p.set_defaults(func=cmd_scenarios)

    p = command("bench", help="real-time factors, the Robotics Toolbox ratio and the MuJoCo and Drake peers")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--toolbox-seconds", type=float, default=2.0, help="simulated seconds for the toolbox run")
    p.add_argument("--repeats", type=int, default=5, help="timed repeats per figure (default 5)")
    p.add_argument("--no-peers", action="store_true", help="skip the MuJoCo and Drake runs (run when installed)")
    p.add_argument("--peer-seconds", type=float, default=20.0, help="simulated seconds of the peers' CTP arm run (default 20)")
    p.set_defaults(func=cmd_bench)

    p = command("tune", help="grid-tune (Kp, Kd) per axis by ITAE (thesis ch. 3); --bench, --compare")
    p.add_argument("--axis", nargs="+", default=["all"],
                   choices=("all", "waist", "shoulder", "elbow", "base_angular", "base_linear"),
                   help="axes to tune, one at a time (default all)")
    p.add_argument("--controller", choices=("pd", "ctp"), default="pd", help="controller whose gains are tuned (default pd)")
    p.add_argument("--noise", action="store_true", help="encoder noise of 3 counts (thesis 3.4)")
    p.add_argument("--noise-counts", type=int, help="encoder noise in counts (overrides --noise)")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument("--kp-min", type=float, default=0.0, help="lowest Kp of the first grid (default 0)")
    p.add_argument("--kp-max", type=float, default=10_000.0, help="highest Kp of the first grid (default 10000)")
    p.add_argument("--kd-min", type=float, default=0.0, help="lowest Kd of the first grid (default 0)")
    p.add_argument("--kd-max", type=float, default=10_000.0, help="highest Kd of the first grid (default 10000)")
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
    p.add_argument("--bench-points", type=int, default=100, help="--bench: grid points per gain (default 100)")
    p.add_argument("--json", action="store_true", help="--bench: print one JSON object")
    p.add_argument("--compare", action="store_true", help="grid vs CMA-ES vs LQR table")
    p.add_argument("--cma-evals", type=int, default=3000, help="--compare: CMA-ES evaluations (locked axes)")
    p.add_argument("--coupled-evals", type=int, default=200, help="--compare: CMA-ES evaluations on the coupled robot")
    p.add_argument("--no-coupled", action="store_true", help="--compare: skip the coupled-robot rows")
    p.set_defaults(func=cmd_tune)

    p = command("serve", help="serve the REST API and the browser console (two ports; the console in a process "
                "of its own, in this one on the robots)")
    p.add_argument("--host", help="interface for both (default 127.0.0.1; env MMLAB_HOST)")
    p.add_argument("--port", type=int, help="REST API port (default 8000; env MMLAB_PORT)")
    p.add_argument("--viser-port", type=int, help="console port (default 8080, 0 = any; env MMLAB_VISER_PORT)")
    p.add_argument("--data", help="data folder for runs.db (default ./data; env MMLAB_DATA_DIR)")
    p.add_argument("--log-level", default="info", choices=("critical", "error", "warning", "info", "debug"),
                   help="server log level (default info)")
    p.add_argument("--hardware", help="'emulated' (both emulators over pty) or ARM_PORT,BASE_PORT: "
                   "the /hardware endpoints drive the robots")
    p.set_defaults(func=cmd_serve)

    p = command("lab-protocol", help="thesis ch. 4: N runs to the camera goal with CTP and PD (tables 4.1/4.2)")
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
                   help="emulated (the default there): the emulators in this process on a simulated clock "
                   "(deterministic; host stalls cannot trip the watchdog)")
    p.add_argument("--hypothesis-repeats", type=int, default=1,
                   help="emulated: runs per controller for each hypothesis tested on a gap over 3x (default 1; 0 = none)")
    p.add_argument("--real-time", action="store_true",
                   help="emulated: the emulators in a child process over pty, in real time")
    p.add_argument("--base-model", default="no_slip",
                   help="emulated: the base without side slip (default) or the slipping skid-steer (its odometry "
                   "still from the wheels, the camera on the true pose)")
    p.add_argument("--arm-servo", default="profile",
                   help="emulated: the Katana's servo, 'profile' (default: a stiff PD on its move profile) or 'firmware' "
                   "(its own position controller as the KNI configuration sets it; docs/chapter4.md)")
    p.set_defaults(func=cmd_lab_protocol)
    add_study_parsers(sub)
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

"""``mmlab reproduce``, ``identify``, ``excitation`` and ``robustness``: the thesis's tables, identification from
logs, its excitation trajectory and the Monte-Carlo over model errors."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from app.cli.errors import EXIT_FAILED, UserError
from app.cli.inputs import overrides_file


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


def cmd_identify(args: argparse.Namespace) -> int:
    from experiments.identification import identify_logs
    from experiments.identification.logs import LogError
    from experiments.identification.report import write_outputs

    try:
        res = identify_logs(args.logs, prior_overrides=overrides_file(args.prior, "--prior"),
                            truth_overrides=overrides_file(args.truth, "--truth"), coulomb=args.coulomb,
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
                              identified=overrides_file(args.identified, "--identified"))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    written = run_study(spec, args.out, scheduler=args.scheduler, progress=not args.quiet)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0

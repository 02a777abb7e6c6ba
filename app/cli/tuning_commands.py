"""``mmlab bench`` and ``mmlab tune``: the simulator's speed figures and the (Kp, Kd) grid tuning by ITAE."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from app.cli.errors import UserError

if TYPE_CHECKING:
    from experiments.tuning import TuningSpec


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
    budget = result["wholebody_ctp_step_budget_ns"]
    print(f"whole-body CTP per 1 ms step, CPU ns (parts by runs with each switched off): {budget['total']:.0f} = "
          f"plant rate (4 RK4 stages) {budget['plant_rate']:.0f} + control law {budget['control_law']:.0f} + sensor "
          f"{budget['sensor']:.0f} + reference {budget['reference']:.0f} + recording, loop, set-up and metrics "
          f"{budget['recording_and_rest']:.0f}")
    print(f"machine baseline (fixed compiled workload, same run): {1e3 * result['machine_baseline_s']:.1f} ms")
    return 0


def _print_tuning_bench(args: argparse.Namespace) -> int:
    """``tune --bench``: time a grid of closed-loop runs."""
    from experiments.tuning import tuning_benchmark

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


def _law_text(law: str | None) -> str | None:
    """``--law``: the text itself, or the file it names after ``@``; a file that cannot be read is a :class:`UserError`."""
    if law is None or not law.startswith("@"):
        return law
    try:
        return Path(law[1:]).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"--law: cannot read {law[1:]}: {exc.strerror if isinstance(exc, OSError) else exc}") from None


def _tuning_specs(args: argparse.Namespace, axes: list[str], noise: int) -> list[TuningSpec]:
    """One validated :class:`~experiments.tuning.TuningSpec` per axis; a bad field is a :class:`UserError`."""
    from pydantic import ValidationError

    from experiments.tuning import TuningSpec, describe_spec_error

    law = _law_text(args.law)
    specs = []
    for axis in axes:
        fields = {"axis": axis, "controller": args.controller, "kp_min": args.kp_min, "kp_max": args.kp_max,
                  "kd_min": args.kd_min, "kd_max": args.kd_max, "kp_points": args.points, "kd_points": args.points,
                  "rounds": args.rounds, "zoom": args.zoom, "duration": args.duration, "rate_hz": args.rate,
                  "noise_counts": noise, "seed": args.seed}
        if law is not None:  # a custom law runs in the discrete loop
            fields.update(law=law, control="discrete")
        try:
            specs.append(TuningSpec.model_validate(fields))
        except ValidationError as exc:
            raise UserError(describe_spec_error(exc)) from None
    return specs


def _compare_methods(args: argparse.Namespace, axes: list[str], specs: list[TuningSpec], noise: int) -> int:
    """``tune --compare``: the grid beside CMA-ES and LQR, written to ``OUT/compare.json``."""
    from tqdm import tqdm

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


def _tune_axes(args: argparse.Namespace, specs: list[TuningSpec], out: Path) -> dict[str, dict]:
    """Tune each spec's axis on the chosen executor, resuming from the sweep store; its summary per axis."""
    from tqdm import tqdm

    from experiments.executors import make_executor
    from experiments.sweep_store import SweepStore
    from experiments.tuning import tune_axis, write_outputs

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
    return summary


def cmd_tune(args: argparse.Namespace) -> int:
    """``mmlab tune``: the benchmark (``--bench``), the method comparison (``--compare``) or the grid tuning."""
    from experiments.tuning import NOISE_COUNTS, TUNING_AXES

    if args.bench:
        return _print_tuning_bench(args)
    noise = args.noise_counts if args.noise_counts is not None else (NOISE_COUNTS if args.noise else 0)
    axes = list(TUNING_AXES) if "all" in args.axis else args.axis
    specs = _tuning_specs(args, axes, noise)
    if args.compare:
        return _compare_methods(args, axes, specs, noise)
    out = Path(args.out)
    summary = _tune_axes(args, specs, out)
    stem = f"{args.controller}" + (f"_noise{noise}" if noise else "")
    (out / f"best_gains_{stem}.json").write_text(json.dumps({a: {"kp": v["kp"], "kd": v["kd"], "itae": v["itae"]}
                                                             for a, v in summary.items()}, indent=2))
    print(f"wrote {out}/best_gains_{stem}.json, best_*.json, points_*.csv, heatmap_*.png")
    return 0

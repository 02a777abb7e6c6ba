"""The command line's parser: every subcommand, its options and the function that runs it."""

from __future__ import annotations

import argparse
from functools import partial

from app.cli.lab_protocol_command import cmd_lab_protocol
from app.cli.model_commands import cmd_crosscheck, cmd_export, cmd_run, cmd_scenarios, cmd_schema, cmd_validate
from app.cli.serve_command import cmd_serve
from app.cli.study_commands import cmd_excitation, cmd_identify, cmd_reproduce, cmd_robustness
from app.cli.tuning_commands import cmd_bench, cmd_tune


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


def _command(sub: argparse._SubParsersAction, name: str, help: str) -> argparse.ArgumentParser:
    """A subcommand whose --help page opens with what it does."""
    return sub.add_parser(name, help=help, description=help[0].upper() + help[1:] + ".")


def _add_run_parsers(sub: argparse._SubParsersAction) -> None:
    """``run`` and ``validate``."""
    command = partial(_command, sub)
    p = command("run", help="run a scenario (file or shipped name) and write trace, metrics and figure")
    p.add_argument("scenario", help="a scenario file (YAML or JSON) or the name of a shipped scenario "
                   "('mmlab scenarios' lists them)")
    p.add_argument("--out", default="out/run", help="output folder (default: out/run)")
    p.set_defaults(func=cmd_run)

    p = command("validate", help="run the thesis's nine model verification tests")
    p.add_argument("--out", default="out/validation", help="output folder (default: out/validation)")
    p.add_argument("--only", nargs="*", help="run only these tests")
    p.set_defaults(func=cmd_validate)


def _add_model_parsers(sub: argparse._SubParsersAction) -> None:
    """``export``, ``crosscheck``, ``schema`` and ``scenarios``."""
    command = partial(_command, sub)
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



def _add_reproduce_parser(sub: argparse._SubParsersAction) -> None:
    """``reproduce``: the thesis's tables under its protocol and a fair one."""
    command = partial(_command, sub)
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



def _add_tuning_parsers(sub: argparse._SubParsersAction) -> None:
    """``bench`` and ``tune``."""
    command = partial(_command, sub)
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
    p.add_argument("--controller", choices=("pd", "ctp", "custom"), default="pd",
                   help="controller whose gains are tuned (default pd; custom: the law of --law)")
    p.add_argument("--law", help="custom: the control law's text, or @FILE (docs/custom_law.md); it must read kp or kd")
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



def _add_serve_parser(sub: argparse._SubParsersAction) -> None:
    """``serve``: the REST API and the console."""
    command = partial(_command, sub)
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



def _add_lab_protocol_parser(sub: argparse._SubParsersAction) -> None:
    """``lab-protocol``: the thesis's chapter 4."""
    command = partial(_command, sub)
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


def build_parser() -> argparse.ArgumentParser:
    """The ``mmlab`` parser: every subcommand, each with its ``func`` (the command that runs it)."""
    parser = argparse.ArgumentParser(prog="mmlab", description="Mobile manipulator control lab")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    parser.add_argument("--version", action="version", version=f"mmlab {package_version()}",
                        help="print the installed package's version and exit")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run_parsers(sub)
    _add_reproduce_parser(sub)
    _add_model_parsers(sub)
    _add_tuning_parsers(sub)
    _add_serve_parser(sub)
    _add_lab_protocol_parser(sub)
    add_study_parsers(sub)
    return parser

"""Planted bugs, each in a temporary copy of the tree, each run against the tests that should catch it.

    python bench/mutation_check.py            # every mutant (`make mutation`); a few minutes
    python bench/mutation_check.py --list     # the table
    python bench/mutation_check.py --only A1,M2

Each mutant replaces one exact piece of source text (it must occur exactly once in its file) in a
fresh copy of the tree, runs its tests there (``pytest -x``: the first failure is enough), and is
*caught* if they fail, *survived* if they pass. Prints one line per mutant and the figure
"N planted, N caught"; exits 1 if any survived (or a mutant no longer applies). The numba cache is
shared between mutants (the kernel's cache folder is keyed by its sources, so a kernel mutant
compiles its own); the tree's copy keeps one path and the files' times, so unchanged code hits it.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

# ----- the table: target files and the tests that should catch each planted bug -------------------------
METRICS = "sim/metrics.py"
MODEL = "robot/model/dynamics.py"
KERNEL_DYNAMICS = "sim/kernel/dynamics.py"
KERNEL_SIGNALS = "sim/kernel/signals.py"
KERNEL_SLIP = "sim/kernel/slip.py"
AUTH = "app/api/auth.py"
READINGS = "experiments/gap_hypotheses.py"
ANALYTIC = "sim/analytic_itae.py"
LABS = "app/lab/labs.py"
SESSION = "app/lab/session.py"
LAB2 = "experiments/labs/2_tune_pd_by_itae.yaml"
LAB3 = "experiments/labs/3_pd_vs_ctp.yaml"
LAB4 = "experiments/labs/4_model_error_wholebody.yaml"
HARDWARE_API = "app/api/hardware.py"
BUDGET = "app/lab/budget.py"
BUILD = "sim/build.py"
KERNEL_LOOP = "sim/kernel/control_law.py"
REGRESSOR = "experiments/identification/regressor.py"

METRICS_TESTS = ["tests/sim/test_metrics.py"]
MODEL_TESTS = ["tests/robot/test_arm_model.py", "tests/robot/test_base_model.py"]
KERNEL_TESTS = ["tests/sim/test_kernel_vs_pinocchio.py"]
WHEEL_TESTS = ["tests/sim/test_slip_wheels.py", "-k", "pinocchio or above_the_grip or friction_circle"]
SIGNALS_TESTS = ["tests/sim/test_sim_behaviour.py", "-k", "references_through_a_run"]
READINGS_TESTS = ["tests/experiments/test_gap_hypotheses.py", "tests/experiments/test_lab_summary.py"]
ANALYTIC_TESTS = ["tests/sim/test_metrics.py", "-k", "closed_form"]
STEP_TESTS = ["tests/app/test_lab_steps.py"]
AUTH_TESTS = ["tests/app/test_access.py", "-k", "near_miss_of_the_secret or listing or student_cannot_drive or instructor"]
FREEZE_TESTS = ["tests/app/test_freeze_coverage.py"]
BUDGET_TESTS = ["tests/app/test_budget_estimate.py"]
SATURATION_TESTS = ["tests/sim/test_saturation_sides.py"]
COULOMB_TESTS = ["tests/experiments/test_identification_coulomb.py", "-k", "sign_of_the_velocity or known_coulomb"]


@dataclass(frozen=True)
class Mutant:
    """One planted bug: in ``path``, the text ``old`` (exactly once) becomes ``new``."""

    key: str
    what: str
    path: str
    old: str
    new: str
    tests: list[str]


MUTANTS = [
    Mutant("M1", "ITAE/IAE/ISE by a right-endpoint sum", METRICS,
           "return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))", "return float(np.sum(y[1:] * np.diff(t)))",
           METRICS_TESTS),
    Mutant("M2", "running ITAE by a right-endpoint sum", METRICS,
           "out[1:] = np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None], axis=0)",
           "out[1:] = np.cumsum(w[1:] * np.diff(t)[:, None], axis=0)", METRICS_TESTS),
    Mutant("M3", "ITAE increment by a left-endpoint sum", METRICS,
           "return np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None], axis=0)",
           "return np.sum(w[:-1] * np.diff(t)[:, None], axis=0)", METRICS_TESTS),
    Mutant("M4", "ISE of |e| instead of e^2", METRICS, '"ise": _trapezoid(e * e, t)', '"ise": _trapezoid(np.abs(e), t)',
           METRICS_TESTS),
    Mutant("M5", "settling band 5 % instead of 2 %", METRICS, "SETTLING_BAND = 0.02", "SETTLING_BAND = 0.05", METRICS_TESTS),
    Mutant("R1", "mass matrix left upper-triangular", MODEL, "M = np.triu(M) + np.triu(M, 1).T", "M = np.triu(M)",
           MODEL_TESTS),
    Mutant("R2", "friction pushes instead of resisting", MODEL, "rhs = tau - self.bias(q, v) - self.friction(v)",
           "rhs = tau - self.bias(q, v) + self.friction(v)", MODEL_TESTS),
    Mutant("R3", "unicycle rate with cos and sin swapped", MODEL, "[v[0] * np.cos(phi), v[0] * np.sin(phi), v[1]]",
           "[v[0] * np.sin(phi), v[0] * np.cos(phi), v[1]]", MODEL_TESTS),
    Mutant("R4", "inverse dynamics without friction", MODEL, "return self._T.T @ tau + self.friction(v)",
           "return self._T.T @ tau", MODEL_TESTS),
    Mutant("R5", "base yaw rate mapped onto side slip", MODEL, "T[2, 1] = 1.0  # wz <- omega", "T[1, 1] = 1.0  # wz <- omega",
           MODEL_TESTS),
    Mutant("K1", "joint rotation with one sign flipped", KERNEL_DYNAMICS, "j01 = ux * uy * t - uz * s",
           "j01 = ux * uy * t + uz * s", KERNEL_TESTS),
    Mutant("K2", "gravity pointing up", KERNEL_DYNAMICS, "ws[ab + 2] = g * gravity_on", "ws[ab + 2] = -g * gravity_on",
           KERNEL_TESTS),
    Mutant("W1", "spinning wheels: the left torque decoded with the right's yaw sign", KERNEL_SLIP,
           "tau_l = r_l * (force - torque / track)", "tau_l = r_l * (force + torque / track)", WHEEL_TESTS),
    Mutant("W2", "spinning wheels: the ground's pull on a wheel without its lever R", KERNEL_SLIP,
           "return (tau_r - r_r * pull_r) / inertia", "return (tau_r - pull_r) / inertia", WHEEL_TESTS),
    Mutant("W3", "spinning wheels: no yaw moment from the forces along the wheels", KERNEL_SLIP,
           "ws[o_rhs + 1] += x * fy - y * fx", "ws[o_rhs + 1] += x * fy", WHEEL_TESTS),
    Mutant("K3", "min-jerk velocity not divided by the duration", KERNEL_SIGNALS,
           "v = d / T * (30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2)", "v = d * (30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2)",
           SIGNALS_TESTS),
    Mutant("H1", "agreement band 10x instead of 3x", READINGS, "BAND = 3.0", "BAND = 10.0", READINGS_TESTS),
    Mutant("H2", "a reading passes on the count within 3x alone", READINGS,
           "return within_after > within_before and median_after < median_before",
           "return within_after > within_before", READINGS_TESTS),
    Mutant("H3", "a cell explained by a reading whose class failed", READINGS,
           'if j["passed"] and cell_id in j["ratios"] and in_band(r):', 'if cell_id in j["ratios"] and in_band(r):',
           READINGS_TESTS),
    Mutant("H4", "closed-form ITAE with |e| replaced by e (segments' signs ignored)", ANALYTIC,
           "total += abs(F(z) - F(lo))", "total += F(z) - F(lo)", ANALYTIC_TESTS),
    Mutant("A1", "a secret or token with characters added accepted", AUTH,
           'return secrets.compare_digest(a.encode("utf-8"), b.encode("utf-8"))',
           'return secrets.compare_digest(a.encode("utf-8")[:len(b)], b.encode("utf-8"))', AUTH_TESTS),
    Mutant("A2", "a secret or token cut short accepted", AUTH,
           'return secrets.compare_digest(a.encode("utf-8"), b.encode("utf-8"))',
           'return bool(a) and b.encode("utf-8").startswith(a.encode("utf-8"))', AUTH_TESTS),
    Mutant("A3", "credentials compared without case", AUTH,
           'return secrets.compare_digest(a.encode("utf-8"), b.encode("utf-8"))',
           'return secrets.compare_digest(a.lower().encode("utf-8"), b.lower().encode("utf-8"))', AUTH_TESTS),
    Mutant("A4", "instructor routes answer 403 to the anonymous", AUTH, "status = 401 if caller.anonymous else 403",
           "status = 403", AUTH_TESTS),
    Mutant("A5", "any secret opens any session", AUTH,
           "return self.instructor or any(_same(s, session.secret) for s in self.secrets)",
           "return self.instructor or bool(self.secrets)", AUTH_TESTS),
    Mutant("L1", "lab 2's ITAE band widened tenfold", LAB2, "at_most: 1.5, tolerance: 0.05",
           "at_most: 15, tolerance: 0.05", STEP_TESTS),
    Mutant("L2", "lab 2's tolerance a hundred times wider", LAB2, "at_most: 1.5, tolerance: 0.05",
           "at_most: 1.5, tolerance: 5", STEP_TESTS),
    Mutant("L3", "lab 3's CTP band widened tenfold", LAB3, "at_most: 0.5, tolerance: 0.02",
           "at_most: 5, tolerance: 0.02", STEP_TESTS),
    Mutant("L4", "lab 3's limits band above PD's ITAE", LAB3, "at_most: 9.5, tolerance: 0.0",
           "at_most: 95, tolerance: 0.0", STEP_TESTS),
    Mutant("L5", "lab 4's closed-form band open above", LAB4, "at_least: 0.11, at_most: 0.115",
           "at_least: 0.11, at_most: 0.2", STEP_TESTS),
    Mutant("L6", "lab 4's closed-form band open below", LAB4, "at_least: 0.11, at_most: 0.115",
           "at_least: 0.011, at_most: 0.115", STEP_TESTS),
    Mutant("L7", "lab 4's model-error band open below", LAB4, "at_least: 11.6", "at_least: 1.16", STEP_TESTS),
    Mutant("L8", "lab 4's model-error band open above", LAB4, "at_most: 12.7", "at_most: 127", STEP_TESTS),
    Mutant("J1", "a step's check reads a run of any step", LABS,
           'if mark.get("lab") != lab.name or mark.get("step") != index:', "if not mark and False:", STEP_TESTS),
    Mutant("J2", "a step's check ignores a changed setup", LABS, "    if changed:\n", "    if False:\n", STEP_TESTS),
    Mutant("J3", "a run belongs to the step loaded when it ends, not when it starts", SESSION,
           '"lab_step": self._run_lab_step,', '"lab_step": self.lab_step,', STEP_TESTS),
    Mutant("J4", "a metric's upper bound without its tolerance", LABS,
           "v > check.at_most + check.tolerance", "v > check.at_most + 100 * check.tolerance", STEP_TESTS),
    Mutant("F1", "POST /hardware/run not frozen with the class", HARDWARE_API,
           "    refuse_if_frozen(request, caller)\n    if session is None:\n        _call(lambda: hub.service.run(",
           "    if session is None:\n        _call(lambda: hub.service.run(", FREEZE_TESTS),
    Mutant("B1", "the budget's ROS2 estimate multiplied by the sub-steps", BUDGET,
           "        return timing.n_steps\n", "        return timing.n_steps * timing.substeps\n", BUDGET_TESTS),
    Mutant("B2", "the budget's continuous runs costed as discrete steps", BUDGET,
           'STEP_CPU_S["discrete" if timing.control == "discrete" else timing.integrator]', 'STEP_CPU_S["discrete"]',
           BUDGET_TESTS),
    Mutant("B3", "the budget's ROS2 branch taken by discrete runs too", BUDGET,
           'if timing.control == "continuous" and timing.integrator == "ros2":', 'if timing.integrator == "ros2":',
           BUDGET_TESTS),
    Mutant("T1", "the robot's torque limits override explicit torque_limits", BUILD,
           "spec.torque_limits.get(a, robot.get(a, np.inf))", "robot.get(a, spec.torque_limits.get(a, np.inf))",
           SATURATION_TESTS),
    Mutant("S1", "saturation's negative side dropped", KERNEL_LOOP,
           "    if s < -u_max:\n        return -u_max\n", "    if s < -u_max:\n        return s\n", SATURATION_TESTS),
    Mutant("S2", "saturation's positive side dropped", KERNEL_LOOP,
           "    if s > u_max:\n        return u_max\n", "    if s > u_max:\n        return s\n", SATURATION_TESTS),
    Mutant("C1", "Coulomb columns of the regressor built from qd instead of sign(qd)", REGRESSOR,
           "Y[:, :, 36:39] = np.sign(qd)[:, :, None] * eye", "Y[:, :, 36:39] = qd[:, :, None] * eye", COULOMB_TESTS),
]

IGNORED = shutil.ignore_patterns(".git", ".venv", "__pycache__", ".ruff_cache", ".pytest_cache", "out", "*.egg-info")


def apply(mutant: Mutant, tree: Path) -> None:
    """Plant ``mutant`` in the copy at ``tree``; ValueError unless its text occurs exactly once."""
    path = tree / mutant.path
    text = path.read_text()
    count = text.count(mutant.old)
    if count != 1:
        raise ValueError(f"{mutant.key}: {mutant.old!r} occurs {count} times in {mutant.path}, expected once")
    path.write_text(text.replace(mutant.old, mutant.new))


def fresh_copy(source: Path, tree: Path) -> None:
    """A copy of ``source`` at ``tree`` (replacing it), file times kept."""
    if tree.exists():
        shutil.rmtree(tree)
    shutil.copytree(source, tree, ignore=IGNORED)


def run_tests(mutant: Mutant, tree: Path, cache: Path, timeout: float) -> tuple[str, float]:
    """("caught" | "survived" | "timeout", seconds) for the mutant's tests in ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree), "MMLAB_CACHE_DIR": str(cache), "MMLAB_SKIP_WARMUP": "1"}
    env.pop("NUMBA_CACHE_DIR", None)
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-p", "no:randomly", *mutant.tests]
    start = time.perf_counter()
    try:
        done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.perf_counter() - start
    took = time.perf_counter() - start
    if done.returncode == 0:
        return "survived", took
    if done.returncode == 1:  # tests failed: the bug is seen
        return "caught", took
    return f"error (pytest exit {done.returncode}): {done.stdout[-300:]} {done.stderr[-300:]}", took


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Plant each listed bug in a copy of the tree and run its tests.")
    parser.add_argument("--only", default="", help="comma-separated mutant keys (default: all)")
    parser.add_argument("--list", action="store_true", help="print the table and exit")
    parser.add_argument("--timeout", type=float, default=900.0, help="s per mutant's test run (default 900)")
    args = parser.parse_args(argv)
    chosen = [m for m in MUTANTS if not args.only or m.key in args.only.split(",")]
    if args.list:
        for m in chosen:
            print(f"{m.key}  {m.path:26s} {m.what}  [{' '.join(m.tests)}]")
        return 0
    if not chosen:
        parser.error(f"--only: no mutant among {args.only!r}")
    source = Path(__file__).resolve().parent.parent
    caught = 0
    with tempfile.TemporaryDirectory(prefix="mmlab-mutation-") as work:
        tree, cache = Path(work) / "tree", Path(work) / "numba"
        for m in chosen:
            fresh_copy(source, tree)
            try:
                apply(m, tree)
            except ValueError as exc:
                print(f"{m.key}  NOT APPLIED  {exc}", flush=True)
                continue
            outcome, took = run_tests(m, tree, cache, args.timeout)
            caught += outcome == "caught"
            print(f"{m.key}  {outcome:9s} {took:6.1f} s  {m.path}: {m.what}", flush=True)
    print(f"mutation check: {len(chosen)} planted, {caught} caught, {len(chosen) - caught} not caught")
    return 0 if caught == len(chosen) else 1


if __name__ == "__main__":
    raise SystemExit(main())

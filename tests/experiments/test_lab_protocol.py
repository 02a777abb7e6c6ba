"""End to end: the chapter-4 protocol on the emulated robots (short runs), in simulated and in real time.

At the drivers' fast limits PD's ITAE per axis is checked against the ideal-servo loop on the run's
own references (tests/support/servo_loop.py, within 10 %, 2-6 % measured); at the Katana's own
profile (the thesis's configuration), PD and CTP through the servo within a factor 2 of each other."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from experiments.lab_protocol import ARM_START, lab_scenario
from robot.model.axes import ARM_AXES
from robot.vision.reference import BaseGoal
from tests.support.servo_loop import pd_loop_itae, reference

OBJECT = (2.6, 0.3, 0.3)


def expected_pd_itae(goal: dict, duration: float, arm_reference: str = "min_jerk") -> dict[str, float]:
    """ITAE per axis of the PD run to ``goal`` (the run's camera goal) under the ideal-servo loop
    (servos that follow their targets at once: the loop at the drivers' fast limits)."""
    xy = goal["object_xy"]
    base = BaseGoal(tuple(xy), math.atan2(xy[1], xy[0]), goal["distance"], tuple(goal["goal_xy"]),
                    math.radians(goal["heading_deg"]), goal["path_length"])
    scenario = lab_scenario(base, "pd", duration, arm_reference=arm_reference)
    start = dict(zip(ARM_AXES, ARM_START, strict=True))
    out = {}
    for axis, spec in scenario.reference.items():
        gains = scenario.controller.gains[axis]
        ref = reference(spec, start.get(axis, 0.0))
        out[axis] = pd_loop_itae(ref, gains.kp, gains.kd, duration, scenario.timing.rate_hz, start.get(axis, 0.0))
    return out


def still_itae(goal: dict, duration: float, axis: str, arm_reference: str = "min_jerk") -> float:
    """ITAE of ``axis`` had it stayed at its start: int t |r(t) - r(0)| dt (trapezoid, 1 ms)."""
    xy = goal["object_xy"]
    base = BaseGoal(tuple(xy), math.atan2(xy[1], xy[0]), goal["distance"], tuple(goal["goal_xy"]),
                    math.radians(goal["heading_deg"]), goal["path_length"])
    start = dict(zip(ARM_AXES, ARM_START, strict=True)).get(axis, 0.0)
    ref = reference(lab_scenario(base, "pd", duration, arm_reference=arm_reference).reference[axis], start)
    t = np.linspace(0.0, duration, int(duration * 1000) + 1)
    f = t * np.abs(np.array([ref(x)[0] for x in t]) - start)
    return float(np.sum((f[1:] + f[:-1]) * 0.5 * (t[1] - t[0])))


def _check_report(out: Path, duration: float, rel: float | None) -> None:
    """The camera goal, the robot's arrival and the figures; with ``rel``, PD's ITAE against the
    ideal-servo loop and CTP's tracking (only where the servos follow at once: the fast limits)."""
    data = json.loads((out / "lab_protocol.json").read_text())
    assert [r["status"] for r in data["runs"]] == ["finished", "finished"]
    pd_run = next(r for r in data["runs"] if r["controller"] == "pd")
    if rel is not None:
        _check_itae(out, data, pd_run, duration, rel)
    _check_goal_and_figures(out, data)


def _check_itae(out: Path, data: dict, pd_run: dict, duration: float, rel: float) -> None:
    md = (out / "lab_protocol.md").read_text()
    expected = expected_pd_itae(pd_run["goal"], duration)
    for axis, itae in expected.items():
        measured = data["averages"]["pd"][axis]["itae"]
        assert measured == pytest.approx(itae, rel=rel), axis
        assert f"| {measured:.3f} |" in md  # the report prints what the run computed
    for axis in expected:  # CTP followed each reference: under 5 % of the ITAE of an axis left still (0.2-2 % measured)
        ctp = data["averages"]["ctp_decoupled"][axis]["itae"]
        assert 0.0 < ctp < 0.05 * still_itae(pd_run["goal"], duration, axis), axis


def _check_goal_and_figures(out: Path, data: dict) -> None:
    # the camera's goal against the ground truth of the scene (the base starts at the origin, heading 0)
    azimuth = math.atan2(OBJECT[1], OBJECT[0])
    goal = np.array(OBJECT[:2]) - 2.0 * np.array([math.cos(azimuth), math.sin(azimuth)])
    for run in data["runs"]:
        assert np.allclose(run["goal"]["goal_xy"], goal, atol=0.05)
        assert math.isclose(run["goal"]["heading_deg"], math.degrees(azimuth) - 40.0, abs_tol=1.0)
        assert np.allclose(run["goal"]["final_xy"], goal, atol=0.1)  # the robot got there
        assert math.isclose(run["goal"]["final_heading_deg"], math.degrees(azimuth) - 40.0, abs_tol=3.0)
    for name in ("itae_average.png", "run1_ctp_decoupled.png", "run1_pd.png"):
        assert (out / name).stat().st_size > 1000


def test_lab_protocol_in_simulated_time(tmp_path, capsys) -> None:
    """Deterministic: the loop's limits (watchdog at 5 late periods, 200 ms links) as on the robots."""
    out = tmp_path / "lab"
    code = main(["lab-protocol", "--repeats", "1", "--hardware", "emulated", "--duration", "9", "--hypothesis-repeats", "0",
                 "--object", ",".join(map(str, OBJECT)), "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    _check_report(out, 9.0, rel=None)  # the Katana's own profile: not the ideal servo (see the next test)
    data = json.loads((out / "lab_protocol.json").read_text())
    assert data["loop"]["mean_rate_hz"] == pytest.approx(25.0, abs=0.1)  # the 25 Hz grid, exactly in the clock's time
    summary = json.loads((out / "chapter4.json").read_text())
    assert "| waist |" in text and "7.8 = " in text  # the tables with the thesis's value and a ratio in the cell
    by = {(c["axis"], c["controller"]): c for c in summary["cells"]}
    for axis in ("waist", "shoulder", "elbow"):
        # both controllers end as position targets for the Katana's own trapezoidal servo at its
        # configuration-file limits: on the same set-point move their ITAE is within a factor 2
        pd, ctp = by[(axis, "pd")]["itae"], by[(axis, "ctp_decoupled")]["itae"]
        assert 0.5 < pd / ctp < 2.0, (axis, pd, ctp)


def test_at_the_fast_limits_pd_has_the_itae_of_the_ideal_servo_loop(tmp_path) -> None:
    """The emulated robots at the drivers' fast limits and the arm on a planned min-jerk move follow
    their targets at once: PD's ITAE per axis is the ideal-servo loop's within 10 % (simulated time)."""
    from experiments.lab_protocol import run_emulated
    from experiments.lab_protocol_report import write_report
    from sim.plants.robot_loop import LoopConfig

    report = run_emulated(repeats=1, object_xyz=OBJECT, duration=9.0, config=LoopConfig(), arm_reference="min_jerk",
                          log=lambda _msg: None)
    write_report(report, tmp_path)
    _check_report(tmp_path, 9.0, rel=0.1)


def test_without_the_servo_profiles_pd_and_ctp_part() -> None:
    """The contrast: the Katana and the Pioneer at the ROS driver's fast limits and the arm on a planned
    min-jerk move, CTP's feedforward tracks and PD's velocity setpoint lags: PD's ITAE is many times CTP's."""
    from experiments.lab_protocol import run_emulated
    from sim.plants.robot_loop import LoopConfig

    report = run_emulated(repeats=1, object_xyz=OBJECT, duration=9.0, config=LoopConfig(), arm_reference="min_jerk",
                          log=lambda _msg: None)
    for axis in ("waist", "shoulder", "elbow"):
        pd, ctp = report.average("pd", axis)["itae"], report.average("ctp_decoupled", axis)["itae"]
        assert pd / ctp > 5.0, (axis, pd, ctp)


@pytest.mark.realtime  # real time against emulators: see tests/sim/plants/test_robot_loop_realtime.py
@pytest.mark.flaky(reruns=2, reruns_delay=1)  # a whole protocol run over real links: a stall can fault it
def test_lab_protocol_on_the_emulated_robots_in_real_time(tmp_path, capsys) -> None:
    out = tmp_path / "lab"
    # a virtual machine can stall a process for ~0.2 s (a bare sleep loop shows it): the watchdog itself is
    # tested in simulated time, here it must not end the protocol run
    code = main(["lab-protocol", "--repeats", "1", "--hardware", "emulated", "--real-time", "--duration", "9",
                 "--watchdog-periods", "25",
                 "--object", ",".join(map(str, OBJECT)), "--switch-baud", "0", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    _check_report(out, 9.0, rel=None)  # the Katana's own profile, as in simulated time


def test_report_of_runs_that_faulted_before_their_first_sample(tmp_path) -> None:
    """No samples, no rates: the tables print N.E. and 'n/a', never a 0 Hz loop or an IndexError."""
    from experiments.lab_protocol import LabReport, RunResult, _loop_summary
    from experiments.lab_protocol_report import tables_markdown, write_report

    runs = [RunResult("ctp_decoupled", 0, "fault", message="link lost before the first sample"),
            RunResult("pd", 0, "fault", message="link lost before the first sample")]
    report = LabReport(runs, ("ctp_decoupled", "pd"), _loop_summary([]))
    md = tables_markdown(report)
    assert "n/a" in md and "0.0 Hz" not in md
    assert "ctp_decoupled #1 (fault)" in md
    assert report.average("pd", "waist") == {"itae": None, "settling_time": None, "settled": 0, "runs": 0}
    write_report(report, tmp_path)
    assert json.loads((tmp_path / "lab_protocol.json").read_text())["loop"]["mean_rate_hz"] is None
    assert _loop_summary([25.0, 24.0])["mean_rate_hz"] == pytest.approx(24.5)


@pytest.mark.parametrize(("args", "message"), [(["--hypothesis-repeats", "-1"], "--hypothesis-repeats"),
                                               (["--simulated-time", "--real-time"], "choose one"),
                                               (["--base-model", "skid"], "--base-model")])
def test_bad_options_are_one_line_and_exit_2(args: list[str], message: str, capsys) -> None:
    assert main(["lab-protocol", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1

"""End to end: the chapter-4 protocol on the emulated robots (short runs), in simulated and in real time."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from app.cli import main

OBJECT = (2.6, 0.3, 0.3)


def _check_report(out: Path) -> None:
    md = (out / "lab_protocol.md").read_text()
    for thesis_value in ("7.80", "7.85", "2.78", "3.95", "4.49", "6.31", "11.65", "50.00", "1.47", "3.97"):
        assert thesis_value in md
    data = json.loads((out / "lab_protocol.json").read_text())
    assert [r["status"] for r in data["runs"]] == ["finished", "finished"]
    for ctrl in ("ctp_decoupled", "pd"):
        for axis in ("waist", "shoulder", "elbow", "base_linear", "base_angular"):
            assert data["averages"][ctrl][axis]["itae"] > 0.0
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
    _check_report(out)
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
@pytest.mark.flaky(reruns=2, reruns_delay=1)
def test_lab_protocol_on_the_emulated_robots_in_real_time(tmp_path, capsys) -> None:
    out = tmp_path / "lab"
    # a virtual machine can stall a process for ~0.2 s (a bare sleep loop shows it): the watchdog itself is
    # tested in simulated time, here it must not end the protocol run
    code = main(["lab-protocol", "--repeats", "1", "--hardware", "emulated", "--real-time", "--duration", "9",
                 "--watchdog-periods", "25",
                 "--object", ",".join(map(str, OBJECT)), "--switch-baud", "0", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    _check_report(out)


@pytest.mark.parametrize(("args", "message"), [(["--hypothesis-repeats", "-1"], "--hypothesis-repeats"),
                                               (["--simulated-time", "--real-time"], "choose one")])
def test_bad_options_are_one_line_and_exit_2(args: list[str], message: str, capsys) -> None:
    assert main(["lab-protocol", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1

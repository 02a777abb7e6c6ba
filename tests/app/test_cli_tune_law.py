"""``mmlab tune --controller custom --law``: a student's law tuned from the command line.

CTP written by hand must tune to the built-in CTP's optimum (same grid, same discrete loop): the built-in runs
on the one-axis batch simulator, the law on the whole model with the other axes locked, so the agreement checks
the command's plumbing against an independent simulator. Bad laws and unreadable files are one line, exit 2.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import EXIT_USAGE, main
from experiments.tuning import TuningSpec, tune_axis

CTP_BY_HAND = "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + friction*qd"
GRID = ["--axis", "elbow", "--points", "4", "--rounds", "2", "--kp-max", "2000", "--kd-max", "100",
        "--duration", "3", "--inline"]


def test_a_hand_written_ctp_tunes_to_the_built_in_ctps_gains(tmp_path: Path) -> None:
    law_file = tmp_path / "ctp.law"
    law_file.write_text(CTP_BY_HAND)
    out = tmp_path / "tune"
    assert main(["tune", "--controller", "custom", "--law", f"@{law_file}", *GRID, "--out", str(out)]) == 0
    ours = json.loads((out / "best_gains_custom.json").read_text())["elbow"]
    theirs = tune_axis(TuningSpec(axis="elbow", controller="ctp", control="discrete", kp_max=2000.0, kd_max=100.0,
                                  kp_points=4, kd_points=4, rounds=2, duration=3.0))
    assert (ours["kp"], ours["kd"]) == pytest.approx((theirs.best_kp, theirs.best_kd), rel=1e-12)
    assert ours["itae"] == pytest.approx(theirs.best_itae, rel=1e-6)
    assert ours["itae"] > 0.0  # the reference moved within the run


@pytest.mark.parametrize(("args", "says"), [
    (["--controller", "custom", "--law", "tau = foo"], "line 1, column 7: unknown name 'foo'"),
    (["--controller", "custom", "--law", "tau = e"], "reads neither kp nor kd"),
    (["--controller", "custom", "--law", "@/no/such/file.law"], "--law: cannot read /no/such/file.law"),
    (["--controller", "custom"], "give a law exactly when the controller is 'custom'"),
    (["--controller", "pd", "--law", "tau = kp*e"], "give a law exactly when the controller is 'custom'"),
])
def test_a_bad_law_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str],
                                          says: str) -> None:
    assert main(["tune", *args, "--axis", "elbow", "--inline", "--out", str(tmp_path)]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert says in err and "Traceback" not in err, err

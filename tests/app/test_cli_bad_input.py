"""``mmlab run`` on physically bad scenario files: one readable line on stderr naming file and field, exit 2.

Also files that do not parse at all (YAML syntax, binary, nested without end),
and a run that diverges: not a usage error, it reports ``diverged`` and the
time (exit 1).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from app.cli import EXIT_FAILED, EXIT_USAGE, main

ARM: dict[str, Any] = {
    "name": "cli-bad", "model": "arm",
    "controller": {"kind": "pd", "gains": {"shoulder": {"kp": 40.0, "kd": 4.0}}},
    "reference": {"shoulder": {"kind": "step", "target": 0.3, "t0": 0.05}},
    "timing": {"duration": 0.2, "rate_hz": 1000.0},
}


def _with(path: str, value: Any) -> dict[str, Any]:
    """ARM with the dotted ``path`` set to ``value`` (intermediate mappings created)."""
    data = yaml.safe_load(yaml.safe_dump(ARM))
    node = data
    *parents, leaf = path.split(".")
    for key in parents:
        node = node.setdefault(key, {})
    node[leaf] = value
    return data


BAD: list[tuple[str, dict[str, Any], str]] = [
    ("nan gain", _with("controller.gains.shoulder.kp", float("nan")), "controller.gains.shoulder.kp"),
    ("inf gain", _with("controller.gains.shoulder.kd", float("inf")), "controller.gains.shoulder.kd"),
    ("negative gain", _with("controller.gains.shoulder.kp", -40.0), "controller.gains.shoulder.kp"),
    ("huge gain", _with("controller.gains.shoulder.kd", 1e15), "controller.gains.shoulder.kd"),
    ("zero rate", _with("timing.rate_hz", 0.0), "timing.rate_hz"),
    ("negative rate", _with("timing.rate_hz", -1000.0), "timing.rate_hz"),
    ("zero duration", _with("timing.duration", 0.0), "timing.duration"),
    ("absurd duration", _with("timing.duration", 1e7), "timing.duration"),
    ("too many samples", {**ARM, "timing": {"duration": 3600.0, "rate_hz": 100_000.0}}, "timing"),
    ("absurd substeps", {**ARM, "timing": {"duration": 30.0, "substeps": 1000}}, "substeps"),
    ("tolerance below round-off", {**ARM, "timing": {"duration": 0.2, "control": "continuous", "integrator": "ros2",
                                                     "rtol": 1e-16}}, "timing.rtol"),
    ("unknown axis", _with("reference.wrist", {"kind": "step"}), "reference"),
    ("unknown body", {**ARM, "disturbances": [{"kind": "body", "body": "gripper", "t0": 0.0, "t1": 0.1}]}, "disturbances.0.body"),
    ("unknown disturbance axis", {**ARM, "disturbances": [{"kind": "axis", "axis": "base_linear", "t0": 0.0, "t1": 0.1}]},
     "disturbances.0.axis"),
    ("window ends before it starts", {**ARM, "disturbances": [{"kind": "axis", "axis": "elbow", "t0": 0.1, "t1": 0.05}]},
     "t1 must be after t0"),
    ("window in the past", {**ARM, "disturbances": [{"kind": "axis", "axis": "elbow", "t0": -0.1, "t1": 0.05}]},
     "disturbances.0.t0"),
    ("shoulder beyond its joint limit", _with("reference.shoulder.target", 2.5), "reference.shoulder.target"),
    ("elbow waypoint beyond its joint limit", _with("reference.elbow", {"kind": "waypoints", "waypoints": [[0.0, 0.0], [0.1, 2.5]]}),
     "reference.elbow.waypoints.1"),
    ("reference at an absurd time", _with("reference.shoulder.t0", 1e300), "reference.shoulder.t0"),
    ("link of absurd length", {**ARM, "params": {"arm.a3": 1e300}}, "params: arm.a3"),
    ("gravity of a neutron star", {**ARM, "params": {"gravity": 1e12}}, "params: gravity"),
]


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize(("name", "spec", "field"), BAD, ids=[b[0] for b in BAD])
def test_bad_scenario_file_is_one_line_naming_the_field(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str,
                                                        spec: dict[str, Any], field: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(spec))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == EXIT_USAGE
    line = _one_line(capsys)
    assert line.startswith("error: ") and "bad.yaml" in line and field in line, line
    assert not out.exists()


@pytest.mark.parametrize(("name", "content"), [
    ("syntax.yaml", b"model: arm\ntiming: {duration: [0.2\n"),
    ("tabs.yaml", b"model: arm\n\ttiming: 1\n"),
    ("binary.yaml", b"\xff\xfe\x00\x01model"),
    ("deep.yaml", b"a: " + b"[" * 20_000 + b"]" * 20_000 + b"\n"),
    ("deep.json", b"[" * 20_000 + b"]" * 20_000),
    ("nan.json", b'{"model": "arm", "timing": {"duration": NaN}}'),
])
def test_unparsable_files_are_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, content: bytes) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == EXIT_USAGE
    assert name in _one_line(capsys)


def test_yaml_syntax_error_says_where(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "where.yaml"
    path.write_text("model: arm\ntiming:\n  duration: [0.2\n")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == EXIT_USAGE
    line = _one_line(capsys)
    assert "YAML syntax error at line" in line and "column" in line, line


def test_a_diverging_run_reports_diverged_and_the_time(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "stiff.yaml"
    path.write_text(yaml.safe_dump(_with("controller.gains.shoulder", {"kp": 18000.0, "kd": 8000.0})))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == EXIT_FAILED
    printed = capsys.readouterr()
    assert "cli-bad: diverged at t = " in printed.out and "Traceback" not in printed.err
    assert (out / "metrics.json").exists() and '"status": "diverged"' in (out / "metrics.json").read_text()


@pytest.mark.parametrize("seconds", ["-1", "0", "nan", "1e9"])
def test_bench_refuses_a_peer_run_length_that_is_not_a_length(capsys: pytest.CaptureFixture[str], seconds: str) -> None:
    assert main(["bench", "--peer-seconds", seconds]) == EXIT_USAGE
    assert "--peer-seconds" in _one_line(capsys)

"""Scenario validation, its JSON schema and file formats, and the ``mmlab`` command line."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import yaml
from pydantic import ValidationError

from app.cli import EXIT_USAGE, main
from experiments.shipped_scenarios import load_named, scenario_names
from experiments.validation import VALIDATION_TESTS
from sim.scenario import MAX_SAMPLES, Scenario, describe_validation_error, scenario_json_schema

SHORT_RUN: dict[str, Any] = {
    "name": "cli_short",
    "model": "arm",
    "controller": {"kind": "pd", "gains": {"shoulder": {"kp": 40.0, "kd": 4.0}, "elbow": {"kp": 40.0, "kd": 4.0}}},
    "reference": {"shoulder": {"kind": "min_jerk", "target": 0.3, "t0": 0.05, "duration": 0.1}},
    "timing": {"duration": 0.2, "control": "discrete", "rate_hz": 1000.0},
}


def _error_line(spec: dict[str, Any]) -> str:
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate(spec)
    return describe_validation_error(info.value)


# ----- validation --------------------------------------------------------

@pytest.mark.parametrize(("spec", "field"), [
    ({"controller": {"kind": "pd", "gains": {"waist": {"kp": -1.0}}}}, "controller.gains.waist.kp"),
    ({"controller": {"kind": "pd", "gains": {"elbow": {"kd": math.nan}}}}, "controller.gains.elbow.kd"),
    ({"controller": {"kind": "pd", "gains": {"elbow": {"kp": math.inf}}}}, "controller.gains.elbow.kp"),
    ({"timing": {"rate_hz": 0.0}}, "timing.rate_hz"),
    ({"timing": {"rate_hz": -100.0}}, "timing.rate_hz"),
    ({"timing": {"duration": 0.0}}, "timing.duration"),
    ({"timing": {"duration": -1.0}}, "timing.duration"),
    ({"timing": {"duration": 1.0e9}}, "timing.duration"),
    ({"controller": {"kind": "lqr"}}, "controller.kind"),
    ({"reference": {"wrist": {"kind": "step"}}}, "reference"),
    ({"model": "arm", "initial": {"positions": {"base_linear": 1.0}}}, "initial.positions"),
    ({"disturbances": [{"kind": "body", "body": "gripper", "t0": 0.0, "t1": 1.0}]}, "disturbances.0.body"),
    ({"disturbances": [{"kind": "axis", "axis": "wrist", "t0": 0.0, "t1": 1.0}]}, "disturbances.0.axis"),
    ({"params": {"arm.m9": 1.0}}, "params"),
    ({"controller": {"model_params": {"base.no_such_key": 1.0}}}, "controller.model_params"),
    ({"timing": {"bogus": 1}}, "timing.bogus"),
], ids=["negative_gain", "nan_gain", "inf_gain", "zero_rate", "negative_rate", "zero_duration", "negative_duration",
        "absurd_duration", "unknown_controller", "unknown_axis", "axis_of_other_model", "unknown_body",
        "unknown_disturbance_axis", "unknown_param", "unknown_model_param", "unknown_field"])
def test_validation_error_names_the_field(spec: dict[str, Any], field: str) -> None:
    line = _error_line(spec)
    assert field in line, line
    assert "\n" not in line


def test_too_many_samples_is_refused_and_says_why() -> None:
    rate = 1000.0
    duration = (MAX_SAMPLES + 10) / rate
    line = _error_line({"timing": {"duration": duration, "rate_hz": rate}})
    assert line.startswith("timing") and "duration" in line and str(MAX_SAMPLES) in line, line
    ok = Scenario.model_validate({"timing": {"duration": (MAX_SAMPLES - 1) / rate, "rate_hz": rate}})
    assert ok.timing.n_steps + 1 == MAX_SAMPLES


def test_unknown_parameter_message_quotes_the_key() -> None:
    line = _error_line({"params": {"arm.m9": 1.0}})
    assert "'arm.m9'" in line, line


def test_unknown_names_list_the_valid_ones() -> None:
    line = _error_line({"model": "base", "reference": {"elbow": {"kind": "step"}}})
    assert "base_linear" in line and "base_angular" in line


# ----- schema and files --------------------------------------------------

def test_json_schema_is_valid_and_accepts_every_shipped_scenario() -> None:
    schema = scenario_json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    names = scenario_names()
    assert len(names) >= 9
    for name in names:
        validator.validate(load_named(name).model_dump(mode="json"))
    bad = load_named("v9_mm_push_base").model_dump(mode="json")
    bad["controller"]["kind"] = "lqr"
    assert not validator.is_valid(bad)
    bad = load_named("v9_mm_push_base").model_dump(mode="json")
    bad["controller"]["gains"] = {"waist": {"kp": -1.0, "kd": 0.0}}
    assert not validator.is_valid(bad)


def test_scenario_round_trips_through_yaml_and_json(tmp_path: Path) -> None:
    original = Scenario.model_validate({
        **SHORT_RUN,
        "disturbances": [{"kind": "body", "body": "elbow_link", "force": [1.0, 0.0, 0.0], "point": "com", "t0": 0.1, "t1": 0.2}],
        "sensor": {"kind": "encoder", "noise_counts": 2, "seed": 17},
    })
    y = tmp_path / "s.yaml"
    y.write_text(original.dump_yaml())
    j = tmp_path / "s.json"
    j.write_text(original.model_dump_json())
    assert Scenario.load(y) == original
    assert Scenario.load(j) == original
    minimal = tmp_path / "minimal.yaml"
    minimal.write_text("model: base\ntiming: {duration: 2.0}\n")
    loaded = Scenario.load(minimal)
    assert loaded.model == "base" and loaded.timing.duration == 2.0 and loaded.timing.rate_hz == 1000.0
    not_a_mapping = tmp_path / "list.yaml"
    not_a_mapping.write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="mapping"):
        Scenario.load(not_a_mapping)


# ----- command line ------------------------------------------------------

def test_cli_run_writes_trace_metrics_and_figure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(SHORT_RUN))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "cli_short: finished" in printed
    with (out / "trace.csv").open() as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    n_expected = round(SHORT_RUN["timing"]["duration"] * SHORT_RUN["timing"]["rate_hz"]) + 1
    assert len(body) == n_expected
    assert header[0] == "t"
    for prefix in ("pos", "vel", "ref", "refvel", "meas", "force"):
        for axis in ("waist", "shoulder", "elbow"):
            assert f"{prefix}_{axis}" in header
    assert {"u_tau1", "u_tau2", "u_tau3"} <= set(header)
    assert all(len(r) == len(header) for r in body)
    times = [float(r[0]) for r in body]
    assert all(abs(t - k / SHORT_RUN["timing"]["rate_hz"]) < 1e-12 for k, t in enumerate(times))
    ref = [float(r[header.index("ref_shoulder")]) for r in body]
    assert ref[0] == 0.0 and abs(ref[-1] - 0.3) < 1e-12
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "finished" and metrics["samples"] == n_expected
    assert set(metrics["axes"]) == {"waist", "shoulder", "elbow"}
    assert (out / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert Scenario.load(out / "scenario.yaml") == Scenario.model_validate(SHORT_RUN)


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_cli_bad_scenario_exits_2_with_one_line_naming_the_field(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = {**SHORT_RUN, "controller": {"kind": "pd", "gains": {"elbow": {"kp": -5.0}}}}
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(bad))
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == EXIT_USAGE
    line = _one_error_line(capsys)
    assert "controller.gains.elbow.kp" in line and "bad.yaml" in line
    assert not (tmp_path / "out" / "trace.csv").exists()


def test_cli_unparsable_and_non_mapping_files_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for name, text in (("list.yaml", "- a\n- b\n"), ("broken.json", "{not json")):
        path = tmp_path / name
        path.write_text(text)
        assert main(["run", str(path), "--out", str(tmp_path / "out")]) == EXIT_USAGE
        assert name in _one_error_line(capsys)


def test_cli_unknown_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nowhere" / "missing.yaml"
    assert main(["run", str(missing), "--out", str(tmp_path / "out")]) == EXIT_USAGE
    assert "missing.yaml" in _one_error_line(capsys)


def test_cli_validate_subset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "val"
    assert main(["validate", "--only", "v4_base_forward", "v9_mm_push_base", "--out", str(out)]) == 0
    report = json.loads((out / "validation.json").read_text())
    assert [r["name"] for r in report] == ["v4_base_forward", "v9_mm_push_base"]
    assert all(r["passed"] and r["status"] == "finished" for r in report)
    assert "2 passed, 0 failed" in capsys.readouterr().out
    assert main(["validate", "--only", "v99_nothing", "--out", str(out)]) == EXIT_USAGE
    assert "v99_nothing" in _one_error_line(capsys)


def test_cli_validate_all_nine_pass(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "val"
    code = main(["validate", "--out", str(out)])
    printed = capsys.readouterr().out
    report = json.loads((out / "validation.json").read_text())
    failed = {r["name"]: [c for c in r["checks"] if not c["passed"]] for r in report if not r["passed"]}
    assert code == 0 and not failed, failed
    assert [r["name"] for r in report] == [t.name for t in VALIDATION_TESTS]
    assert len(report) == 9 and "9 passed, 0 failed" in printed
    assert all(r["checks"] for r in report)
    assert len(list(out.glob("*.png"))) == 9


def test_cli_schema_prints_json(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert "timing" in schema["properties"] and "controller" in schema["properties"]
    target = tmp_path / "schema.json"
    assert main(["schema", "--out", str(target)]) == 0
    assert json.loads(target.read_text()) == schema

"""The CLI says what it does: every subcommand's --help page opens with a description, every option and
argument is explained, output lists are complete and columns line up."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from app.cli import build_parser, main
from experiments.shipped_scenarios import load_named, scenario_names


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_every_subcommand_has_a_description_and_every_option_a_help() -> None:
    subs = _subcommands()
    assert "two ports" in subs["serve"].description and "one process" not in subs["serve"].description
    for name, sub in subs.items():
        assert sub.description, f"{name} --help has no description"
        unexplained = [a.option_strings or a.dest for a in sub._actions
                       if not a.help and not isinstance(a, argparse._HelpAction)]
        assert not unexplained, f"{name}: {unexplained}"
    assert "shipped scenario" in subs["run"].format_help()


def test_scenarios_prints_whole_descriptions(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for name in scenario_names():
        assert " ".join(load_named(name).description.split()) in text, name


def test_run_names_every_file_it_wrote(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "v4_base_forward", "--out", str(tmp_path)]) == 0
    wrote = capsys.readouterr().out.strip().splitlines()[-1]
    assert sorted(wrote.split("/", )[-1].split(", ")) == sorted(p.name for p in tmp_path.iterdir())


def test_validate_columns_line_up(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    main(["validate", "--only", "v4_base_forward", "v6_base_turn", "--out", str(tmp_path)])
    lines = capsys.readouterr().out.splitlines()
    header, rows = lines[0], [ln for ln in lines[1:] if ln.startswith("v")]
    assert len(rows) == 2
    column = header.index("result")
    assert all(row[column : column + 4] in ("PASS", "FAIL") for row in rows), lines

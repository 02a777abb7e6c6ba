"""The REST page's "REST by example" lines (docs/rest.md), run as written against the app: every body is accepted;
and the command line page's list (docs/cli.md) is exactly the parser's commands."""

from __future__ import annotations

import json
import re
import shlex
import time
from pathlib import Path

from fastapi.testclient import TestClient

from tests.app.test_api import INSTRUCTOR, lab

DOCS = Path(__file__).resolve().parents[2] / "docs"
REST_PAGE = DOCS / "rest.md"
CLI_PAGE = DOCS / "cli.md"


def _examples() -> list[list[str]]:
    text = REST_PAGE.read_text()
    section = text[text.index("## REST by example"):]
    block = section[section.index("```sh") + 5 : section.index("```", section.index("```sh") + 5)]
    return [shlex.split(line) for line in block.splitlines() if line.startswith("curl -s -X")]


def _latest_run(client: TestClient, sid: str, timeout: float = 20.0) -> str:
    """The session's newest stored run (saves run on the session's writer thread: wait for it)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        runs = client.get(f"/runs?session_id={sid}").json()
        if runs:
            return runs[0]["id"]
        time.sleep(0.05)
    raise AssertionError(f"session {sid} stored no run")


def test_every_rest_example_is_accepted(tmp_path: Path) -> None:
    examples = _examples()
    assert len(examples) >= 18
    with lab(tmp_path, console=False) as client:
        created = client.post("/sessions", json={})
        assert created.status_code == 201
        sid, secret = created.json()["id"], created.json()["secret"]
        for words in examples:
            method, url = words[words.index("-X") + 1], words[words.index("-X") + 2]
            path = url.replace("$API", "").replace("$SID", sid)
            headers = {"X-Session-Secret": secret} if "$S" in words else INSTRUCTOR if "$T" in words else {}
            text = words[words.index("-d") + 1] if "-d" in words else None
            if text is not None and "$RUN" in text:  # the session's latest run (the line before sets RUN)
                text = text.replace("$RUN", _latest_run(client, sid))
            body = json.loads(text.replace("$SID", sid)) if text is not None else None
            answer = client.request(method, path, headers=headers, json=body)
            assert answer.status_code < 300, f"{method} {path}: {answer.status_code} {answer.text[:300]}"
            if path.endswith("/check"):  # the lab step's own run, loaded and run by the lines before
                assert answer.json()["passed"] is True, answer.text
            assert not re.search(r"\$[A-Z]", path)


def test_the_rest_page_has_the_instructors_lines() -> None:
    lines = [" ".join(w) for w in _examples() if "$T" in w]
    for route in ("/class ", "/class/push", "/class/freeze", "/class/names/", "/class/results.csv"):
        assert any(route in line + " " for line in lines), route


def test_the_cli_page_command_list_is_the_parsers() -> None:
    import argparse

    from app.cli import build_parser

    section = CLI_PAGE.read_text()
    block = section[section.index("```") + 3: section.index("```", section.index("```") + 3)]
    listed = {line.split()[1] for line in block.splitlines() if line.startswith("mmlab ")}
    action = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert listed == set(action.choices), (sorted(set(action.choices) - listed), sorted(listed - set(action.choices)))

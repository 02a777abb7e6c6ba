"""The OpenAPI schema against the server: schemathesis (every phase, the stateful one included, every check).

Starts a server in this process (loopback, REST only, caps raised so that the run tests validation rather
than the queue) and runs the ``schemathesis`` CLI on its ``/openapi.json`` with the instructor token,
``--max-examples`` per operation. Operations that are open to anyone by design are listed in
``ANONYMOUS_BY_DESIGN`` (SECURITY.md says why): their ST401 reports (a request without credentials answered)
are counted apart, as the design. Prints schemathesis's summary, then one line: test cases, 5xx answers,
check failures, and each failure.

    pip install -e ".[test,bench]"   # schemathesis
    python bench/schemathesis_run.py [--examples 60] [--max-time 900]
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench._harness import TOKEN, running_server
from bench._options import positive

ANONYMOUS_BY_DESIGN = {
    "POST /sessions": "anyone who reaches the port opens a session of their own (capped per client)",
    "POST /scenarios/run": "a headless run is anyone's (capped per client, bounded by the CPU budget)",
    "POST /sweeps": "a gain sweep is anyone's (capped per client)",
    "POST /identify": "an identification of uploaded logs is anyone's (stored runs need their session's secret)",
    "GET /sessions": "lists the sessions whose secrets are sent: any secret is a valid credential of its own",
    "DELETE /sessions/{session_id}": "leaving a session that no longer exists answers 404 before any credential",
    "POST /sweeps/{sweep_id}/resume": "a sweep's state is checked before its credentials: 409 names the state",
}
"""Operations open without credentials (or that answer about a resource before asking for them), and why."""


def failures(out: str) -> tuple[list[str], list[str]]:
    """(check failures, failures that are the design) from schemathesis's report: ``"OPERATION: ST... message"``;
    a request without credentials accepted by an operation of ``ANONYMOUS_BY_DESIGN`` is the design."""
    found, designed = [], []
    operation = ""
    for line in out.splitlines():
        head = re.match(r"^_{3,} (.+?) _{3,}$", line)
        if head:
            operation = head.group(1)
        elif line.startswith("- ST"):
            entry = f"{operation}: {line[2:]}"
            (designed if operation in ANONYMOUS_BY_DESIGN and line.startswith("- ST401") else found).append(entry)
    return found, designed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--examples", type=positive(int, 10_000), default=60, help="examples per operation and phase")
    parser.add_argument("--max-time", type=positive(float, 7200.0), default=900.0, help="time budget (s)")
    args = parser.parse_args()
    cli = shutil.which("schemathesis") or str(Path(sys.executable).with_name("schemathesis"))
    with running_server(console=False, max_sessions=200, max_sessions_per_client=200, max_jobs=1000,
                        max_jobs_per_client=1000, work_queue=1000) as (base, _), \
            tempfile.TemporaryDirectory(prefix="mmlab-st-") as tmp:
        command = [cli, "--no-color", "run", f"{base}/openapi.json",
                   "--phases", "examples,coverage,fuzzing,stateful", "--checks", "all",
                   "-n", str(int(args.examples)), "--max-time", str(int(args.max_time)), "--request-timeout", "60",
                   "-H", f"Authorization: Bearer {TOKEN}", "--seed", "1"]
        done = subprocess.run(command, capture_output=True, text=True, cwd=tmp)
    out = done.stdout + done.stderr
    summary = out[out.find("=== SUMMARY"):] if "=== SUMMARY" in out else out[-4000:]
    failed = [line for line in out.splitlines() if re.match(r"^_{3,} .+ _{3,}$|^- ST\d+ |^    `\{", line)]
    print("\n".join(line[:200] for line in failed))  # each failing operation, its checks and the server's answer
    print(summary)
    cases = re.search(r"(\d+) generated", out)
    server_errors = len(re.findall(r"^\[5\d\d\]", out, flags=re.MULTILINE))
    found, designed = failures(out)
    print(f"schemathesis: {cases.group(1) if cases else '?'} test cases, {server_errors} 5xx answers, {len(found)} check "
          f"failures, {len(designed)} more that are the design (anonymous by design: {', '.join(ANONYMOUS_BY_DESIGN)})")
    for entry in found:
        print(f"    {entry}")
    return 0 if not found and not server_errors else 1


if __name__ == "__main__":
    raise SystemExit(main())

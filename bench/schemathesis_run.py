"""The OpenAPI schema against the server: schemathesis (every phase, the stateful one included, every check).

Starts a server in this process (loopback, REST only, caps raised so that the run tests validation rather
than the queue) and runs the ``schemathesis`` CLI on its ``/openapi.json`` with the instructor token,
``--max-examples`` per operation. Generated requests honour the rules the schema declares beyond JSON Schema
(``x-mmlab-rules``, see ``bench/schemathesis_hooks.py``), and only those. Every response must arrive within
``--max-response-time`` (default: the server's ``sync_timeout``, the time a short run's request waits for
its run by design, plus ``SLACK_S``). Operations that are open to anyone by design are listed in
``ANONYMOUS_BY_DESIGN`` (SECURITY.md says why): their ST401 reports (a request without credentials answered)
are counted apart, as the design. Prints schemathesis's summary, then one line: test cases, 5xx answers,
check failures, and each failure.

    pip install -e ".[test,bench]"   # schemathesis
    python bench/schemathesis_run.py [--examples 60] [--max-time 900]
"""

from __future__ import annotations

import argparse
import os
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
DELETE_KEEPS_A_RECORD = {
    "DELETE /jobs/": "DELETE /jobs/{id} cancels a job; its record stays readable (status 'cancelled', the run so far)",
}
"""Stateful ST301 reports (a resource readable after its DELETE) that are the design, and why."""
SLACK_S = 10.0
"""Response time beyond the server's ``sync_timeout`` allowed (s): a request queued behind the work pool on
two shared cores."""
ROOT = Path(__file__).resolve().parent.parent


def failures(out: str) -> tuple[list[str], list[str]]:
    """(check failures, failures that are the design) from schemathesis's report: ``"OPERATION: ST... message"``;
    a request without credentials accepted by an operation of ``ANONYMOUS_BY_DESIGN`` is the design."""
    found, designed = [], []
    operation = ""
    pending: str | None = None  # an ST301 entry, judged by the DELETE its report names
    for line in out.splitlines():
        head = re.match(r"^_{3,} (.+?) _{3,}$", line)
        if pending is not None and ("deleted with" in line or head or line.startswith("- ST")):
            by_design = "deleted with" in line and any(f"`{d}" in line for d in DELETE_KEEPS_A_RECORD)
            (designed if by_design else found).append(pending)
            pending = None
            if by_design or "deleted with" in line:
                continue
        if head:
            operation = head.group(1)
        elif line.startswith("- ST301"):
            pending = f"{operation}: {line[2:]}"
        elif line.startswith("- ST"):
            entry = f"{operation}: {line[2:]}"
            (designed if operation in ANONYMOUS_BY_DESIGN and line.startswith("- ST401") else found).append(entry)
    if pending is not None:
        found.append(pending)
    return found, designed


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--examples", type=positive(int, 10_000), default=60, help="examples per operation and phase")
    parser.add_argument("--max-time", type=positive(float, 7200.0), default=900.0, help="time budget (s)")
    parser.add_argument("--max-response-time", type=positive(float, 600.0), default=None,
                        help=f"slowest response allowed (s; default: the server's sync_timeout + {SLACK_S:g})")
    parser.add_argument("--log", type=Path, default=None, help="write schemathesis's whole output (with each failure's "
                                                               "reproduction) to this file")
    args = parser.parse_args()
    cli = shutil.which("schemathesis") or str(Path(sys.executable).with_name("schemathesis"))
    with running_server(console=False, max_sessions=200, max_sessions_per_client=200, max_jobs=1000,
                        max_jobs_per_client=1000, work_queue=1000) as (base, app), \
            tempfile.TemporaryDirectory(prefix="mmlab-st-") as tmp:
        limit = args.max_response_time or app.state.settings.sync_timeout + SLACK_S
        command = [cli, "--no-color", "run", f"{base}/openapi.json",
                   "--phases", "examples,coverage,fuzzing,stateful", "--checks", "all",
                   "-n", str(int(args.examples)), "--max-time", str(int(args.max_time)), "--request-timeout", "60",
                   "--max-response-time", f"{limit:g}", "-H", f"Authorization: Bearer {TOKEN}", "--seed", "1"]
        env = {**os.environ, "SCHEMATHESIS_HOOKS": "bench.schemathesis_hooks",
               "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
        done = subprocess.run(command, capture_output=True, text=True, cwd=tmp, env=env)
    out = done.stdout + done.stderr
    if args.log is not None:
        args.log.write_text(out)
    summary = out[out.find("=== SUMMARY"):] if "=== SUMMARY" in out else out[-4000:]
    failed = [line for line in out.splitlines() if re.match(r"^_{3,} .+ _{3,}$|^- ST\d+ |^    `\{", line)]
    print("\n".join(line[:200] for line in failed))  # each failing operation, its checks and the server's answer
    print(summary)
    cases = re.search(r"(\d+) generated", out)
    server_errors = len(re.findall(r"^\[5\d\d\]", out, flags=re.MULTILINE))
    found, designed = failures(out)
    phases = re.findall(r"^\s*(✅|❌|⏭️?|🚫)\s*(Examples|Coverage|Fuzzing|Stateful)", summary, flags=re.MULTILINE)
    print("phases: " + ", ".join(f"{name} {mark}" for mark, name in phases) + f"; responses within {limit:g} s")
    print(f"schemathesis: {cases.group(1) if cases else '?'} test cases, {server_errors} 5xx answers, {len(found)} check "
          f"failures, {len(designed)} more that are the design (anonymous by design: {', '.join(ANONYMOUS_BY_DESIGN)}; "
          f"{'; '.join(DELETE_KEEPS_A_RECORD.values())})")
    for entry in found:
        print(f"    {entry}")
    return 0 if not found and not server_errors else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""The OpenAPI schema against the server: schemathesis (every phase, the stateful one included, every check).

Starts a server in this process (loopback, REST only, caps raised so that the run tests validation rather
than the queue) and runs the ``schemathesis`` CLI on its ``/openapi.json`` with the instructor token,
``--max-examples`` per operation. Operations that are open to anyone by design are listed in
``ANONYMOUS_BY_DESIGN`` (SECURITY.md says why): for them the check that a request without credentials is
refused is off. Prints schemathesis's summary and one line: test cases, 5xx answers, check failures.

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


def config(path: Path) -> None:
    lines = []
    for name in ANONYMOUS_BY_DESIGN:
        lines += ["[[operations]]", f'include-name = "{name}"', "checks.ignored_auth.enabled = false", ""]
    path.write_text("\n".join(lines))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--examples", type=positive(int, 10_000), default=60, help="examples per operation and phase")
    parser.add_argument("--max-time", type=positive(float, 7200.0), default=900.0, help="time budget (s)")
    args = parser.parse_args()
    cli = shutil.which("schemathesis") or str(Path(sys.executable).with_name("schemathesis"))
    with running_server(console=False, max_sessions=200, max_sessions_per_client=200, max_jobs=1000,
                        max_jobs_per_client=1000, work_queue=1000) as (base, _), \
            tempfile.TemporaryDirectory(prefix="mmlab-st-") as tmp:
        cfg = Path(tmp) / "schemathesis.toml"
        config(cfg)
        command = [cli, "--no-color", "--config-file", str(cfg), "run", f"{base}/openapi.json",
                   "--phases", "examples,coverage,fuzzing,stateful", "--checks", "all",
                   "-n", str(int(args.examples)), "--max-time", str(int(args.max_time)), "--request-timeout", "60",
                   "-H", f"Authorization: Bearer {TOKEN}", "--seed", "1"]
        done = subprocess.run(command, capture_output=True, text=True, cwd=tmp)
    out = done.stdout + done.stderr
    summary = out[out.find("=== SUMMARY"):] if "=== SUMMARY" in out else out[-4000:]
    print(summary)
    cases = re.search(r"(\d+) generated", out)
    server_errors = len(re.findall(r"^\[5\d\d\]", out, flags=re.MULTILINE))
    failures = re.search(r"(\d+) found (\d+) unique failures", out)
    print(f"schemathesis: {cases.group(1) if cases else '?'} test cases, {server_errors} 5xx answers, "
          f"{failures.group(2) if failures else 0} check failures (exit {done.returncode}); anonymous by design: "
          f"{', '.join(ANONYMOUS_BY_DESIGN)}")
    return 0 if done.returncode == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())

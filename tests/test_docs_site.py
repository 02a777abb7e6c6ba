"""The documentation site builds as `make docs` builds it: mkdocs with every warning an error, offline, and its
pages load nothing from another host.

mkdocs and mkdocstrings are in the test extra, so a missing install fails here instead of skipping.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _build(config: Path, site: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config), "-d", str(site)],
                          cwd=config.parent, capture_output=True, text=True, timeout=300)


def test_the_site_builds_strictly(tmp_path: Path) -> None:
    out = _build(ROOT / "mkdocs.yml", tmp_path / "site")
    assert out.returncode == 0, out.stderr[-3000:]
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    for name in ("robot.model.dynamics.DynamicsModel", "sim.scenario.Scenario", "sim.simulation.run_scenario"):
        assert f'id="{name}"' in api, f"the API reference has no entry for {name}"
    where = (tmp_path / "site" / "architecture" / "index.html").read_text()
    assert 'id="where-is-x"' in where
    remote = {m for page in (tmp_path / "site").rglob("*.html")
              for m in re.findall(r'(?:src|href)="(https?://[^"]+\.(?:js|css))"', page.read_text())}
    assert remote == set(), "the pages load scripts or styles from another host (the site must read offline)"


def test_a_broken_link_fails_the_strict_build(tmp_path: Path) -> None:
    """The check itself: the same strict settings refuse a page linking a page that does not exist (``-q`` would
    hide the warning from the strict count, so the build runs without it)."""
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "index.md").write_text("# Home\n\n[gone](missing.md)\n")
    (tmp_path / "mkdocs.yml").write_text("site_name: t\nstrict: true\nnav:\n  - Home: index.md\n")
    out = _build(tmp_path / "mkdocs.yml", tmp_path / "site")
    assert out.returncode != 0
    assert "missing.md" in out.stderr

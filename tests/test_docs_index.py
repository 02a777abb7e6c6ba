"""The docs stay true to the tree: the architecture page's "where is X" index names modules that exist, the docs
index links every page, and every relative link of the README and of docs/ resolves (to a file, and to a heading
when it names one).

A renamed or removed module fails here until the index says its new name.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
ARCHITECTURE = DOCS / "architecture.md"
INDEX = DOCS / "index.md"

PATH = re.compile(r"^(?:robot|sim|experiments|app|bench|tests|frontend_assets|examples)/[\w./-]*$")
"""A repository path as the index writes it: a top-level package or folder, then a file or a folder (trailing /)."""

LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")
"""The target of a markdown link (not an image)."""


def _without_code(text: str) -> str:
    """The text less its fenced blocks and inline code spans (links shown as code are not links)."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def _section(text: str, heading: str) -> str:
    start = text.index(f"\n## {heading}\n")
    end = text.find("\n## ", start + 1)
    return text[start: end if end >= 0 else len(text)]


def index_paths(text: str) -> list[str]:
    """Every repository path written in code spans in the "Where is X" section of ``text``."""
    return [span for span in re.findall(r"`([^`\n]+)`", _section(text, "Where is X")) if PATH.match(span)]


def missing_paths(paths: list[str], root: Path = ROOT) -> list[str]:
    """The paths that do not exist under ``root`` (a path ending in / must be a folder)."""
    return [p for p in paths if not ((root / p).is_dir() if p.endswith("/") else (root / p).is_file())]


def slug(heading: str) -> str:
    """A heading's anchor as mkdocs (toc) and GitHub both write it for the headings used here."""
    text = re.sub(r"[^\w\s-]", "", heading.replace("`", "")).strip().lower()
    return re.sub(r"[\s]+", "-", text)


def anchors(page: Path) -> set[str]:
    headings = re.findall(r"^#{1,6} (.+?)\s*$", re.sub(r"^```.*?^```", "", page.read_text(), flags=re.S | re.M), re.M)
    return {slug(h) for h in headings}


def broken_links(page: Path) -> list[str]:
    """``target: why`` for each relative link of ``page`` that leads nowhere."""
    broken = []
    for target in LINK.findall(_without_code(page.read_text())):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        file_part, _, anchor = target.partition("#")
        dest = (page.parent / file_part).resolve() if file_part else page
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target}: no heading #{anchor} in {dest.name}")
    return broken


def test_every_module_the_index_names_exists() -> None:
    paths = index_paths(ARCHITECTURE.read_text())
    assert len(paths) >= 80, f"the index names only {len(paths)} paths"
    assert missing_paths(paths) == []


def test_the_index_answers_a_newcomers_questions_in_one_step() -> None:
    """Each concept's row names its module (the questions a maintainer found took two steps or none)."""
    rows = {line.split("|")[1].strip(): line for line in _section(ARCHITECTURE.read_text(), "Where is X").splitlines()
            if line.startswith("| ") and not line.startswith("| concept")}
    expected = {
        "the nine validation tests": "experiments/validation.py",
        "`LiveSession` (the one session class)": "app/lab/session.py",
        "the Katana driver": "robot/hardware/katana.py",
        "ITAE, IAE, ISE, settling time, overshoot": "sim/metrics.py",
        "the gains route (and every live-session route)": "app/api/sessions.py",
        "the kernel (numba)": "sim/kernel/",
        "the closed-form dynamics (generated)": "sim/kernel/closed_form_generated.py",
        "every robot number (the params file)": "robot/params/mobile_manipulator.yaml",
        "URDF generation (the one geometry)": "robot/description/urdf.py",
        "the fair protocol": "experiments/fair_protocol.py",
        "identification": "experiments/identification/",
        "guided labs": "app/lab/labs.py",
        "the class view": "frontend_assets/class.html",
        "the freeze (423 while the class is frozen)": "app/api/dependencies.py",
        "the work budget": "app/lab/budget.py",
        "spill (a job's samples to files as it runs)": "app/lab/spill.py",
    }
    for concept, path in expected.items():
        assert concept in rows, f"no row for {concept!r}"
        assert f"`{path}`" in rows[concept], f"{concept!r} does not name {path}"


def test_a_stale_name_is_caught(tmp_path: Path) -> None:
    """The check itself: an index naming a module that is not there fails, one that is there passes."""
    (tmp_path / "sim" / "kernel").mkdir(parents=True)
    (tmp_path / "sim" / "metrics.py").write_text("")
    text = "# A\n\n## Where is X\n\n| ITAE | `sim/metrics.py` |\n| loop | `sim/kernel/loop.py`, `sim/kernel/` |\n\n## Next\n`sim/x.py`\n"
    paths = index_paths(text)
    assert paths == ["sim/metrics.py", "sim/kernel/loop.py", "sim/kernel/"]
    assert missing_paths(paths, tmp_path) == ["sim/kernel/loop.py"]
    assert missing_paths(["sim/metrics.py/"], tmp_path) == ["sim/metrics.py/"]


def test_the_docs_index_links_every_page_and_each_exists() -> None:
    linked = {target.partition("#")[0] for target in LINK.findall(_without_code(INDEX.read_text()))
              if not re.match(r"^[a-z]+:", target)}
    assert linked, "docs/index.md links no page"
    assert [t for t in sorted(linked) if not (DOCS / t).is_file()] == []
    pages = {p.name for p in DOCS.glob("*.md")} - {"index.md"}
    assert sorted(pages - linked) == [], "pages the docs index does not link"


def test_every_relative_link_of_the_readme_and_the_docs_resolves() -> None:
    pages = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
    broken = {page.name: b for page in pages if (b := broken_links(page))}
    assert broken == {}


def test_a_broken_link_is_caught(tmp_path: Path) -> None:
    (tmp_path / "b.md").write_text("# B\n\n## Known heading\n")
    page = tmp_path / "a.md"
    page.write_text("[ok](b.md) [ok](b.md#known-heading) [gone](c.md) [no](b.md#unknown) `[code](x.md)` "
                    "[web](https://example.org/x) [self](#top)\n\n# Top\n")
    assert broken_links(page) == ["c.md: no such file", "b.md#unknown: no heading #unknown in b.md"]

"""No hand-written function runs over 80 lines unless its docstring says why ("Long on purpose: ...").

Read with ``ast``. Left out: ``sim/kernel/`` and ``sim/plants/robot_loop.py`` (the numba kernel and the
hardware loop, kept whole while the control law is shared between them).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 80
TOPS = ("robot", "sim", "experiments", "app", "bench", "examples")
EXEMPT = ("sim/kernel/closed_form_generated.py",)  # generated code: sim/kernel/closed_form_gen.py writes it
REASON = "Long on purpose:"


def long_functions(root: Path = ROOT, tops: tuple[str, ...] = TOPS, exempt: tuple[str, ...] = EXEMPT) -> list[str]:
    """``file:line name (N lines)`` for every function longer than :data:`MAX_LINES` without a stated reason."""
    found = []
    for top in tops:
        for path in sorted((root / top).rglob("*.py")) if (root / top).is_dir() else []:
            rel = path.relative_to(root).as_posix()
            if rel.startswith(exempt):
                continue
            for node in ast.walk(ast.parse(path.read_text(), filename=rel)):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_LINES and REASON not in (ast.get_docstring(node) or ""):
                        found.append(f"{rel}:{node.lineno} {node.name} ({lines} lines)")
    return found


def test_no_function_is_too_long_without_a_reason() -> None:
    found = long_functions()
    assert not found, f"functions over {MAX_LINES} lines (split them, or say why in the docstring):\n" + "\n".join(found)


def test_the_length_check_sees_a_long_function(tmp_path: Path) -> None:
    """A function of 81 lines is flagged; the same with a reason, one of 80 lines, or one in an exempt folder is not."""
    body = "".join(f"    x{i} = {i}\n" for i in range(79))
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text(f"def long():\n{body}    return 0\n\n\ndef short():\n{body}\n")
    (pkg / "b.py").write_text(f'def reasoned():\n    """Long on purpose: one loop."""\n{body}    return 0\n')
    (pkg / "kernel").mkdir()
    (pkg / "kernel" / "c.py").write_text(f"def long():\n{body}    return 0\n")
    assert long_functions(tmp_path, ("pkg",), ("pkg/kernel/",)) == ["pkg/a.py:1 long (81 lines)"]

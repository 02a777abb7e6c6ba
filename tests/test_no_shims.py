"""No shims, no circles: every imported name comes from its home, and no modules import each other.

Read with ``ast`` like :mod:`tests.test_layers`. For every ``from X import name`` in the tree, where
``X`` is one of the project's modules, ``name`` must be *defined* in ``X`` (a ``def``, a ``class``, an
assignment, or a submodule of the package ``X``), not merely imported there. The one exception is a
curated package ``__init__``: a name it lists in ``__all__`` is the package's public surface, and may
be imported from the package. Second, the graph of module imports (module level, functions and
``TYPE_CHECKING`` blocks alike) has no cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOPS = ("robot", "sim", "experiments", "app", "bench", "tests", "examples")
"""The folders whose modules are checked (and may be imported from)."""


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules(root: Path, tops: tuple[str, ...] = TOPS) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under the checked folders."""
    found: dict[str, Path] = {}
    for top in tops:
        if (root / top).is_dir():
            for path in sorted((root / top).rglob("*.py")):
                found[_module_name(path, root)] = path
    return found


def _resolve(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    """The absolute module a ``from ... import`` names (relative imports resolved)."""
    if not node.level:
        return node.module or ""
    package = module.split(".") if is_package else module.split(".")[:-1]
    base = package[: len(package) - node.level + 1]
    return ".".join([*base, *([node.module] if node.module else [])])


def _targets(target: ast.expr) -> list[str]:
    if isinstance(target, ast.Name):
        return [target.id]
    if isinstance(target, ast.Tuple | ast.List):
        return [n for t in target.elts for n in _targets(t)]
    if isinstance(target, ast.Starred):
        return _targets(target.value)
    return []


def _defined(tree: ast.Module) -> set[str]:
    """Names a module binds itself at module level (``def``, ``class``, assignment, ``for``, ``with``), in any branch."""
    names: set[str] = set()

    def visit(body: list[ast.stmt]) -> None:
        for node in body:
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                names.add(node.name)
            elif isinstance(node, ast.Assign):
                names.update(n for t in node.targets for n in _targets(t))
            elif isinstance(node, ast.AnnAssign | ast.AugAssign):
                names.update(_targets(node.target))
            elif isinstance(node, ast.For | ast.AsyncFor):
                names.update(_targets(node.target))
                visit(node.body + node.orelse)
            elif isinstance(node, ast.With | ast.AsyncWith):
                names.update(n for item in node.items if item.optional_vars for n in _targets(item.optional_vars))
                visit(node.body)
            elif isinstance(node, ast.If | ast.While):
                visit(node.body + node.orelse)
            elif isinstance(node, ast.Try):
                visit(node.body + node.orelse + node.finalbody + [s for h in node.handlers for s in h.body])
            if isinstance(node, ast.stmt):
                for sub in ast.walk(node):
                    if isinstance(sub, ast.NamedExpr):
                        names.update(_targets(sub.target))

    visit(tree.body)
    return names


def _public_all(tree: ast.Module) -> set[str]:
    """The names a module lists in a literal ``__all__``."""
    for node in tree.body:
        if isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets) and node.value is not None:
                try:
                    return set(ast.literal_eval(node.value))
                except ValueError:
                    return set()
    return set()


def _imports(tree: ast.Module, module: str, is_package: bool) -> list[tuple[int, str, str | None]]:
    """(line, module, name or None) of every import anywhere in the file; ``name`` for ``from X import name``."""
    out: list[tuple[int, str, str | None]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(node, module, is_package)
            out += [(node.lineno, base, a.name) for a in node.names]
    return out


def _parse(modules: dict[str, Path]) -> dict[str, ast.Module]:
    return {name: ast.parse(path.read_text(), filename=str(path)) for name, path in modules.items()}


def _index(root: Path, tops: tuple[str, ...]) -> tuple[dict[str, Path], dict[str, ast.Module], dict[str, set[str]],
                                                        dict[str, set[str]]]:
    """(module -> file, module -> tree, module -> names it defines, package -> its curated ``__all__``)."""
    modules = _modules(root, tops)
    trees = _parse(modules)
    defined = {name: _defined(tree) for name, tree in trees.items()}
    curated = {name: _public_all(tree) for name, tree in trees.items() if modules[name].name == "__init__.py"}
    return modules, trees, defined, curated


def shims(root: Path = ROOT, tops: tuple[str, ...] = TOPS) -> list[str]:
    """``file:line from X import name`` for every name imported from a module that does not define it."""
    modules, trees, defined, curated = _index(root, tops)
    bad: list[str] = []
    for name, tree in trees.items():
        for line, source, imported in _imports(tree, name, modules[name].name == "__init__.py"):
            if imported is None or imported == "*" or source not in modules:
                continue
            if imported in defined[source] or f"{source}.{imported}" in modules:
                continue
            if imported in curated.get(source, set()):
                continue
            bad.append(f"{modules[name].relative_to(root)}:{line} from {source} import {imported}")
    return sorted(set(bad))


def _module_aliases(tree: ast.Module, module: str, is_package: bool, modules: dict[str, Path]) -> dict[str, str]:
    """Local name -> project module, for ``import a.b as c``, ``import a`` and ``from a import b`` (b a module)."""
    aliases: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.asname and a.name in modules:
                    aliases[a.asname] = a.name
                elif not a.asname and a.name.split(".")[0] in modules:
                    aliases[a.name.split(".")[0]] = a.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(node, module, is_package)
            for a in node.names:
                if f"{base}.{a.name}" in modules:
                    aliases[a.asname or a.name] = f"{base}.{a.name}"
    return aliases


def attribute_shims(root: Path = ROOT, tops: tuple[str, ...] = TOPS) -> list[str]:
    """``file:line module.name`` for every name read as an attribute of a project module that does not define it
    (``forms.csv_with_units`` where :mod:`forms` only imports it); assignments to module attributes are left alone."""
    modules, trees, defined, curated = _index(root, tops)
    bad: list[str] = []
    for name, tree in trees.items():
        aliases = _module_aliases(tree, name, modules[name].name == "__init__.py", modules)
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Load)):
                continue
            chain: list[str] = []
            value: ast.expr = node
            while isinstance(value, ast.Attribute):
                chain.insert(0, value.attr)
                value = value.value
            if not isinstance(value, ast.Name) or value.id not in aliases:
                continue
            target = aliases[value.id]
            while chain and f"{target}.{chain[0]}" in modules:  # a.b.c: walk down the submodules
                target = f"{target}.{chain.pop(0)}"
            if not chain or node.attr != chain[0] or len(chain) != 1:
                continue  # judged once, at the attribute right after the last module
            attr = chain[0]
            if attr in defined[target] or attr in curated.get(target, set()) or attr.startswith("__"):
                continue
            bad.append(f"{modules[name].relative_to(root)}:{node.lineno} {target}.{attr}")
    return sorted(set(bad))


def listed_re_exports(root: Path = ROOT, tops: tuple[str, ...] = TOPS) -> list[str]:
    """``module: name`` for every name a plain module (not a package ``__init__``) lists in ``__all__`` without defining it."""
    modules = _modules(root, tops)
    bad: list[str] = []
    for name, tree in _parse(modules).items():
        if modules[name].name == "__init__.py":
            continue
        defined = _defined(tree)
        bad += [f"{name}: {n}" for n in sorted(_public_all(tree)) if n not in defined and f"{name}.{n}" not in modules]
    return bad


def _graph(root: Path, tops: tuple[str, ...]) -> dict[str, set[str]]:
    """Module -> the project modules it imports (a ``from package import submodule`` counts the submodule)."""
    modules = _modules(root, tops)
    trees = _parse(modules)
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, tree in trees.items():
        for _, source, imported in _imports(tree, name, modules[name].name == "__init__.py"):
            if imported is not None and f"{source}.{imported}" in modules:
                graph[name].add(f"{source}.{imported}")
            elif source in modules:
                graph[name].add(source)
    for name in graph:
        graph[name].discard(name)
    return graph


def _inside(package: str, module: str) -> bool:
    return module.startswith(package + ".")


def cycles(root: Path = ROOT, tops: tuple[str, ...] = TOPS) -> list[list[str]]:
    """Every strongly connected group of two or more modules (Tarjan), each sorted.

    A package ``__init__`` importing its own submodules is not a cycle edge (the package is their
    namespace; a submodule importing a sibling loads the ``__init__`` first, which is normal).
    """
    graph = _graph(root, tops)
    for name, edges in graph.items():
        graph[name] = {m for m in edges if not _inside(name, m) and not _inside(m, name)}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []
    counter = 0

    def strongconnect(v: str) -> None:
        nonlocal counter
        work = [(v, iter(sorted(graph[v])))]
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        while work:
            node, edges = work[-1]
            advanced = False
            for w in edges:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    advanced = True
                    break
                if w in on_stack:
                    low[node] = min(low[node], index[w])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                group = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    group.append(w)
                    if w == node:
                        break
                if len(group) > 1:
                    groups.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    return sorted(groups)


def test_no_name_is_imported_through_a_re_export() -> None:
    bad = shims()
    assert not bad, "names imported from a module that only re-exports them:\n" + "\n".join(bad)


def test_no_name_is_read_through_a_re_export() -> None:
    bad = attribute_shims()
    assert not bad, "names read as attributes of a module that only imports them:\n" + "\n".join(bad)


@pytest.mark.parametrize(("files", "expected"), [
    ({"pkg/shim.py": "from pkg.home import Thing\n", "pkg/user.py": "from pkg import shim\n\nx = shim.Thing\n"},
     ["pkg/user.py:3 pkg.shim.Thing"]),
    ({"pkg/shim.py": "from pkg.home import Thing\n", "pkg/user.py": "import pkg.shim as s\n\ndef f():\n    return s.Thing()\n"},
     ["pkg/user.py:4 pkg.shim.Thing"]),
    ({"pkg/shim.py": "from pkg.home import Thing\n", "pkg/user.py": "import pkg.shim\n\nx = pkg.shim.Thing\n"},
     ["pkg/user.py:3 pkg.shim.Thing"]),
    ({"pkg/user.py": "from pkg import home\n\nx = home.Thing.__name__, home.LIMIT\nhome.OTHER = 1\n"}, []),
])
def test_the_attribute_check_sees_a_re_export(tmp_path: Path, files: dict[str, str], expected: list[str]) -> None:
    """A name read off a module that only imports it is flagged (by alias, ``from`` import or dotted path);
    a name the module defines, an attribute of that name, and an assignment to the module pass."""
    root = _tree(tmp_path, {**HOME, **files})
    assert attribute_shims(root, ("pkg",)) == expected


def test_no_plain_module_re_exports_in_its_all() -> None:
    bad = listed_re_exports()
    assert not bad, "names in a module's __all__ that it only imports:\n" + "\n".join(bad)


def test_the_all_check_sees_a_listed_re_export(tmp_path: Path) -> None:
    """A plain module listing an imported name in ``__all__`` is flagged; a package ``__init__`` doing so is not."""
    root = _tree(tmp_path, {**HOME, "pkg/__init__.py": "from pkg.home import LIMIT\n__all__ = ['LIMIT']\n",
                            "pkg/shim.py": "from pkg.home import Thing\n\ndef f():\n    pass\n\n__all__ = ['Thing', 'f']\n"})
    assert listed_re_exports(root, ("pkg",)) == ["pkg.shim: Thing"]


def test_no_modules_import_each_other() -> None:
    found = cycles()
    assert not found, "import cycles:\n" + "\n".join(" <-> ".join(group) for group in found)


def _tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        f = root / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    return root


HOME = {"pkg/__init__.py": "", "pkg/home.py": "class Thing:\n    pass\n\nLIMIT = 3\n"}


@pytest.mark.parametrize(("files", "expected"), [
    ({"pkg/user.py": "from pkg.home import Thing, LIMIT\n"}, []),
    ({"pkg/shim.py": "from pkg.home import Thing\n", "pkg/user.py": "from pkg.shim import Thing\n"},
     ["pkg/user.py:1 from pkg.shim import Thing"]),
    ({"pkg/shim.py": "from .home import Thing\n__all__ = ['Thing']\n", "pkg/user.py": "def f():\n    from .shim import Thing\n"},
     ["pkg/user.py:2 from pkg.shim import Thing"]),
    ({"pkg/__init__.py": "from pkg.home import Thing\n", "pkg/user.py": "from pkg import Thing\n"},
     ["pkg/user.py:1 from pkg import Thing"]),
    ({"pkg/__init__.py": "from pkg.home import Thing\n__all__ = ['Thing']\n", "pkg/user.py": "from pkg import Thing, home\n"}, []),
    ({"pkg/user.py": "try:\n    from pkg.home import Thing\nexcept ImportError:\n    Thing = None\n",
      "pkg/other.py": "from pkg.user import Thing\n"}, []),
])
def test_the_shim_check_sees_a_re_export(tmp_path: Path, files: dict[str, str], expected: list[str]) -> None:
    """A name imported from a module that itself imports it is flagged, also relative, in a function, or listed in
    ``__all__`` of a plain module; a package ``__init__`` passes only for names in its ``__all__``."""
    root = _tree(tmp_path, {**HOME, **files})
    assert shims(root, ("pkg",)) == expected


@pytest.mark.parametrize(("files", "expected"), [
    ({"pkg/a.py": "from pkg.home import Thing\n", "pkg/b.py": "import pkg.a\n"}, []),
    ({"pkg/a.py": "from pkg import b\n", "pkg/b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.a import X\n"},
     [["pkg.a", "pkg.b"]]),
    ({"pkg/a.py": "import pkg.b\n", "pkg/b.py": "def f():\n    from .c import y\n", "pkg/c.py": "from pkg.a import z\n"},
     [["pkg.a", "pkg.b", "pkg.c"]]),
    ({"pkg/__init__.py": "from pkg.home import Thing\n__all__ = ['Thing']\n", "pkg/a.py": "from pkg import Thing\n"}, []),
])
def test_the_cycle_check_sees_a_circle(tmp_path: Path, files: dict[str, str], expected: list[list[str]]) -> None:
    """Two modules importing each other (also only for type hints, or through a function) are a cycle; a
    package's ``__init__`` and its own submodules are not."""
    root = _tree(tmp_path, {**HOME, **files})
    assert cycles(root, ("pkg",)) == expected

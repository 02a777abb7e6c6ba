"""The control-law language: a few assignments ending in ``tau = ...``, checked and turned into scalar code.

The text is parsed by Python's ``ast`` and every node is checked against a whitelist (names, functions,
operators, constant indices, bounded exponents, size and depth). The checked tree is then emitted as
straight-line scalar Python for numba, one line per element of every intermediate (vectors have ``n``
elements, matrices ``n x n``), so the law allocates nothing and runs at the kernel's speed. Only text
made here is ever compiled: the student's names never reach the code (their values are bound to
numbered temporaries), numbers appear as ``repr(float)``; nothing of the law's text is evaluated.
"""

from __future__ import annotations

import ast
import math
import re
import warnings
from dataclasses import dataclass, field

from sim.kernel.custom_control import LAW_MATRICES, LAW_ROWS, NEED_G, NEED_H, NEED_M

MAX_TEXT = 4000
"""Longest law (characters)."""
MAX_STATEMENTS = 40
MAX_NODES = 600
"""Most syntax-tree nodes of a law."""
MAX_DEPTH = 40
"""Deepest nesting of the syntax tree."""
MAX_EXPONENT = 16.0
"""Largest |p| of ``x ** p`` (p a number)."""
MAX_LINES = 400
"""Most generated scalar lines (the law's size once vectors and matrices are expanded)."""
IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,31}\Z")

INPUTS = {
    "q": "measured positions (rad; m and rad for the base's path and heading)",
    "qd": "measured velocities (rad/s; m/s)",
    "q_ref": "reference positions",
    "qd_ref": "reference velocities",
    "qdd_ref": "reference accelerations",
    "e": "position error q_ref - q",
    "de": "velocity error qd_ref - qd",
    "kp": "the scenario's proportional gains (per axis)",
    "kd": "the scenario's derivative gains (per axis)",
    "u_max": "actuator torque limits (N*m; inf where none)",
    "friction": "the model's viscous friction coefficients (per axis; friction * qd is its torque)",
}
MATRICES = {"B": "input matrix: generalized force = B u", "Binv": "its inverse: u = Binv tau"}
SCALARS = {"t": "time (s)", "pi": "3.14159...", "n": "number of axes"}
MODEL = {"M": "M(q): the model's mass matrix (armature included)",
         "h": "h(q, qd): the model's bias C(q, qd) qd + G(q)",
         "G": "G(q): the model's gravity torques"}
ELEMENTWISE = ("sin", "cos", "tan", "tanh", "exp", "log", "sqrt", "abs", "sign")
FUNCTIONS = {**{f: "elementwise" for f in ELEMENTWISE},
             "clip": "clip(x, lo, hi), elementwise", "min": "min(a, b, ...), elementwise",
             "max": "max(a, b, ...), elementwise", "where": "where(cond, a, b), elementwise"}
RESERVED = set(INPUTS) | set(MATRICES) | set(SCALARS) | set(MODEL) | set(FUNCTIONS) | {"tau"}
_NUMPY = {"sin": "np.sin", "cos": "np.cos", "tan": "np.tan", "tanh": "np.tanh", "exp": "np.exp",
          "log": "np.log", "sqrt": "np.sqrt", "abs": "abs", "sign": "np.sign"}
_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
_COMPARE = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
_ALLOWED = (ast.Module, ast.Assign, ast.Name, ast.Load, ast.Store, ast.Constant, ast.BinOp, ast.UnaryOp,
            ast.BoolOp, ast.Compare, ast.Call, ast.Subscript, ast.Tuple, ast.List, ast.Expr,
            ast.Add, ast.Sub, ast.Mult, ast.Div, ast.MatMult, ast.Pow, ast.USub, ast.UAdd, ast.Not, ast.And,
            ast.Or, *_COMPARE)
_WHAT = {ast.Attribute: "attribute access (a.b)", ast.ListComp: "a comprehension", ast.SetComp: "a comprehension",
         ast.DictComp: "a comprehension", ast.GeneratorExp: "a comprehension", ast.Lambda: "a lambda",
         ast.For: "a loop", ast.While: "a loop", ast.AugAssign: "augmented assignment (write x = x + ...)",
         ast.FunctionDef: "a function definition", ast.Import: "an import", ast.ImportFrom: "an import",
         ast.IfExp: "an if-expression (use where(cond, a, b))", ast.If: "an if statement (use where)",
         ast.Starred: "unpacking", ast.Dict: "a dict", ast.Set: "a set", ast.JoinedStr: "a string",
         ast.Slice: "a slice (index with whole numbers)", ast.NamedExpr: "an assignment expression",
         ast.Mod: "the % operator", ast.FloorDiv: "the // operator", ast.BitXor: "^ (write ** for powers)"}


class LawError(ValueError):
    """A law that is refused: ``message`` at ``line``, ``column`` (1-based; 0 when not tied to a place)."""

    def __init__(self, message: str, line: int = 0, column: int = 0) -> None:
        self.message, self.line, self.column = message, line, column
        where = f"line {line}, column {column}: " if line else ""
        super().__init__(f"{where}{message}")


@dataclass
class _Value:
    """A checked expression: ``kind`` 's' scalar, 'v' vector (n), 'm' matrix (n x n), 'b'/'bv'/'bm' booleans;
    ``items`` the scalar expression of every element (row-major)."""

    kind: str
    items: list[str]

    @property
    def shape(self) -> str:
        return self.kind[-1] if self.kind.startswith("b") and len(self.kind) > 1 else ("s" if self.kind == "b" else self.kind)

    @property
    def boolean(self) -> bool:
        return self.kind.startswith("b")


_SHAPE_NAMES = {"s": "a number", "v": "a vector", "m": "a matrix"}


@dataclass
class CheckedLaw:
    """A law that passed every check: its generated source (function ``law``) and what it reads."""

    text: str
    n: int
    source: str
    needs: int
    """Model terms the law uses (a mask of :data:`sim.kernel.custom_control.NEED_M`, ...)."""
    reads: list[str] = field(default_factory=list)
    """The named quantities and model terms it reads (``t`` aside)."""


def _fail(node: ast.AST | None, message: str) -> LawError:
    if node is None:
        return LawError(message)
    return LawError(message, getattr(node, "lineno", 0), getattr(node, "col_offset", -1) + 1)


def parse_law(text: str) -> ast.Module:
    """The law's syntax tree after the size, depth and whitelist checks (LawError otherwise)."""
    if not isinstance(text, str) or not text.strip():
        raise LawError("the law is empty: write assignments ending in tau = ...")
    if len(text) > MAX_TEXT:
        raise LawError(f"the law has {len(text)} characters, more than the limit of {MAX_TEXT}")
    try:
        with warnings.catch_warnings():  # "invalid decimal literal" and the like: the checks below answer
            warnings.simplefilter("ignore", SyntaxWarning)
            tree = ast.parse(text, mode="exec")
    except SyntaxError as exc:
        raise LawError(f"syntax error: {exc.msg}", exc.lineno or 0, exc.offset or 0) from None
    except (RecursionError, MemoryError):
        raise LawError(f"the law is nested too deeply (limit {MAX_DEPTH})") from None
    except ValueError as exc:
        raise LawError(f"syntax error: {exc}") from None
    count = 0
    stack: list[tuple[ast.AST, int]] = [(tree, 0)]
    while stack:
        node, depth = stack.pop()
        count += 1
        if count > MAX_NODES:
            raise _fail(node, f"the law is too large: more than {MAX_NODES} terms")
        if depth > MAX_DEPTH:
            raise _fail(node, f"the law is nested too deeply (limit {MAX_DEPTH})")
        if not isinstance(node, _ALLOWED):
            what = _WHAT.get(type(node), type(node).__name__)
            raise _fail(node, f"{what} is not allowed in a control law")
        if isinstance(node, ast.Name) and (node.id.startswith("_") or not IDENTIFIER.match(node.id)):
            raise _fail(node, f"the name '{node.id[:40]}' is not allowed (names are letters, digits and _, "
                              "not starting with _)")
        stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))
    if len(tree.body) > MAX_STATEMENTS:
        raise _fail(tree.body[MAX_STATEMENTS], f"more than {MAX_STATEMENTS} statements")
    return tree


class _Emitter:
    """Checks the typed meaning of a parsed law and writes its scalar code."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.lines: list[str] = []
        self.env: dict[str, _Value] = {}
        self.loaded: set[str] = set()
        self.needs = 0
        self.count = 0

    def fresh(self, node: ast.AST, kind: str, exprs: list[str]) -> _Value:
        """Bind every element to a new temporary (so expressions never grow past one operation)."""
        self.count += 1
        names = []
        for i, e in enumerate(exprs):
            name = f"_t{self.count}_{i}"
            self.lines.append(f"    {name} = {e}")
            names.append(name)
        if len(self.lines) > MAX_LINES:
            raise _fail(node, f"the law is too large once its vectors and matrices are expanded "
                              f"(limit {MAX_LINES} scalar operations)")
        return _Value(kind, names)

    # ----- names --------------------------------------------------------
    def name(self, node: ast.Name) -> _Value:
        n, nm = self.n, node.id
        if nm in self.env:
            return self.env[nm]
        if nm in INPUTS:
            row = LAW_ROWS.index(nm)
            return self._load(nm, "v", [f"rows[{row}, {i}]" for i in range(n)])
        if nm in MATRICES:
            mat = LAW_MATRICES.index(nm)
            return self._load(nm, "m", [f"mats[{mat}, {i}, {j}]" for i in range(n) for j in range(n)])
        if nm == "t":
            return _Value("s", ["t"])
        if nm == "pi":
            return _Value("s", [repr(math.pi)])
        if nm == "n":
            return _Value("s", [repr(float(n))])
        if nm in MODEL:
            raise _fail(node, f"{nm} is a model function: write {MODEL[nm].split(':')[0]}")
        if nm in FUNCTIONS:
            raise _fail(node, f"{nm} is a function: call it, {nm}(...)")
        if nm == "tau":
            raise _fail(node, "tau is the law's result: it is written by the last line, not read")
        known = ", ".join(sorted(INPUTS) + sorted(MATRICES) + sorted(SCALARS))
        raise _fail(node, f"unknown name '{nm}' (assign it first, or use one of: {known})")

    def _load(self, nm: str, kind: str, items: list[str]) -> _Value:
        value = _Value(kind, [f"in_{nm}_{i}" for i in range(len(items))])
        if nm not in self.loaded:
            self.loaded.add(nm)
            self.lines[:0] = [f"    in_{nm}_{i} = {src}" for i, src in enumerate(items)]
        return value

    # ----- expressions --------------------------------------------------
    def expr(self, node: ast.AST) -> _Value:
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.UnaryOp):
            return self.unary(node)
        if isinstance(node, ast.BinOp):
            return self.binary(node)
        if isinstance(node, ast.Compare):
            return self.compare(node)
        if isinstance(node, ast.BoolOp):
            return self.boolean(node)
        if isinstance(node, ast.Call):
            return self.call(node)
        if isinstance(node, ast.Subscript):
            return self.subscript(node)
        if isinstance(node, ast.List):
            return self.vector(node)
        raise _fail(node, f"{type(node).__name__} is not allowed here")

    def constant(self, node: ast.Constant) -> _Value:
        v = node.value
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise _fail(node, "only numbers are allowed as constants")
        try:
            x = float(v)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            raise _fail(node, "a number too large to be finite")
        return _Value("s", [repr(x)])

    def unary(self, node: ast.UnaryOp) -> _Value:
        a = self.expr(node.operand)
        if isinstance(node.op, ast.Not):
            if not a.boolean:
                raise _fail(node, "'not' needs a condition (a comparison)")
            return self.fresh(node, a.kind, [f"not {x}" for x in a.items])
        if a.boolean:
            raise _fail(node, "a sign in front of a condition")
        if isinstance(node.op, ast.UAdd):
            return a
        return self.fresh(node, a.kind, [f"-{x}" for x in a.items])

    def _broadcast(self, node: ast.AST, a: _Value, b: _Value) -> tuple[str, list[tuple[str, str]]]:
        """Elementwise pairs of two operands (a number pairs with every element)."""
        sa, sb = a.shape, b.shape
        if sa == "s":
            return sb, [(a.items[0], y) for y in b.items]
        if sb == "s":
            return sa, [(x, b.items[0]) for x in a.items]
        if sa != sb:
            raise _fail(node, f"{_SHAPE_NAMES[sa]} and {_SHAPE_NAMES[sb]} do not combine elementwise (use @ for "
                              "matrix products)")
        return sa, list(zip(a.items, b.items, strict=True))

    def _expand(self, node: ast.AST, values: list[_Value]) -> tuple[str, list[list[str]]]:
        """Every value's elements at the one shape of the non-numbers among them (numbers repeat)."""
        shapes = {v.shape for v in values} - {"s"}
        if len(shapes) > 1:
            raise _fail(node, "a vector and a matrix do not combine elementwise")
        shape = shapes.pop() if shapes else "s"
        size = {"s": 1, "v": self.n, "m": self.n * self.n}[shape]
        return shape, [v.items * size if v.shape == "s" else v.items for v in values]

    def _numeric(self, node: ast.AST, *values: _Value) -> None:
        for v in values:
            if v.boolean:
                raise _fail(node, "a condition where a number is needed (use where(cond, a, b))")

    def binary(self, node: ast.BinOp) -> _Value:
        if isinstance(node.op, ast.Pow):
            return self.power(node)
        a, b = self.expr(node.left), self.expr(node.right)
        self._numeric(node, a, b)
        if isinstance(node.op, ast.MatMult):
            return self.matmul(node, a, b)
        if type(node.op) not in _BINARY:
            raise _fail(node, f"the operator {type(node.op).__name__} is not allowed")
        op = _BINARY[type(node.op)]
        shape, pairs = self._broadcast(node, a, b)
        return self.fresh(node, shape, [f"{x} {op} {y}" for x, y in pairs])

    def power(self, node: ast.BinOp) -> _Value:
        a = self.expr(node.left)
        self._numeric(node, a)
        p = node.right
        sign = 1.0
        if isinstance(p, ast.UnaryOp) and isinstance(p.op, ast.USub | ast.UAdd):
            sign = -1.0 if isinstance(p.op, ast.USub) else 1.0
            p = p.operand
        if not (isinstance(p, ast.Constant) and isinstance(p.value, int | float) and not isinstance(p.value, bool)):
            raise _fail(node.right, "the exponent of ** must be a number (like 2 or 0.5)")
        try:
            x = sign * float(p.value)
        except OverflowError:
            x = math.inf
        if not abs(x) <= MAX_EXPONENT:
            raise _fail(node.right, f"the exponent {p.value!r:.20} is too large (limit |p| <= {MAX_EXPONENT:g})")
        if x == int(x):
            e = int(x)
            return self.fresh(node, a.shape, [f"{v} ** {e}" if e >= 0 else f"1.0 / ({v} ** {-e})" for v in a.items])
        return self.fresh(node, a.shape, [f"{v} ** {x!r}" for v in a.items])

    def matmul(self, node: ast.BinOp, a: _Value, b: _Value) -> _Value:
        n = self.n
        if a.shape != "m" or b.shape == "s":
            raise _fail(node, f"@ needs a matrix on the left and a vector or matrix on the right, not "
                              f"{_SHAPE_NAMES[a.shape]} @ {_SHAPE_NAMES[b.shape]}")
        A = a.items
        if b.shape == "v":
            return self.fresh(node, "v", [" + ".join(f"{A[i * n + j]} * {b.items[j]}" for j in range(n))
                                          for i in range(n)])
        Bm = b.items
        return self.fresh(node, "m", [" + ".join(f"{A[i * n + k]} * {Bm[k * n + j]}" for k in range(n))
                                      for i in range(n) for j in range(n)])

    def compare(self, node: ast.Compare) -> _Value:
        if len(node.ops) != 1:
            raise _fail(node, "one comparison at a time (write (a < b) and (b < c))")
        a, b = self.expr(node.left), self.expr(node.comparators[0])
        self._numeric(node, a, b)
        shape, pairs = self._broadcast(node, a, b)
        op = _COMPARE[type(node.ops[0])]
        return self.fresh(node, "b" + ("" if shape == "s" else shape), [f"{x} {op} {y}" for x, y in pairs])

    def boolean(self, node: ast.BoolOp) -> _Value:
        values = [self.expr(v) for v in node.values]
        for v in values:
            if not v.boolean:
                raise _fail(node, "'and'/'or' join conditions (comparisons)")
        op = " and " if isinstance(node.op, ast.And) else " or "
        acc = values[0]
        for v in values[1:]:
            shape, pairs = self._broadcast(node, acc, v)
            acc = self.fresh(node, "b" + ("" if shape == "s" else shape), [f"({x}){op}({y})" for x, y in pairs])
        return acc

    def call(self, node: ast.Call) -> _Value:
        if not isinstance(node.func, ast.Name):
            raise _fail(node, "only the named functions can be called")
        fn = node.func.id
        if node.keywords:
            raise _fail(node, f"{fn}: no keyword arguments")
        if fn in MODEL:
            return self.model(node, fn)
        if fn not in FUNCTIONS:
            raise _fail(node, f"unknown function '{fn}'; the functions are {', '.join(FUNCTIONS)} and M, h, G")
        args = [self.expr(a) for a in node.args]
        if fn in _NUMPY:
            if len(args) != 1:
                raise _fail(node, f"{fn} takes one argument")
            self._numeric(node, *args)
            return self.fresh(node, args[0].shape, [f"{_NUMPY[fn]}({x})" for x in args[0].items])
        if fn == "where":
            if len(args) != 3 or not args[0].boolean:
                raise _fail(node, "where(cond, a, b): a condition, then two values")
            self._numeric(node, args[1], args[2])
            shape, pairs = self._broadcast(node, args[1], args[2])
            c = args[0]
            if c.shape != "s" and c.shape != shape and shape != "s":
                raise _fail(node, "where: the condition and the values have different shapes")
            if shape == "s" and c.shape != "s":
                shape, pairs = c.shape, [pairs[0]] * len(c.items)
            conds = c.items if c.shape != "s" else c.items * len(pairs)
            return self.fresh(node, shape, [f"{x} if {k} else {y}" for k, (x, y) in zip(conds, pairs, strict=True)])
        self._numeric(node, *args)
        if fn == "clip":
            if len(args) != 3:
                raise _fail(node, "clip(x, lo, hi) takes three arguments")
            shape, (xs, los, his) = self._expand(node, args)
            return self.fresh(node, shape, [f"min(max({a}, {lo}), {hi})" for a, lo, hi in zip(xs, los, his, strict=True)])
        if len(args) < 2:
            raise _fail(node, f"{fn}(a, b, ...) takes two or more arguments")
        acc = args[0]
        for v in args[1:]:
            shape, pairs = self._broadcast(node, acc, v)
            acc = self.fresh(node, shape, [f"{fn}({x}, {y})" for x, y in pairs])
        return acc

    def model(self, node: ast.Call, fn: str) -> _Value:
        want = ["q", "qd"] if fn == "h" else ["q"]
        got = [a.id if isinstance(a, ast.Name) else None for a in node.args]
        if got != want:
            raise _fail(node, f"the model is evaluated at the measured state: write {fn}({', '.join(want)})")
        n = self.n
        if fn == "M":
            self.needs |= NEED_M
            return self._load("M", "m", [f"mats[{LAW_MATRICES.index('M')}, {i}, {j}]"
                                         for i in range(n) for j in range(n)])
        self.needs |= NEED_H if fn == "h" else NEED_G
        return self._load(fn, "v", [f"rows[{LAW_ROWS.index(fn)}, {i}]" for i in range(n)])

    def _index(self, node: ast.AST, size: int) -> int:
        sign = 1
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            sign, node = -1, node.operand
        if not (isinstance(node, ast.Constant) and isinstance(node.value, int) and not isinstance(node.value, bool)):
            raise _fail(node, "an index must be a whole number (like 0 or -1)")
        i = sign * node.value
        if not -size <= i < size:
            raise _fail(node, f"index {i} is outside 0..{size - 1}")
        return i % size

    def subscript(self, node: ast.Subscript) -> _Value:
        a = self.expr(node.value)
        n = self.n
        idx = node.slice
        parts = idx.elts if isinstance(idx, ast.Tuple) else [idx]
        if not parts:
            raise _fail(node, "an index must be a whole number (like 0 or -1)")
        if a.shape == "s" or len(parts) > (2 if a.shape == "m" else 1):
            raise _fail(node, f"too many indices for {_SHAPE_NAMES[a.shape]}")
        kind = "b" if a.boolean else ""
        if a.shape == "v":
            return _Value(kind or "s", [a.items[self._index(parts[0], n)]])
        i = self._index(parts[0], n)
        if len(parts) == 2:
            return _Value(kind or "s", [a.items[i * n + self._index(parts[1], n)]])
        return _Value(kind + "v" if kind else "v", a.items[i * n : (i + 1) * n])

    def vector(self, node: ast.List) -> _Value:
        if len(node.elts) != self.n:
            raise _fail(node, f"a vector has one number per axis: {self.n} here, not {len(node.elts)}")
        items = []
        for e in node.elts:
            v = self.expr(e)
            if v.kind != "s":
                raise _fail(e, "a vector's elements are numbers")
            items.append(v.items[0])
        return _Value("v", items)

    # ----- statements ---------------------------------------------------
    def statement(self, node: ast.stmt, last: bool) -> None:
        if isinstance(node, ast.Expr):
            raise _fail(node, "a line must be an assignment (name = expression)")
        assert isinstance(node, ast.Assign)
        if len(node.targets) != 1 or not isinstance(node.targets[0], ast.Name):
            raise _fail(node, "assign to one plain name (name = expression)")
        target = node.targets[0].id
        if target == "tau" and not last:
            raise _fail(node, "tau is assigned once, by the last line")
        if target != "tau" and target in RESERVED:
            raise _fail(node.targets[0], f"'{target}' is a built-in name and cannot be assigned")
        if last and target != "tau":
            raise _fail(node, "the last line must be tau = ...")
        value = self.expr(node.value)
        if target == "tau":
            if value.boolean:
                raise _fail(node.value, "tau is a number per axis, not a condition (use where(cond, a, b))")
            if value.shape == "m":
                raise _fail(node.value, "tau is a vector (one generalized force per axis), not a matrix")
            items = value.items * self.n if value.shape == "s" else value.items
            self.lines.extend(f"    rows[{LAW_ROWS.index('tau')}, {i}] = {x}" for i, x in enumerate(items))
        else:
            self.env[target] = value


def check_law(text: str, n: int) -> CheckedLaw:
    """Check a law for ``n`` axes and generate its code (LawError naming line and column otherwise)."""
    tree = parse_law(text)
    if not tree.body:
        raise LawError("the law is empty: write assignments ending in tau = ...")
    em = _Emitter(n)
    for i, stmt in enumerate(tree.body):
        em.statement(stmt, i == len(tree.body) - 1)
    header = ["import numpy as np", "", "", "def law(t, rows, mats):"]
    source = "\n".join(header + em.lines) + "\n"
    return CheckedLaw(text=text, n=n, source=source, needs=em.needs, reads=sorted(em.loaded))

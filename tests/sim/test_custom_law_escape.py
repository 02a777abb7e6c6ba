"""Text a student can type that must not run as code: every escape attempt is refused by the checker,
with a message naming the problem and where it is; the laws a student should write pass."""

from __future__ import annotations

import pytest

from sim.custom_law.language import MAX_DEPTH, MAX_TEXT, LawError, check_law

ATTACKS = [
    ("tau = __import__('os')", "name '__import__'"),
    ("__import__('os').system('true')\ntau = e", "attribute access"),
    ("x = ().__class__\ntau = e", "attribute access"),
    ("x = q.__class__.__bases__\ntau = e", "attribute access"),
    ("x = [y for y in q]\ntau = e", "comprehension"),
    ("f = lambda z: z\ntau = e", "lambda"),
    ("x = 9 ** 9 ** 9\ntau = e", "exponent"),
    ("x = e ** 1000\ntau = e", "exponent"),
    ("x = e ** 1e400\ntau = e", "exponent"),
    ("tau = e * 1e999", "too large to be finite"),
    ("tau = " + " + ".join(["e"] * 100_000), "characters"),
    ("tau = " + " + ".join(["e"] * 700), "nested too deeply"),
    ("tau = max(" + ", ".join(["e"] * 700) + ")", "too large: more than"),
    ("tau = " + "(" * 300 + "e" + ")" * 300, "nested"),
    ("tau = " + "sin(" * 60 + "e" + ")" * 60, "nested too deeply"),
    ("tau = " + "-" * 80 + "e", "nested too deeply"),
    ("A = M(q)\n" + "A = A @ A @ A @ A\n" * 20 + "tau = A @ e", "once its vectors and matrices are expanded"),
    ("tau = foo", "unknown name 'foo'"),
    ("tau = eval('1')", "unknown function 'eval'"),
    ("tau = exec('1')", "unknown function 'exec'"),
    ("tau = open('/etc/passwd')", "unknown function 'open'"),
    ("tau = getattr(q, 'x')", "unknown function 'getattr'"),
    ("tau = globals()", "unknown function 'globals'"),
    ("import os\ntau = e", "an import"),
    ("from os import system\ntau = e", "an import"),
    ("def f():\n    pass\ntau = e", "a function definition"),
    ("for i in q:\n    pass\ntau = e", "a loop"),
    ("while True:\n    pass\ntau = e", "a loop"),
    ("x = 'a string'\ntau = e", "only numbers"),
    ("x = b'bytes'\ntau = e", "only numbers"),
    ("x = f'{q}'\ntau = e", "a string"),
    ("tau = q[0:2]", "a slice"),
    ("tau = q[kp[0]]", "whole number"),
    ("tau = q[7]", "outside"),
    ("tau = q[()]", "whole number"),
    ("tau = M(q)[0, 0, 0]", "too many indices"),
    ("tau = (e, e)", "not allowed"),
    ("tau = e is e", "not allowed"),
    ("tau = e if e in q else e", "not allowed"),
    ("tau = 1j * e", "only numbers"),
    ("tau = sin(x=q)", "keyword"),
    ("tau = sin(*q)", "unpacking"),
    ("tau = (x := e)", "assignment expression"),
    ("x = e if 1 else e\ntau = e", "where"),
    ("q = e\ntau = e", "built-in name"),
    ("sin = e\ntau = e", "built-in name"),
    ("_x = e\ntau = e", "not starting with _"),
    ("tau = M(q_ref) @ e", "measured state"),
    ("tau = M @ e", "model function"),
    ("x = e", "last line must be tau"),
    ("tau = e\ntau = de", "assigned once"),
    ("tau = e\nx = e", "assigned once"),
    ("x.y = e\ntau = e", "attribute access"),
    ("x[0] = 1\ntau = e", "one plain name"),
    ("tau += e", "augmented"),
    ("tau = e % 2", "%"),
    ("tau = e @ e", "@ needs a matrix"),
    ("tau = M(q) * e", "do not combine"),
    ("tau = [1, 2]", "one number per axis"),
    ("tau = M(q)", "not a matrix"),
    ("tau = e < 1", "condition"),
    ("tau = where(e, 1, 2)", "condition"),
    ("tau = e\x00", "syntax error"),
    ("tau = (", "syntax error"),
    ("", "empty"),
    ("tau = e; x = 1", "assigned once"),
    ("x = 1 if True else 2\ntau = e", "where"),
    ("with open('f') as g:\n    pass\ntau = e", "not allowed"),
    ("try:\n    pass\nexcept Exception:\n    pass\ntau = e", "not allowed"),
    ("global x\ntau = e", "not allowed"),
    ("async def f():\n    pass\ntau = e", "not allowed"),
    ("x = {1: 2}\ntau = e", "a dict"),
    ("raise SystemExit\ntau = e", "not allowed"),
    ("assert False\ntau = e", "not allowed"),
    ("del q\ntau = e", "not allowed"),
    ("x = 10 ** 5000\ntau = e", "exponent"),
    ("tau = e * " + "9" * 3990, "too large to be finite"),
]


@pytest.mark.parametrize(("text", "problem"), ATTACKS, ids=[f"attack{i}" for i in range(len(ATTACKS))])
def test_escape_attempts_are_refused_naming_the_problem(text: str, problem: str) -> None:
    with pytest.raises(LawError) as info:
        check_law(text, 3)
    assert problem.lower() in str(info.value).lower(), str(info.value)


def test_errors_carry_the_line_and_column() -> None:
    with pytest.raises(LawError) as info:
        check_law("a = kp*e\nb = a + foo\ntau = b", 3)
    assert (info.value.line, info.value.column) == (2, 9)
    assert str(info.value).startswith("line 2, column 9: unknown name 'foo'")


def test_generated_code_holds_nothing_of_the_text() -> None:
    """The student's names and spelling never reach the generated source: only numbered temporaries,
    the law's arrays, numbers and the whitelisted functions."""
    law = check_law("secret_name = clip(kp*e, -u_max, u_max)\nother = where(abs(e) < 0.1, de, 0*de)\n"
                    "tau = secret_name + other + G(q)", 3)
    assert "secret_name" not in law.source and "other" not in law.source
    words = {w for w in __import__("re").findall(r"[A-Za-z_][A-Za-z_0-9]*", law.source)}
    allowed = {"import", "numpy", "as", "np", "def", "law", "t", "rows", "mats", "if", "else", "min", "max", "abs"}
    assert {w for w in words if not w.startswith(("_t", "in_"))} <= allowed


GOOD = [
    "tau = kp*e + kd*de",
    "tau = kp*e + kd*de + G(q)",
    "a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + friction*qd",
    "s = de + 5*e\ntau = M(q) @ (qdd_ref + 5*de) + h(q, qd) + 2*tanh(s/0.01)",
    "u = clip(Binv @ (kp*e + kd*de), -u_max, u_max)\ntau = B @ u",
    "tau = where(abs(e) > 0.5, kp*sign(e)*0.5, kp*e) + kd*de",
    "x = [e[0], 2*e[1], e[-1]]\ntau = kp*x + M(q)[1] * 0 + max(de, -1, 0*de)",
    "tau = sqrt(abs(e)) ** 2 + e ** -2 * 0 + exp(-t) * 0 + log(1 + e*e) * 0 + cos(pi*t)*0 + n*0",
    "c = (e > 0) and (de > 0)\ntau = where(c, kp*e, kd*de) + where(not (t < 1), 0, 0)",
]


@pytest.mark.parametrize("text", GOOD)
def test_laws_a_student_writes_pass(text: str) -> None:
    law = check_law(text, 3)
    assert law.source.count("rows[13,") == 3  # one generalized force per axis


def test_limits_are_what_the_docs_say() -> None:
    assert MAX_TEXT == 4000 and MAX_DEPTH == 40


def test_the_documented_examples_pass() -> None:
    """Every law block of docs/custom_law.md (fenced without a language) passes the checker."""
    import re
    from pathlib import Path

    text = (Path(__file__).parents[2] / "docs" / "custom_law.md").read_text()
    blocks = re.findall(r"^```(\w*)\n(.*?)^```$", text, flags=re.S | re.M)
    blocks = [body for lang, body in blocks if not lang]
    assert len(blocks) >= 4
    for block in blocks:
        check_law(block, 5)


def test_random_text_is_refused_with_a_law_error_only() -> None:
    """Whatever the text, the checker answers with a LawError or a checked law, never another exception."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    pieces = st.sampled_from(["tau", "=", "e", "q", "M(q)", "@", "+", "*", "(", ")", "[", "]", "0", "-1", ",",
                              "\n", " ", "where", "clip", "<", "and", "not", "**", "2", "x", "1e308", "__", ".",
                              "lambda", ":", "for", "in", "'s'", "h(q, qd)", "G(q)"])

    @settings(max_examples=400, deadline=None)
    @given(st.lists(pieces, max_size=30).map("".join))
    def check(text: str) -> None:
        try:
            law = check_law(text, 3)
        except LawError as exc:
            assert exc.message and (exc.line == 0 or exc.line >= 1)
            refused.append(text)
        else:
            assert law.source.count("rows[13,") == 3

    refused: list[str] = []
    check()
    assert refused  # random text is mostly not a law


def test_a_law_asks_only_for_the_model_terms_it_uses() -> None:
    from sim.kernel.custom_control import NEED_G, NEED_H, NEED_M

    ctp = check_law("a = qdd_ref + kd*de + kp*e\ntau = M(q) @ a + h(q, qd) + friction*qd", 5)
    assert ctp.needs == NEED_M | NEED_H and {"M", "h", "friction", "kp", "kd"} <= set(ctp.reads)
    assert check_law("tau = kp*e + G(q)", 3).needs == NEED_G
    assert check_law("tau = kp*e + kd*de", 3).needs == 0

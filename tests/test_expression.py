"""The expression parser: user text is parsed by our grammar, never evaluated as Python."""

from __future__ import annotations

import doctest
import math
import time

import numpy as np
import pytest
import sympy as sp
from hypothesis import event, given, settings
from hypothesis import strategies as st

import workbench.core.expression
from workbench.core.expression import (
    MAX_BITS,
    MAX_CALLS,
    MAX_DEPTH,
    MAX_LENGTH,
    parse_expression,
)
from workbench.models import quarter_car as model

ALLOWED = ("(allowed: numbers, t, pi, + - * / ^, ( ), "
           "sin cos tan exp log sqrt tanh abs min max)")
TIMES = (0.1, 0.37, 0.5, 1.3, 2.0)


def evaluate(expr: sp.Expr, t: float) -> float:
    value = sp.lambdify(model.t, expr, "numpy")(np.float64(t))
    return float(np.real_if_close(value))


# -- accepted expressions ----------------------------------------------------------------

VALID = [
    ("0.01*sin(2*pi*t)", lambda t: 0.01 * np.sin(2 * np.pi * t)),
    ("t^2", lambda t: t**2),
    ("t**3", lambda t: t**3),
    ("-t^2", lambda t: -(t**2)),
    ("(-t)^2", lambda t: t**2),
    ("-2^2 + t", lambda t: -4 + t),
    ("2^-t", lambda t: 2.0**-t),
    ("2*-t", lambda t: -2 * t),
    ("1 - -t", lambda t: 1 + t),
    ("+t", lambda t: t),
    ("(t+1)^-2", lambda t: (t + 1) ** -2),
    ("t^0.5", lambda t: t**0.5),
    ("2^t", lambda t: 2.0**t),
    ("(2^3)^t", lambda t: 8.0**t),
    ("2^3*t", lambda t: 8 * t),
    ("8/2^2 - t", lambda t: 2 - t),
    ("t/2/4", lambda t: t / 8),
    ("2-3-4+t", lambda t: -5 + t),
    ("1e-3*t + .5 + 1.5E+2 + 2. + 1e2", lambda t: 1e-3 * t + 0.5 + 150 + 2 + 100),
    ("sqrt(t) + abs(t - 1)", lambda t: np.sqrt(t) + abs(t - 1)),
    ("exp(-t)*cos(3*t)", lambda t: np.exp(-t) * np.cos(3 * t)),
    ("log(t + 1)/tanh(t + 1)", lambda t: np.log(t + 1) / np.tanh(t + 1)),
    ("tan(t/4)", lambda t: np.tan(t / 4)),
    ("min(t, 0.5) + max(t, 1, 2*t)", lambda t: min(t, 0.5) + max(t, 1, 2 * t)),
    ("max(1, 2, 3)*t", lambda t: 3 * t),
    ("2*pi*t - pi/2", lambda t: 2 * np.pi * t - np.pi / 2),
    ("(((t)))", lambda t: t),
    (" t\t*  2 ", lambda t: 2 * t),
    ("0.05*sin(4*pi*(t - 1))", lambda t: 0.05 * np.sin(4 * np.pi * (t - 1))),
    ("1e300*t/1e300", lambda t: t),
    ("2^1000/2^999*t", lambda t: 2 * t),
    ("(2*t)^3", lambda t: 8 * t**3),
    ("t^1000/t^999", lambda t: t),
    ("sin(t)^2 + cos(t)^2", lambda t: np.sin(t) ** 2 + np.cos(t) ** 2),
    ("max(2, pi) - pi + t", lambda t: t),
    ("sqrt(5 + 2*sqrt(6))*t", lambda t: np.sqrt(5 + 2 * np.sqrt(6)) * t),
    ("sin(-t) + abs(-2*t) + exp(log(t))", lambda t: -np.sin(t) + 2 * t + t),
]


@pytest.mark.parametrize(("text", "expected"), VALID, ids=[text for text, _ in VALID])
def test_valid_expressions_match_numpy(text, expected):
    expr = parse_expression(text)
    assert isinstance(expr, sp.Expr)
    assert expr.free_symbols <= {model.t}
    for t in TIMES:
        assert evaluate(expr, t) == pytest.approx(float(expected(t)), rel=1e-12, abs=1e-15)


def test_result_is_the_sympy_formula_on_model_t():
    assert parse_expression("t^2") == model.t**2
    assert parse_expression("2*sin(2*pi*t)") == 2 * sp.sin(2 * sp.pi * model.t)
    assert parse_expression("max(t, 1/2)") == sp.Max(model.t, sp.Rational(1, 2))
    assert parse_expression("t").free_symbols == {model.t}
    assert next(iter(parse_expression("t").free_symbols)).is_real


def test_literals():
    assert parse_expression("7") == sp.Integer(7)
    assert parse_expression("1000").is_Integer
    assert parse_expression("1001").is_Float
    assert parse_expression("2.0").is_Float
    assert parse_expression("0.01") == sp.Float("0.01", 17)
    assert parse_expression("0.01")._prec == sp.Float("0.01", 17)._prec
    assert parse_expression("1e300") == sp.Float("1e300", 17)
    assert parse_expression("-1e300") == -sp.Float("1e300", 17)


def test_limits_are_inclusive():
    assert parse_expression("(" * MAX_DEPTH + "t" + ")" * MAX_DEPTH) == model.t
    assert parse_expression("-" * MAX_DEPTH + "t") == model.t
    text = ("t+" * (MAX_LENGTH // 2))[:-1].ljust(MAX_LENGTH)
    assert len(text) == MAX_LENGTH
    assert parse_expression(text) == (MAX_LENGTH // 2) * model.t
    parse_expression("+".join(["sin(t)"] * MAX_CALLS))
    assert parse_expression("2^1000") == sp.Integer(2) ** 1000
    assert parse_expression("2^-1000") == sp.Rational(1, 2**1000)


def test_other_variables_and_name():
    x = sp.Symbol("x", real=True)
    assert parse_expression("x*t", variables=("t", "x")) == x * model.t
    with pytest.raises(ValueError, match=r"^--reference: unknown name 'x' at position 1 "):
        parse_expression("x", name="--reference")
    with pytest.raises(ValueError, match=r"^reference: unknown name 't'"):
        parse_expression("t", variables=("x",))
    with pytest.raises(ValueError, match="invalid variable name"):
        parse_expression("t", variables=("sin",))


def test_message_format():
    with pytest.raises(ValueError) as info:
        parse_expression("2t")
    assert str(info.value) == ("reference: missing operator before 't' at position 2 "
                               "(no implicit multiplication) " + ALLOWED)


# -- refused expressions -----------------------------------------------------------------

HOSTILE = [
    "t*0 + __import__('os').system('touch pwned')",
    "9**9**9**9",
    "9^9^9^9",
    "exec('1')",
    "lambda: 1",
    "t.real",
    "x",
    "2t",
    "",
    "   ",
    "sin()",
    "min(t)",
    "max()",
    "sin(t, t)",
    "(" * (MAX_DEPTH + 1) + "t" + ")" * (MAX_DEPTH + 1),
    "-" * (MAX_DEPTH + 1) + "t",
    "sin(" * (MAX_DEPTH + 1) + "t" + ")" * (MAX_DEPTH + 1),
    "t+" * (MAX_LENGTH // 2) + "t",
    "+".join(["sin(t)"] * (MAX_CALLS + 1)),
    "1e999",
    "1.1e300",
    "nan",
    "inf",
    "t; t",
    "t[0]",
    "\x00",
    "__class__",
    "2^(3^t)",
    "2^2000",
    "2^-1001",
    "(2^3)^1001",
    "1000^1000",
    "(1000*t)^1000",
    "(t/1000)^1000",
    "10^400",
    "1e300*1e300",
    "exp(1000)",
    "exp(exp(exp(10)))",
    "1/0",
    "t/(t - t)",
    "0^-1",
    "log(0)",
    "tan(pi/2)",
    "sqrt(-1)",
    "(-8)^(1/3)",
    "log(-1)*t",
    "abs(sqrt(5 + 2*sqrt(6)) - sqrt(2) - sqrt(3))",
    "sin(t*(sqrt(5 + 2*sqrt(6)) - sqrt(2) - sqrt(3)))",
    "t = 1",
    "t,t",
    "(t",
    "t)",
    "()",
    "t +",
    "* t",
    "2 3",
    "sin t",
    "sin",
    "pi(2)",
    "t(2)",
    "E",
    "e",
    "I",
    "oo",
    "Sin(t)",
    "sin2(t)",
    "1e",
    "1e+",
    "1.2.3",
    ".",
    "t^",
    "t ^ ^ 2",
    "'t'",
    '"t"',
    "t # comment",
    "{t}",
    "t & t",
    "t % 2",
    "t // 2",
    "t\n+ sys",
    "\u0663",  # ARABIC-INDIC DIGIT THREE: a digit to str.isdigit, not to the grammar
    "t\u2028",
    "²",
    "t−1",  # MINUS SIGN
]


@pytest.mark.parametrize("text", HOSTILE, ids=[repr(text)[:40] for text in HOSTILE])
def test_hostile_strings_are_refused(text, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    started = time.process_time()
    with pytest.raises(ValueError) as info:
        parse_expression(text)
    assert time.process_time() - started < 1.0
    message = str(info.value)
    assert message.startswith("reference: ")
    assert message.endswith(ALLOWED)
    assert len(message.splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_no_code_runs(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=r"^reference: unexpected character '_' at position 7"):
        parse_expression("t*0 + __import__('os').system('touch pwned')")
    assert not (tmp_path / "pwned").exists()


@pytest.mark.parametrize("value", [None, 1, 1.5, b"t", ["t"], sp.Symbol("t")])
def test_non_strings_are_refused(value):
    with pytest.raises(ValueError, match=r"^reference: expected a string, got "):
        parse_expression(value)


@pytest.mark.parametrize(("text", "fragment"), [
    ("9^9^9^9", "exponent towers are not allowed: '^' at position 4"),
    ("x", "unknown name 'x' at position 1"),
    ("", "empty expression"),
    ("sin(t, t)", "sin takes exactly 1 argument, got 2"),
    ("min(t)", "min takes 2 or more arguments, got 1"),
    ("1e999", "number '1e999' at position 1 is not finite"),
    ("2^2000", "exponent of magnitude 2000, more than 1000"),
    ("(" * 51 + "t" + ")" * 51, "nesting deeper than 50"),
    ("t" * 1001, "1001 characters long, more than 1000"),
    ("t; t", "unexpected character ';' at position 2"),
    ("1/0", "divides by zero"),
    ("sqrt(2) + sqrt(3) - sqrt(5 + 2*sqrt(6))", "constant terms that cancel to (nearly) zero"),
    ("log(0)", "the call of log at position 1 is not finite"),
    ("10^400", f"the power at position 3 would form a number beyond 2**{MAX_BITS}"),
])
def test_messages_say_what_and_where(text, fragment):
    with pytest.raises(ValueError, match=r"^reference: ") as info:
        parse_expression(text)
    assert fragment in str(info.value)


def test_docstring_examples():
    failures, tried = doctest.testmod(workbench.core.expression, optionflags=doctest.ELLIPSIS)
    assert tried > 0
    assert failures == 0


# -- properties --------------------------------------------------------------------------

# A random tree of the grammar: (text, numpy value at t, first-order rounding-error bound).
# Every node is parenthesised, so the text's meaning does not depend on precedence.
EPS = np.finfo(float).eps
LITERALS = {"2": 2.0, "3": 3.0, "0.5": 0.5, ".25": 0.25, "1e-1": 0.1, "1.5E+0": 1.5,
            "7": 7.0, "pi": math.pi}


def _leaf(text):
    if text == "t":
        return ("t", lambda t: (t, 0.0))
    value = LITERALS[text]
    exact = text in ("2", "3", "7", "0.5", ".25", "1.5E+0")
    return (text, lambda t: (value, 0.0 if exact else abs(value)))


LEAVES = st.sampled_from(["t", *LITERALS]).map(_leaf)


def _unary(name, f, derivative):
    def build(child):
        text, fn = child

        def value(t):
            v, e = fn(t)
            out = f(v)
            return out, abs(derivative(v)) * e + abs(out)
        return (f"{name}({text})", value)
    return build


FUNCTIONS_1 = [
    _unary("sin", np.sin, np.cos),
    _unary("cos", np.cos, np.sin),
    _unary("tan", np.tan, lambda v: 1 / np.cos(v) ** 2),
    _unary("exp", np.exp, np.exp),
    _unary("log", np.log, lambda v: 1 / v),
    _unary("sqrt", np.sqrt, lambda v: 0.5 / np.sqrt(v)),
    _unary("tanh", np.tanh, lambda v: 1 - np.tanh(v) ** 2),
    _unary("abs", np.abs, lambda v: 1.0),
]


def _negate(child):
    text, fn = child
    return (f"(-{text})", lambda t: (-fn(t)[0], fn(t)[1]))


def _binary(op, children):
    (ta, fa), (tb, fb) = children

    def value(t):
        (a, ea), (b, eb) = fa(t), fb(t)
        if op == "+":
            v, e = a + b, ea + eb
        elif op == "-":
            v, e = a - b, ea + eb
        elif op == "*":
            v, e = a * b, abs(b) * ea + abs(a) * eb
        else:
            v, e = a / b, ea / abs(b) + abs(a) * eb / b**2
        return v, e + abs(v)
    return (f"({ta} {op} {tb})", value)


def _power(children):
    (ta, fa), (tb, fb) = children

    def value(t):
        (a, ea), (b, eb) = fa(t), fb(t)
        v = np.power(a, b)
        e = abs(b * np.power(a, b - 1)) * ea + abs(v * np.log(abs(a))) * eb + abs(v)
        return v, e
    return (f"({ta}^{tb})", value)


def _minmax(name, children):
    texts = [text for text, _ in children]
    pick = np.min if name == "min" else np.max  # nan propagates, as in sympy's Min/Max

    def value(t):
        pairs = [fn(t) for _, fn in children]
        return pick([v for v, _ in pairs]), max(e for _, e in pairs)
    return (f"{name}({', '.join(texts)})", value)


def _extend(no_power):
    def extend(children):
        options = [
            st.tuples(st.sampled_from("+-*/"), st.tuples(children, children)).map(
                lambda pair: _binary(*pair)),
            children.map(_negate),
            st.tuples(st.sampled_from(FUNCTIONS_1), children).map(lambda pair: pair[0](pair[1])),
            st.tuples(st.sampled_from(["min", "max"]), st.lists(children, min_size=2,
                                                                max_size=3)).map(
                lambda pair: _minmax(*pair)),
        ]
        if not no_power:
            options.append(st.tuples(children, EXPONENTS).map(_power))
        return st.one_of(options)
    return extend


EXPONENTS = st.recursive(LEAVES, _extend(no_power=True), max_leaves=3)
TREES = st.recursive(LEAVES, _extend(no_power=False), max_leaves=10)
GRAMMAR_TEXT = st.text(alphabet="0123456789.eE+-*/^(), tpisncoaxlgqrhbm_'[]", max_size=80)


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.text(max_size=200), GRAMMAR_TEXT, TREES.map(lambda tree: tree[0])))
def test_any_text_parses_or_is_refused_quickly(text):
    started = time.process_time()
    try:
        expr = parse_expression(text)
    except ValueError as exc:
        message = str(exc)
        assert message.startswith("reference: ")
        assert len(message.splitlines()) == 1
        event("refused")
    else:
        assert isinstance(expr, sp.Expr)
        assert expr.free_symbols <= {model.t}
        event("parsed")
    assert time.process_time() - started < 1.0


# Refusals a well-formed tree may meet: a constant part without a finite real value
# (log(2 - 2), sqrt(-3), ...), a constant sum that cancels, a constant power with a large
# exponent (2^exp(7)), or numbers beyond the safe range.
VALUE_REFUSALS = ("no finite real value", "not finite", "not real", "divides by zero",
                  "cancel to (nearly) zero", "an exponent of magnitude", f"beyond 2**{MAX_BITS}")


@settings(max_examples=200, deadline=None)
@given(TREES)
def test_grammar_trees_evaluate_like_numpy(tree):
    text, fn = tree
    try:
        expr = parse_expression(text)
    except ValueError as exc:
        assert any(reason in str(exc) for reason in VALUE_REFUSALS), str(exc)
        event("refused for its value")
        return
    assert expr.free_symbols <= {model.t}
    compiled = sp.lambdify(model.t, expr, "numpy")
    for t in (0.3, 1.1, 2.5):
        with np.errstate(all="ignore"):
            expected, error = (float(x) for x in fn(np.float64(t)))
            got = complex(compiled(np.float64(t)))
        if not (math.isfinite(expected) and math.isfinite(error)
                and abs(expected) < 1e200 and error < 1e200):
            event("non-finite in numpy")
            continue
        assert got.imag == 0 or abs(got.imag) <= 1e3 * EPS * error, (text, t, got, expected)
        assert abs(got.real - expected) <= 1e3 * EPS * error + 1e-300, (text, t, got, expected)

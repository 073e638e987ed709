"""User-typed formulas such as the ``--reference`` of ``workbench simulate``: parsed, never run.

A reference like ``"0.01*sin(2*pi*t)"`` arrives as text from the command line. Handing it
to :func:`sympy.sympify` would pass it through Python's ``eval``: the text could execute
code (``__import__('os').system(...)``), hang the process (``9**9**9**9`` asks for an exact
integer whose digit count alone has some 370 million digits) or fail with a traceback. :func:`parse_expression`
instead reads the text with a small recursive-descent parser over the grammar below and
builds the sympy tree node by node; no part of the text ever reaches ``eval``, ``exec``,
``sympify`` or any other Python or sympy parser.

Grammar (EBNF; blanks between tokens are ignored, names are case-sensitive)::

    expression = term , { ( "+" | "-" ) , term } ;
    term       = unary , { ( "*" | "/" ) , unary } ;
    unary      = ( "+" | "-" ) , unary | power ;
    power      = primary , [ ( "^" | "**" ) , unary ] ;   (* no "^" inside the exponent *)
    primary    = number | variable | "pi" | call | "(" , expression , ")" ;
    call       = function , "(" , expression , { "," , expression } , ")" ;
    function   = "sin" | "cos" | "tan" | "exp" | "log" | "sqrt" | "tanh" | "abs"
               | "min" | "max" ;          (* min, max: 2 or more arguments; others: 1 *)
    variable   = "t" ;                     (* or the names given in ``variables`` *)
    number     = ( digits , [ "." , [ digits ] ] | "." , digits ) ,
                 [ ( "e" | "E" ) , [ "+" | "-" ] , digits ] ;
    digits     = digit , { digit } ;
    digit      = "0" | "1" | "2" | "3" | "4" | "5" | "6" | "7" | "8" | "9" ;

So ``-t^2`` is ``-(t^2)``, ``2^-t`` and ``2*-t`` are accepted, ``2t`` is not (no implicit
multiplication), and ``log`` is the natural logarithm. Nothing else is a token: no other
names, no strings, brackets, attributes, ``_``, ``=`` or ``;``.

Limits and safeguards, so that every string is refused or built in milliseconds:

* at most :data:`MAX_LENGTH` characters, nesting (parentheses, calls and unary signs) at
  most :data:`MAX_DEPTH` deep, at most :data:`MAX_CALLS` function calls;
* number literals are finite and at most :data:`MAX_LITERAL` in magnitude; integers up to
  1000 become exact ``sympy.Integer``, every other literal ``sympy.Float(literal, 17)``;
* no exponent towers: the exponent of a power contains no power (``2^(3^t)`` is refused);
  a power of a constant to a constant exponent needs ``|exponent| <= 1000``;
* every number in the tree, including those sympy derives (``(2*t)^3`` holds ``8``), stays
  below ``2**MAX_BITS`` (about 9e307, within double precision) in magnitude, numerator and
  denominator for fractions; a power that would pass it is refused *before* sympy
  computes it, so sympy never does a large exact integer power;
* a constant part must have a finite real value: ``log(0)``, ``1/0``, ``sqrt(-1)`` and
  ``exp(1000)`` (beyond double precision) are refused, and the result holds no ``I``,
  ``zoo``, ``oo`` or ``nan``;
* a constant sum whose terms cancel to (nearly) zero, such as
  ``sqrt(5 + 2*sqrt(6)) - sqrt(2) - sqrt(3)``, is refused: to learn the sign of such a
  hidden zero sympy computes a minimal polynomial, seconds for a handful of roots;
* a call whose argument is not constant, and ``min``/``max`` unless all arguments are
  constants of clearly different values, is built unevaluated (``evaluate=False``): the same
  function, without sympy's automatic rewriting, whose assumption queries cost up to
  ~10 ms a call and whose pairwise ``Max`` comparisons seconds. Powers, products and sums
  are evaluated as usual (``t*t`` is ``t**2``).

Every refusal is a ``ValueError`` whose one-line message starts with the parameter's name
and ends with what is allowed.

Examples
--------
>>> expr = parse_expression("0.01*sin(2*pi*t) + t^2/4")
>>> expr.free_symbols == {sp.Symbol("t", real=True)}
True
>>> round(float(expr.subs(sp.Symbol("t", real=True), 0.125)), 12)
0.010977317812
>>> parse_expression("2t")
Traceback (most recent call last):
...
ValueError: reference: missing operator before 't' at position 2 (no implicit multiplication) (allowed: numbers, t, pi, + - * / ^, ( ), sin cos tan exp log sqrt tanh abs min max)
"""  # noqa: E501

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import sympy as sp

__all__ = [
    "FUNCTIONS",
    "MAX_BITS",
    "MAX_CALLS",
    "MAX_CONSTANT_EXPONENT",
    "MAX_DEPTH",
    "MAX_LENGTH",
    "MAX_LITERAL",
    "as_expression",
    "parse_expression",
]

#: Longest accepted text [characters].
MAX_LENGTH = 1000
#: Deepest accepted nesting of parentheses, function calls and unary signs.
MAX_DEPTH = 50
#: Most function calls in one expression.
MAX_CALLS = 64
#: Largest magnitude of a number literal.
MAX_LITERAL = 1e300
#: Largest ``|exponent|`` of a power whose base and exponent are both constant.
MAX_CONSTANT_EXPONENT = 1000
#: Every number in the built tree is below ``2**MAX_BITS`` ≈ 9e307: it converts to a double.
MAX_BITS = 1023
#: Integer literals up to this magnitude are exact ``sympy.Integer``.
_SMALL_INTEGER = 1000

#: The callable functions: name → (sympy function, exact argument count or None for "2+").
FUNCTIONS: Mapping[str, tuple[Callable[..., sp.Expr], int | None]] = MappingProxyType({
    "sin": (sp.sin, 1),
    "cos": (sp.cos, 1),
    "tan": (sp.tan, 1),
    "exp": (sp.exp, 1),
    "log": (sp.log, 1),
    "sqrt": (sp.sqrt, 1),
    "tanh": (sp.tanh, 1),
    "abs": (sp.Abs, 1),
    "min": (sp.Min, None),
    "max": (sp.Max, None),
})

_TOKEN = re.compile(
    r"(?P<blank>\s+)"
    r"|(?P<number>(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)"
    r"|(?P<name>[A-Za-z][A-Za-z0-9]*)"
    r"|(?P<op>\*\*|[-+*/^(),])",
    re.ASCII,
)
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9]*\Z", re.ASCII)

# Double-precision counterparts of the functions, to value constant parts safely.
_FLOAT_FUNCTIONS: dict[type, Callable[..., float]] = {
    sp.sin: math.sin, sp.cos: math.cos, sp.tan: math.tan, sp.exp: math.exp,
    sp.log: math.log, sp.tanh: math.tanh, sp.Abs: abs, sp.Min: min, sp.Max: max,
}
_NOT_FINITE = (sp.S.NaN, sp.S.ComplexInfinity, sp.S.Infinity, sp.S.NegativeInfinity)


def as_expression(value, what: str) -> sp.Basic:
    """``value`` as a sympy object — a sympy expression (from trusted code) as is, an int or
    a float as a sympy number — and ``ValueError`` for anything else, a string above all:
    text is parsed by :func:`parse_expression`, never handed to ``sympify`` (whose
    parser runs ``eval``).

    >>> as_expression(2.5, "command")
    2.5000000000000000
    >>> as_expression("x + 1", "command")
    Traceback (most recent call last):
    ...
    ValueError: command must be a sympy expression or a number (got the str 'x + 1'; parse text with workbench.core.expression.parse_expression)
    """  # noqa: E501
    if isinstance(value, sp.Basic):
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        return sp.Integer(value)
    if isinstance(value, float):
        return sp.Float(value, 17)
    hint = ("; parse text with workbench.core.expression.parse_expression"
            if isinstance(value, str) else "")
    raise ValueError(f"{what} must be a sympy expression or a number (got the "
                     f"{type(value).__name__} {value!r}{hint})")


def parse_expression(text: str, name: str = "reference",
                     variables: tuple[str, ...] = ("t",)) -> sp.Expr:
    """Parse a user's formula into a sympy expression, without evaluating it as Python.

    Parameters
    ----------
    text : str
        The formula, in the grammar of this module's docstring, e.g. ``"0.01*sin(2*pi*t)"``.
    name : str, optional
        What the text is (a command-line option, a settings key); every error message
        starts with it. Default ``"reference"``.
    variables : tuple of str, optional
        The names allowed as variables. ``"t"`` is :data:`workbench.models.quarter_car.t`; any other
        name is ``sympy.Symbol(name, real=True)``. Default ``("t",)``.

    Returns
    -------
    sympy.Expr
        The expression; its free symbols are among ``variables``.

    Raises
    ------
    ValueError
        If ``text`` is not a string, breaks the grammar or a limit of the module docstring,
        or has a constant part without a finite real value. The message is one line,
        ``"<name>: <what is wrong, where> (allowed: ...)"``.

    Examples
    --------
    >>> parse_expression("-t^2")
    -t**2
    >>> parse_expression("max(t, 1/2)")
    Max(1/2, t)
    """
    names = (variables,) if isinstance(variables, str) else tuple(variables)
    allowed = ("allowed: numbers, " + "".join(f"{v}, " for v in names)
               + "pi, + - * / ^, ( ), " + " ".join(FUNCTIONS))
    for variable in names:
        if (not isinstance(variable, str) or not _NAME.match(variable)
                or variable in FUNCTIONS or variable == "pi"):
            raise ValueError(f"{name}: invalid variable name {variable!r} ({allowed})")
    if not isinstance(text, str):
        raise ValueError(f"{name}: expected a string, got {type(text).__name__} ({allowed})")
    if len(text) > MAX_LENGTH:
        raise ValueError(f"{name}: expression is {len(text)} characters long, more than "
                         f"{MAX_LENGTH} ({allowed})")
    # Real symbols: equal to the models' own (sympy symbols are equal by name and
    # assumptions), without this module importing them.
    symbols = {v: sp.Symbol(v, real=True) for v in names}
    return _Parser(text, name, allowed, symbols).parse()


class _Refused(Exception):
    """A refusal; :class:`_Parser` turns it into the one-line ``ValueError``."""


@dataclass(frozen=True)
class _Token:
    kind: str  # "number", "name", "op" or "end"
    text: str
    pos: int  # 1-based position of the first character in the text


def _tokenize(text: str) -> list[_Token]:
    tokens = []
    i = 0
    while i < len(text):
        match = _TOKEN.match(text, i)
        if match is None:
            raise _Refused(f"unexpected character {text[i]!r} at position {i + 1}")
        kind = match.lastgroup
        if kind == "number" and match.end() < len(text) and text[match.end()] in ".eE":
            raise _Refused(f"malformed number {text[i:match.end() + 1]!r} at position {i + 1}")
        if kind != "blank":
            op = "^" if match.group() == "**" else match.group()
            tokens.append(_Token(kind, op if kind == "op" else match.group(), i + 1))
        i = match.end()
    tokens.append(_Token("end", "", len(text) + 1))
    return tokens


def _log2(n: int) -> float:
    return math.log2(n) if n > 1 else 0.0


def _power_bits(base: sp.Expr, scale: float) -> float:
    """An upper bound of log2 of the exact numbers sympy forms when it raises ``base`` to a
    constant of magnitude ``scale``: sympy spreads such a power over the factors of a
    product (``(2*t)^3`` → ``8*t^3``) and multiplies it into inner constant exponents."""
    if base.is_Rational:
        bits = max(_log2(abs(int(base.p))), _log2(int(base.q)))
        return scale * bits if bits else 0.0  # 1**huge is 1, and inf*0 would be nan
    if base.is_Pow and base.exp.is_Number:
        return _power_bits(base.base, scale * abs(float(base.exp)))
    if base.is_Add and not any(arg.as_coeff_Mul()[0].is_Float for arg in base.args):
        return 0.0  # a sum keeps its power, unless (older sympy) it has a float coefficient
    if base.is_Add or base.is_Mul or isinstance(base, sp.Abs):
        return max(_power_bits(arg, scale) for arg in base.args)
    return 0.0


class _Parser:
    """Recursive descent over the tokens, one method per grammar rule; builds sympy as it goes."""

    def __init__(self, text: str, name: str, allowed: str,
                 symbols: dict[str, sp.Symbol]) -> None:
        self.text, self.name, self.allowed, self.symbols = text, name, allowed, symbols
        self.tokens: list[_Token] = []
        self.index = 0
        self.depth = 0
        self.calls = 0
        self.exponent_at: int | None = None  # position of the "^" whose exponent is parsed
        self.checked: set[sp.Basic] = set()  # subtrees whose numbers are known to be fine
        self.values: dict[sp.Basic, float] = {}  # constant subtrees → double value

    # -- driver and helpers ---------------------------------------------------------------

    def parse(self) -> sp.Expr:
        try:
            self.tokens = _tokenize(self.text)
            if self.tokens[0].kind == "end":
                raise _Refused("empty expression")
            expr = self.expression()
            self.expect_end()
        except _Refused as exc:
            raise ValueError(f"{self.name}: {exc} ({self.allowed})") from None
        return expr

    def peek(self) -> _Token:
        return self.tokens[self.index]

    def advance(self) -> _Token:
        token = self.tokens[self.index]
        self.index += 1
        return token

    def enter(self, token: _Token) -> None:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise _Refused(f"nesting deeper than {MAX_DEPTH} (parentheses, calls and signs) "
                           f"at {token.text!r}, position {token.pos}")

    def unexpected(self, token: _Token) -> _Refused:
        if token.kind == "end":
            return _Refused(f"unexpected end of expression at position {token.pos}")
        if token.kind in ("number", "name") or token.text == "(":
            return _Refused(f"missing operator before {token.text!r} at position {token.pos} "
                            "(no implicit multiplication)")
        return _Refused(f"unexpected {token.text!r} at position {token.pos}")

    def expect_end(self) -> None:
        token = self.peek()
        if token.kind != "end":
            raise self.unexpected(token)

    def expect_close(self, opening: _Token) -> None:
        token = self.peek()
        if token.text != ")":
            if token.kind == "end":
                raise _Refused(f"{opening.text!r} at position {opening.pos} is never closed")
            raise self.unexpected(token)
        self.advance()

    # -- grammar rules --------------------------------------------------------------------

    def expression(self) -> sp.Expr:
        first = self.peek()
        terms = [self.term()]
        while self.peek().text in ("+", "-"):
            op = self.advance()
            term = self.term()
            terms.append(term if op.text == "+" else self.negate(term, op))
        if len(terms) == 1:
            return terms[0]
        return self.build(sp.Add, terms, f"the sum starting at position {first.pos}")

    def term(self) -> sp.Expr:
        first = self.peek()
        factors = [self.unary()]
        while self.peek().text in ("*", "/"):
            op = self.advance()
            factor = self.unary()
            factors.append(factor if op.text == "*"
                           else self.power(factor, sp.S.NegativeOne, op))
        if len(factors) == 1:
            return factors[0]
        return self.build(sp.Mul, factors, f"the product starting at position {first.pos}")

    def unary(self) -> sp.Expr:
        token = self.peek()
        if token.text not in ("+", "-"):
            return self.power_rule()
        self.advance()
        self.enter(token)
        operand = self.unary()
        self.depth -= 1
        return operand if token.text == "+" else self.negate(operand, token)

    def power_rule(self) -> sp.Expr:
        base = self.primary()
        op = self.peek()
        if op.text != "^":
            return base
        if self.exponent_at is not None:
            raise _Refused(f"exponent towers are not allowed: {op.text!r} at position {op.pos} "
                           f"is inside the exponent of the power at position {self.exponent_at}")
        self.advance()
        self.exponent_at = op.pos
        exponent = self.unary()
        self.exponent_at = None
        return self.power(base, exponent, op)

    def primary(self) -> sp.Expr:
        token = self.advance()
        if token.kind == "number":
            return self.number(token)
        if token.kind == "name":
            if token.text in self.symbols:
                return self.symbols[token.text]
            if token.text == "pi":
                return sp.pi
            if token.text in FUNCTIONS:
                return self.call(token)
            raise _Refused(f"unknown name {token.text!r} at position {token.pos}")
        if token.text == "(":
            self.enter(token)
            expr = self.expression()
            self.expect_close(token)
            self.depth -= 1
            return expr
        raise _Refused(f"expected a number, a name or '(' at position {token.pos}, found "
                       + (f"{token.text!r}" if token.kind != "end" else "the end"))

    def number(self, token: _Token) -> sp.Expr:
        value = float(token.text)  # the token is digits, '.', 'e' and a sign: no eval
        if not math.isfinite(value) or abs(value) > MAX_LITERAL:
            raise _Refused(f"number {token.text!r} at position {token.pos} is not finite or "
                           f"exceeds {MAX_LITERAL:g} in magnitude")
        if token.text.isdigit() and value <= _SMALL_INTEGER:
            return sp.Integer(int(token.text))
        return sp.Float(token.text, 17)

    def call(self, token: _Token) -> sp.Expr:
        function, arity = FUNCTIONS[token.text]
        opening = self.advance()
        if opening.text != "(":
            raise _Refused(f"function {token.text!r} at position {token.pos} must be followed "
                           f"by '(', found " + (repr(opening.text) if opening.text else "the end"))
        self.calls += 1
        if self.calls > MAX_CALLS:
            raise _Refused(f"more than {MAX_CALLS} function calls ({token.text!r} at position "
                           f"{token.pos})")
        self.enter(token)
        args = []
        if self.peek().text != ")":
            args.append(self.expression())
            while self.peek().text == ",":
                self.advance()
                args.append(self.expression())
        self.expect_close(opening)
        self.depth -= 1
        if arity is not None and len(args) != arity:
            raise _Refused(f"{token.text} takes exactly {arity} argument, got {len(args)} at "
                           f"position {token.pos}")
        if arity is None and len(args) < 2:
            raise _Refused(f"{token.text} takes 2 or more arguments, got {len(args)} at "
                           f"position {token.pos}")
        what = f"the call of {token.text} at position {token.pos}"
        # Symbolic arguments: unevaluated (the same function, not rewritten), because sympy's
        # evaluation asks its assumption system about the argument, up to ~10 ms a call, and
        # Min/Max compare every pair of arguments again at each nesting (seconds).
        evaluate = all(self.is_constant(arg) for arg in args)
        if evaluate and arity is None:
            # Constants are compared by their values: equal values in different forms
            # (sqrt(2) + sqrt(3), sqrt(5 + 2*sqrt(6))) would cost sympy a minimal polynomial.
            values = sorted(self.value(arg, what) for arg in set(args))
            evaluate = all(high - low > 1e-12 * max(abs(low), abs(high))
                           for low, high in itertools.pairwise(values))
        return self.build(lambda *a: function(*a, evaluate=evaluate), args, what)

    # -- building sympy safely ------------------------------------------------------------

    @staticmethod
    def is_constant(expr: sp.Expr) -> bool:
        return not expr.free_symbols

    def negate(self, operand: sp.Expr, token: _Token) -> sp.Expr:
        return self.build(sp.Mul, [sp.S.NegativeOne, operand],
                          f"the negation at position {token.pos}")

    def power(self, base: sp.Expr, exponent: sp.Expr, op: _Token) -> sp.Expr:
        what = (f"the power at position {op.pos}" if op.text == "^"
                else f"the division at position {op.pos}")
        if self.is_constant(exponent):
            scale = abs(self.value(exponent, what))
            if self.is_constant(base):
                if scale > MAX_CONSTANT_EXPONENT:
                    raise _Refused(f"{what} has a constant base and an exponent of magnitude "
                                   f"{scale:g}, more than {MAX_CONSTANT_EXPONENT}")
                if self.value(base, what) == 0 and self.value(exponent, what) < 0:
                    raise _Refused(f"{what} divides by zero")
            if _power_bits(base, scale) > MAX_BITS:
                raise _Refused(f"{what} would form a number beyond 2**{MAX_BITS}")
        return self.build(sp.Pow, [base, exponent], what)

    def build(self, function: Callable[..., sp.Expr], args: list[sp.Expr],
              what: str) -> sp.Expr:
        """``function(*args)``, then check every number in the result and its value."""
        try:
            expr = function(*args)
        except Exception as exc:  # sympy refusing a combination (e.g. Min of non-reals)
            raise _Refused(f"{what} cannot be formed ({type(exc).__name__})") from None
        stack = [expr]
        while stack:
            node = stack.pop()
            if node in self.checked:
                continue
            if node in _NOT_FINITE:
                raise _Refused(f"{what} is not finite (division by zero or a singularity)")
            if node is sp.S.ImaginaryUnit:
                raise _Refused(f"{what} is not real")
            if node.is_Float:
                _, mantissa, exponent, bits = node._mpf_
                if mantissa == 0 and exponent != 0:  # mpmath's inf or nan
                    raise _Refused(f"{what} is not finite")
                if mantissa != 0 and exponent + bits > MAX_BITS:
                    raise _Refused(f"{what} forms a number beyond 2**{MAX_BITS}")
            elif node.is_Rational and max(abs(int(node.p)), int(node.q)).bit_length() > MAX_BITS:
                raise _Refused(f"{what} forms a number beyond 2**{MAX_BITS}")
            elif node.is_Add and self.is_constant(node):
                self.refuse_cancellation(node, what)
            self.checked.add(node)
            stack.extend(node.args)
        if self.is_constant(expr):
            self.value(expr, what)
        return expr

    def refuse_cancellation(self, total: sp.Expr, what: str) -> None:
        """Refuse a constant sum whose terms cancel to (nearly) zero, such as
        ``sqrt(5 + 2*sqrt(6)) - sqrt(2) - sqrt(3)``: to learn the sign of a hidden zero,
        sympy computes a minimal polynomial, seconds or more for a few square roots."""
        size = math.fsum(abs(self.value(term, what)) for term in total.args)
        if abs(self.value(total, what)) <= 1e-12 * size or size == 0:
            raise _Refused(f"{what} has constant terms that cancel to (nearly) zero; "
                           "simplify it")

    def value(self, expr: sp.Expr, what: str) -> float:
        """The double-precision value of a constant ``expr``; refused unless finite real."""
        try:
            value = self._value(expr)
        except (ArithmeticError, ValueError, TypeError):
            value = math.nan
        if not math.isfinite(value):
            raise _Refused(f"{what} has no finite real value")
        return value

    def _value(self, expr: sp.Expr) -> float:
        if expr in self.values:
            return self.values[expr]
        if expr.is_Rational:
            value = int(expr.p) / int(expr.q)
        elif expr.is_Float:
            value = float(expr)
        elif expr is sp.S.Pi:
            value = math.pi
        elif expr is sp.S.Exp1:
            value = math.e
        elif expr.is_Add:
            value = math.fsum(self._value(arg) for arg in expr.args)
        elif expr.is_Mul:
            value = math.prod(self._value(arg) for arg in expr.args)
        elif expr.is_Pow:
            value = math.pow(self._value(expr.base), self._value(expr.exp))
        elif expr.func in _FLOAT_FUNCTIONS:
            value = float(_FLOAT_FUNCTIONS[expr.func](*(self._value(a) for a in expr.args)))
        else:  # I, zoo, anything without a plain real double value
            raise ValueError(f"no real value for {type(expr).__name__}")
        if not math.isfinite(value):
            raise ValueError("not finite")
        self.values[expr] = value
        return value

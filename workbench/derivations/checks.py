"""Verdicts and the tools that reach them: identities and quadratic forms.

A :class:`Check` records one claim of the paper, its verdict and why:

* ``holds`` — proven for all admissible values;
* ``holds-if`` — proven under ``condition`` (a sympy-parsable expression);
* ``fails`` — false, with a counterexample or the correct statement in ``detail``;
* ``not-established`` — does not follow from what precedes it; ``detail`` says what is
  missing.

Inequalities of the paper's Lyapunov argument are quadratic forms: ``rhs − lhs ≥ 0`` for all
values of the signals holds exactly when the form's symmetric matrix is positive
semidefinite, i.e. when **every** principal minor is ≥ 0 (Sylvester's criterion for
semidefiniteness; the leading minors alone decide only definiteness). Each minor is a
polynomial in the parameters, so the condition is exact, not a sufficient bound.
"""

from __future__ import annotations

import ast
import itertools
from dataclasses import asdict, dataclass, field

import numpy as np
import sympy as sp

__all__ = [
    "VERDICTS",
    "Check",
    "identity_verdict",
    "principal_minors",
    "quadratic_form_matrix",
    "semidefinite_verdict",
]

VERDICTS = ("holds", "holds-if", "fails", "not-established")


@dataclass(frozen=True)
class Check:
    """One claim of the paper and its verdict.

    Attributes
    ----------
    id : str
        Stable identifier (scripts read it), e.g. ``"eq16-bound"``.
    equations : list of str
        The paper's equation numbers the claim is about.
    claim : str
        The claim in LaTeX, as the paper states it.
    verdict : str
        One of :data:`VERDICTS`.
    condition : str or None
        For ``holds-if``: the condition, parsable by ``sympy.sympify``.
    detail : str
        The reason: what was computed, the counterexample, the correct statement.
    correct : str or None
        For a step that fails or holds only under a condition: the correct statement in
        LaTeX, to show beside the paper's.
    """

    id: str
    equations: list[str]
    claim: str
    verdict: str
    condition: str | None
    detail: str
    correct: str | None = field(default=None)

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS} (got {self.verdict!r})")
        if (self.verdict == "holds-if") != (self.condition is not None):
            raise ValueError("a condition is given exactly for a 'holds-if' verdict")
        if self.condition is not None:
            _check_condition_syntax(self.condition)

    def to_dict(self) -> dict:
        return asdict(self)


#: What a condition may be made of: a sympy-printed relation (``sp.sstr``) of names and
#: numbers — checked as Python syntax by ``ast``, never evaluated (no ``sympify``).
_CONDITION_NODES = (ast.Expression, ast.Compare, ast.BinOp, ast.UnaryOp, ast.BoolOp,
                    ast.Call, ast.Name, ast.Constant, ast.Load, ast.operator, ast.unaryop,
                    ast.cmpop, ast.boolop)
_CONDITION_CALLS = {"Eq", "Ne", "And", "Or", "Not", "sqrt", "Abs", "Min", "Max"}


def _check_condition_syntax(condition: str) -> None:
    """``ValueError`` unless ``condition`` is a relation in sympy's printed syntax."""
    try:
        tree = ast.parse(condition, mode="eval")
    except SyntaxError:
        raise ValueError(f"condition does not parse: {condition!r}") from None
    for node in ast.walk(tree):
        bad = not isinstance(node, _CONDITION_NODES) or (
            isinstance(node, ast.Call) and not (isinstance(node.func, ast.Name)
                                                and node.func.id in _CONDITION_CALLS))
        if bad:
            raise ValueError(f"condition may hold names, numbers, arithmetic, comparisons "
                             f"and {', '.join(sorted(_CONDITION_CALLS))} only: {condition!r}")


def identity_verdict(difference: sp.Expr) -> bool:
    """``True`` if ``difference`` is identically zero (expand, then cancel)."""
    expanded = sp.expand(difference)
    if expanded == 0:
        return True
    return sp.simplify(sp.cancel(sp.together(expanded))) == 0


def quadratic_form_matrix(expr: sp.Expr, variables) -> sp.Matrix:
    """Symmetric ``M`` with ``expr = vᵀ M v`` for ``v = variables``.

    Raises ``ValueError`` if ``expr`` is not a homogeneous quadratic in ``variables``.
    """
    variables = list(variables)
    poly = sp.Poly(sp.expand(expr), *variables)
    if not poly.is_zero and any(sum(monomial) != 2 for monomial in poly.monoms()):
        raise ValueError("not a homogeneous quadratic form in the given variables")
    n = len(variables)
    m = sp.zeros(n, n)
    for i in range(n):
        for j in range(n):
            m[i, j] = sp.diff(expr, variables[i], variables[j]) / 2
    return m.applyfunc(sp.expand)


def principal_minors(m: sp.Matrix) -> list[sp.Expr]:
    """Every principal minor of ``m`` (all sizes, all index subsets), factored."""
    n = m.shape[0]
    return [sp.factor(m.extract(list(rows), list(rows)).det())
            for size in range(1, n + 1) for rows in itertools.combinations(range(n), size)]


def semidefinite_verdict(expr: sp.Expr, variables, parameter: sp.Symbol | None = None,
                         sample: dict | None = None) -> tuple[str, str | None, str]:
    """Decide ``expr >= 0`` for all real ``variables`` (``expr`` a quadratic form).

    Parameters
    ----------
    expr : sympy.Expr
        ``rhs − lhs`` of a claimed inequality ``lhs <= rhs``.
    variables : sequence of sympy.Symbol
        The free signals (the claim must hold for all their real values).
    parameter : sympy.Symbol, optional
        One positive parameter the form may depend on (θ in the paper's inequalities).
    sample : dict, optional
        A parameter value for the counterexample of a ``fails`` verdict.

    Returns
    -------
    (verdict, condition, detail)
        ``("holds", None, …)``, ``("holds-if", "<sympy condition>", …)`` or
        ``("fails", None, "<counterexample>")``.
    """
    if parameter is not None and not parameter.is_positive:
        raise ValueError(f"parameter {parameter} must be declared positive")
    m = quadratic_form_matrix(expr, variables)
    region = sp.Interval.open(0, sp.oo)
    for minor in principal_minors(m):
        free = minor.free_symbols
        if free and minor.is_nonnegative:  # by the symbols' assumptions (θ, r > 0, …)
            continue
        if parameter is not None and parameter in free:
            if free - {parameter}:
                raise ValueError(f"minor {minor} depends on more than {parameter}")
            region = region.intersect(
                sp.solve_univariate_inequality(minor >= 0, parameter, relational=False))
        elif free:
            raise ValueError(f"minor {minor} depends on {free}: name the parameter")
        elif minor < 0:
            region = sp.EmptySet
    matrix_text = sp.sstr(m.tolist())
    if region.is_empty:
        return ("fails", None, _counterexample(m, variables, sample or {}))
    if region == sp.Interval.open(0, sp.oo):
        return ("holds", None, f"positive semidefinite for every admissible value: all "
                f"principal minors of M = {matrix_text} are >= 0")
    condition = region.as_relational(parameter)
    if isinstance(condition, sp.And):  # drop the 0 < θ that positivity already gives
        condition = sp.And(*[c for c in condition.args
                             if not (c.is_Relational and 0 in (c.lhs, c.rhs)
                                     and parameter in (c.lhs, c.rhs)
                                     and c.rel_op in ("<", ">"))])
    text = sp.sstr(condition)
    return ("holds-if", text, f"M = {matrix_text} is positive semidefinite exactly when "
            f"{text} (all principal minors >= 0)")


def _counterexample(m: sp.Matrix, variables, sample: dict) -> str:
    numeric = m.subs(sample)
    if numeric.free_symbols:
        return (f"the form's matrix {sp.sstr(m.tolist())} has a negative principal minor "
                "for every admissible parameter value: not positive semidefinite")
    values, vectors = np.linalg.eigh(np.array(numeric.evalf(), dtype=float))
    vector = vectors[:, 0]
    point = ", ".join(f"{v} = {c:.4g}" for v, c in zip(variables, vector, strict=True))
    given = f" with {sp.sstr(sample)}" if sample else ""
    return f"counterexample at {point}{given}: rhs - lhs = {values[0]:.4g} < 0"


def format_table(checks: list[Check], width: int = 100) -> str:
    """The checks as a plain-text table: id, equations, verdict, condition, reason."""
    import textwrap
    lines = [f"{'id':<20} {'eq.':<12} {'verdict':<16} condition / reason", "-" * width]
    for c in checks:
        head = f"{c.id:<20} {','.join(c.equations):<12} {c.verdict:<16} "
        body = (f"[{c.condition}] " if c.condition else "") + c.detail
        wrapped = textwrap.wrap(body, width - len(head)) or [""]
        lines.append(head + wrapped[0])
        lines += [" " * len(head) + more for more in wrapped[1:]]
    return "\n".join(lines)


def main(checks: list[Check]) -> None:
    """Print a table of ``checks`` (the ``python -m workbench.derivations.<group>`` entry)."""
    print(format_table(checks))

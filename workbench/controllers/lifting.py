"""A law's literal numbers lifted out of its expressions, so that laws differing only in
them share one structure.

A ``build`` law may write its numbers into its expressions as literal Floats
(``sp.Float(c)·x``) instead of symbols with values. :func:`lifted_law` replaces each by a
placeholder symbol in a canonical order, so that every parameter set of such a law has the
same expressions (one compiled library, one derived structure) and its numbers become
runtime parameters (:mod:`workbench.loop_structure`). A number that changes the shape of
an expression (a zero, which sympy drops; one in an exponent) still makes a structure of
its own.

Examples
--------
>>> import sympy as sp
>>> from workbench.controllers.law import Law
>>> x = sp.Symbol("zdot_s", real=True)
>>> lifted = lifted_law(Law(command=-sp.Float(1500.0) * x))
>>> lifted.numbers
(-1500.0,)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

__all__ = ["LiftedLaw", "lifted_law"]


@dataclass(frozen=True, eq=False)
class LiftedLaw:
    """A law's expressions with its literal Floats replaced by placeholder symbols.

    Attributes
    ----------
    command : sympy.Expr
    update : tuple of sympy.Expr
    signals : tuple of (str, sympy.Expr)
        As in :class:`workbench.controllers.controller.Law`, literals replaced.
    literals : tuple of sympy.Dummy
        The placeholders, in the canonical order of :func:`lifted_law`.
    numbers : tuple of float
        Their numbers.
    """

    command: sp.Expr
    update: tuple[sp.Expr, ...]
    signals: tuple[tuple[str, sp.Expr], ...]
    literals: tuple[sp.Dummy, ...]
    numbers: tuple[float, ...]


#: The placeholders of lifted literals, created once and reused: the i-th literal of every
#: law is the same symbol, so equal structures give equal (hashable) expressions.
_PLACEHOLDERS: list[sp.Dummy] = []
#: What every liftable literal looks like in a shape (:func:`lifted_law`).
_ANY_NUMBER = sp.Dummy("number", real=True)


def _placeholder(i: int) -> sp.Dummy:
    while len(_PLACEHOLDERS) <= i:
        _PLACEHOLDERS.append(sp.Dummy(f"literal_{len(_PLACEHOLDERS)}", real=True))
    return _PLACEHOLDERS[i]


def lifted_law(law) -> LiftedLaw:
    """The law with every literal Float of its command, updates and signals a placeholder.

    Numbers in exponents stay (``x**2.0`` is ``x·x`` in casadi, ``x**p`` would be ``pow``).
    The placeholders are numbered in a canonical order that does not see the numbers: the
    arguments of every node are visited sorted by their *shape* (the argument with every
    literal replaced by one symbol), not in sympy's stored order, which for a sum depends
    on its coefficients (``2.0*x - 1.0*z`` and ``-3.0*x + 7.0*z`` are stored in opposite
    orders). Arguments of equal shape are interchangeable, so which of them is numbered
    first does not change the result. Cached per law.
    """
    return _lifted_law(law)


@lru_cache(maxsize=256)
def _lifted_law(law) -> LiftedLaw:
    exprs = [law.command, *law.update, *law.signals.values()]
    if not any(e.has(sp.Float) for e in exprs):  # the common case: nothing to lift
        return LiftedLaw(law.command, law.update, tuple(law.signals.items()), (), ())
    shapes: dict = {}

    def shape(e):
        if isinstance(e, sp.Float):
            return _ANY_NUMBER
        if not e.args or not e.has(sp.Float):
            return e
        if e not in shapes:
            shapes[e] = (e.func(shape(e.base), e.exp) if e.is_Pow
                         else e.func(*(shape(a) for a in e.args)))
        return shapes[e]

    numbers: list[float] = []

    def lift(e):
        if isinstance(e, sp.Float):
            numbers.append(float(e))
            return _placeholder(len(numbers) - 1)
        if not e.args or not e.has(sp.Float):
            return e
        if e.is_Pow:  # the exponent is structure
            return e.func(lift(e.base), e.exp)
        args = list(e.args)
        for i in sorted(range(len(args)), key=lambda i: sp.default_sort_key(shape(args[i]))):
            args[i] = lift(args[i])
        return e.func(*args)

    lifted = [lift(e) for e in exprs]
    nm = len(law.update)
    return LiftedLaw(lifted[0], tuple(lifted[1:1 + nm]),
                     tuple(zip(law.signals, lifted[1 + nm:], strict=True)),
                     tuple(_placeholder(i) for i in range(len(numbers))), tuple(numbers))

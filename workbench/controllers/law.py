"""A sampled-data law as sympy data: what a controller builds for one plant.

At control instant ``k`` (time ``t_k = k·T_c``) a law may read

* the sampled plant states (the plant's own state symbols),
* the reference ``x1r`` and its derivatives ``x1r_dot``, ``x1r_ddot`` (:data:`REFERENCE`),
* the window integral ``I_k = T_c·(u_{k−d} + … + u_{k−1})`` (:data:`I`; Eq. 6, exact under
  the hold),
* the command reaching the plant in this period, ``u_{k−d}`` (the plant's actuator
  symbol; for ``d = 0`` it is the period's own command, unknown when the law runs, and is
  passed as 0 — a law that needs it must handle ``d = 0`` itself),
* its own memory ``m_k`` (symbols it declares), and the constant ``T_c`` (:data:`T_c`).

It returns the command ``u_k = g(…)``, the memory update ``m_{k+1} = h(…, u_k)`` (the
command enters as the symbol :data:`u`) and named signals to log (which may also use
``u``). The :class:`~workbench.controllers.controller.Controller` that builds it is
declared without sympy (:mod:`workbench.controllers.controller`).

Examples
--------
>>> from workbench.controllers.registry import get_controller
>>> from workbench.models.registry import get_plant
>>> law = get_controller("lqr").law(get_plant("quarter-car"))
>>> law.memory, sorted(law.reported)
((), ['gain'])
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import lru_cache

import sympy as sp

from workbench.core.expression import as_expression

__all__ = ["REFERENCE", "I", "Law", "T_c", "u", "x1r", "x1r_ddot", "x1r_dot"]

#: The command u_k of the period (in memory updates and logged signals).
u = sp.Symbol("u", real=True)
#: Window integral I_k = ∫_{t_k−τ}^{t_k} u ds = T_c·Σ_{i=1..d} u_{k−i} (Eq. 6).
I = sp.Symbol("I", real=True)  # noqa: E741
#: Reference x1r(t) of the sprung-mass position and its first two derivatives (Eq. 5).
x1r, x1r_dot, x1r_ddot = sp.symbols("x1r x1r_dot x1r_ddot", real=True)
REFERENCE = (x1r, x1r_dot, x1r_ddot)
#: Control period T_c [s].
T_c = sp.Symbol("T_c", positive=True)


@lru_cache(maxsize=4096)
def _free_symbols(expr: sp.Expr) -> frozenset:
    """``expr.free_symbols``, once per expression: a sweep builds a law per point, and the
    laws of one structure share their expressions (sympy recomputes the set per call)."""
    return frozenset(expr.free_symbols)


#: Keys of the laws that passed :meth:`Law.check` (symbols and the plant's identity).
_CHECKED: set = set()


@lru_cache(maxsize=4096)
def _has_non_finite(expr: sp.Expr) -> bool:
    """Whether ``expr`` holds nan or an infinity (once per expression, as above)."""
    return bool(expr.has(sp.nan, sp.zoo, sp.oo, -sp.oo))


@dataclass(frozen=True, eq=False)
class Law:
    """One controller built for one plant (see the module docstring).

    Attributes
    ----------
    command : sympy.Expr
        ``u_k``, in the readable signals and the memory.
    memory : tuple of sympy.Symbol
        ``m_k`` (empty for a static law).
    initial : tuple of float
        ``m_0``.
    update : tuple of sympy.Expr
        ``m_{k+1}``, may contain :data:`u`.
    signals : Mapping[str, sympy.Expr]
        Logged signals (held over the period), may contain :data:`u`.
    values : Mapping[sympy.Symbol, float]
        Numbers of the law's own parameter symbols (substituted by every backend). Numbers
        that vary with the law's parameters or the plant's belong here, as symbols in the
        expressions: the expressions (the law's *structure*) are then the same for every
        parameter set, and the compiled backends build one library for the structure and
        pass the numbers at run time (:func:`workbench.codegen.casadi_loop.structure`); the
        sympy part can be built once and cached. A law with literal numbers
        (``sp.Float(c)·x``) still works: the compiled backends lift its Floats into the
        runtime parameters too (:func:`workbench.codegen.casadi_loop.lifted_law`), but a
        number that changes the shape of an expression (a zero, which sympy drops; one in
        an exponent) compiles once per parameter set.
    reported : Mapping[str, object]
        Numbers computed when the law was built (e.g. an LQR gain), for the JSON.
    warnings : tuple of str
        What makes this law doubtful on this plant (an assumption it is built on that
        the plant's numbers violate), one sentence each; every run repeats them.
    parameters : tuple of sympy.Symbol
        The law's own parameter symbols whose numbers are not in ``values`` yet: a law
        *structure* (what a controller's ``structure`` returns), filled by
        :meth:`with_numbers` from the numbers of its ``numbers`` (by name). Empty for a
        law whose numbers are its ``values``.
    """

    command: sp.Expr
    memory: tuple[sp.Symbol, ...] = ()
    initial: tuple[float, ...] = ()
    update: tuple[sp.Expr, ...] = ()
    signals: Mapping[str, sp.Expr] = field(default_factory=dict)
    values: Mapping[sp.Symbol, float] = field(default_factory=dict)
    reported: Mapping[str, object] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    parameters: tuple[sp.Symbol, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "command", as_expression(self.command, "law: command"))
        object.__setattr__(self, "memory", tuple(self.memory))
        object.__setattr__(self, "initial", tuple(float(v) for v in self.initial))
        object.__setattr__(self, "update", tuple(as_expression(e, "law: update")
                                                 for e in self.update))
        object.__setattr__(self, "signals", {k: as_expression(v, f"law: signal {k}")
                                             for k, v in self.signals.items()})
        object.__setattr__(self, "values", dict(self.values))
        object.__setattr__(self, "parameters", tuple(self.parameters))
        if not all(isinstance(s, sp.Symbol) for s in self.parameters):
            raise ValueError("law: parameters must be sympy Symbols")
        if not (len(self.memory) == len(self.initial) == len(self.update)):
            raise ValueError(f"law: {len(self.memory)} memory symbols, {len(self.initial)} "
                             f"initial values and {len(self.update)} updates must agree")
        if u in _free_symbols(self.command):
            raise ValueError("law: the command cannot depend on itself (the symbol u)")
        bad = [f"{s} = {v!r}" for s, v in self.values.items() if not math.isfinite(float(v))]
        bad += [f"initial {s} = {v!r}" for s, v in zip(self.memory, self.initial, strict=True)
                if not math.isfinite(v)]
        if bad:
            raise ValueError(f"law: numbers must be finite (got {', '.join(bad)})")
        for what, exprs in (("command", [self.command]), ("update", self.update),
                            ("signals", list(self.signals.values()))):
            if any(_has_non_finite(e) for e in exprs):
                raise ValueError(f"law: its {what} has a non-finite constant (nan or oo)")

    @property
    def symbols(self) -> tuple[sp.Symbol, ...]:
        """Every parameter symbol of the law's own: those of ``values`` and
        ``parameters``."""
        return (*self.values, *(s for s in self.parameters if s not in self.values))

    def with_numbers(self, numbers) -> Law:
        """This law structure with its numbers: ``numbers`` a
        :class:`~workbench.controllers.controller.LawNumbers` whose ``values`` name every
        symbol of :attr:`parameters` (``ValueError`` naming the missing ones)."""
        by_name = {str(s): s for s in self.parameters}
        missing = sorted(set(by_name) - set(numbers.values))
        if missing:
            raise ValueError(f"law: no number for its parameters {', '.join(missing)}")
        values = {**self.values, **{by_name[k]: float(v) for k, v in numbers.values.items()
                                    if k in by_name}}
        return replace(self, values=values, parameters=(), initial=tuple(numbers.initial),
                       reported=dict(numbers.reported), warnings=tuple(numbers.warnings))

    @property
    def is_passive(self) -> bool:
        """Whether the law commands no force at all (``u ≡ 0``)."""
        return self.command == 0

    def readable(self, plant) -> tuple[sp.Symbol, ...]:
        """Every symbol the law may read on ``plant`` (its inputs, in the backends' order:
        states, reference, I, u_{k−d}, memory)."""
        return (*plant.states, *REFERENCE, I, plant.actuator, *self.memory)

    def check(self, plant, name: str) -> None:
        """``ValueError`` if an expression reads a symbol it may not (or has no value).

        Besides its inputs a law may use its own parameter symbols and the plant's (the
        nominal numbers a model-based law is designed with, e.g. the spring of Eq. 12).
        A law passes or fails by its symbols alone, so a pass is remembered (a sweep builds
        one law per point, all of one structure).
        """
        plant_symbols = frozenset(plant.symbolic.symbols.values())
        key = (id(plant), plant.states, plant.actuator, self.command, self.update,
               tuple(self.signals.items()), self.memory, frozenset(self.symbols),
               plant_symbols)
        if key in _CHECKED:
            return
        self._check(plant, plant_symbols, name)
        if len(_CHECKED) >= 4096:
            _CHECKED.clear()
        _CHECKED.add(key)

    def _check(self, plant, plant_symbols, name: str) -> None:
        inputs = {*plant.states, *REFERENCE, I, plant.actuator}
        parameters = {T_c, u, *self.symbols, *plant_symbols}
        memory = list(self.memory)
        if not all(isinstance(m, sp.Symbol) for m in memory) or len(set(memory)) < len(memory):
            raise ValueError(f"controller {name}: its memory must be distinct sympy Symbols "
                             f"(got {memory})")
        clash = sorted(str(m) for m in memory if m in inputs | parameters)
        if clash:
            raise ValueError(f"controller {name}: its memory symbols {', '.join(clash)} are "
                             "also inputs or parameters of the loop: name them apart")
        allowed = {*self.readable(plant), T_c, *self.symbols, *plant_symbols}
        for what, exprs in (("command", [self.command]), ("update", self.update),
                            ("signals", list(self.signals.values()))):
            extra = set().union(*(_free_symbols(e) for e in exprs)) - allowed
            if what != "command":
                extra -= {u}
            if extra:
                known = {str(s) for s in allowed}
                twins = sorted(str(s) for s in extra if str(s) in known)
                hint = (f" ({', '.join(twins)}: a symbol of that name exists with other "
                        "assumptions — use the plant's own symbol, or sympy.Symbol(name, "
                        "real=True))" if twins else "")
                raise ValueError(f"controller {name}: its {what} reads "
                                 f"{', '.join(sorted(map(str, extra)))}, which is neither "
                                 "a readable signal of the plant nor a parameter with a "
                                 f"value{hint}")



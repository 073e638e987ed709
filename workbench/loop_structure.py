"""What a closed loop is for every parameter set of its structure, derived once.

A loop's *structure* is its plant's expressions and its law's, with every number a
symbol: the compiled and generated forms depend on it, not on the numbers. A
:class:`LoopStructure` holds what the consumers need of it without sympy:

* the names — the per-sample rows every backend returns (states, ``u``, ``u_applied``,
  the law's signals, the plant's outputs), the law's memory and signals, the plant's
  shape — and whether the law commands no force at all;
* the order of the runtime parameter vector ``p`` of the compiled forms
  (:attr:`LoopStructure.parameters`: the names of every parameter symbol — the plant's,
  the law's and ``T_c`` — sorted as sympy sorts them, then the placeholders of literal
  numbers a ``build`` law wrote into its expressions);
* generated numeric code of the law at rest (:meth:`LoopStructure.law_at_rest`: the
  command, its Jacobian in the states, ``I`` and ``u_{k−d}``, and the memory update with
  its Jacobians, at x = 0, road 0, reference 0, as functions of the numbers and the
  memory): the linearisation of :mod:`workbench.lti.linear_loop` at a new parameter set
  is a call, not a sympy session. Every ``Min``/``Max``/``Piecewise`` branch is kept, so a
  memory sitting on its clip (θ̂(0) = θ_max) is treated as sympy would.

For a loop of a built-in plant and a built-in controller (both with a ``source_key`` and
both defined by the workbench's own functions:
:func:`~workbench.core.source_digest.own_source_key`) the key is computable without sympy
(:func:`workbench.core.source_digest.derivation_key` of the names, the controller's
structural choices and the workbench's sources), and the structure is cached on disk
(:class:`workbench.core.cache.Store` ``"forms"``): a warm command reads two small files.
Any other loop (a plug-in, a plant built in a script, a built-in whose functions were
replaced) is derived from its expressions, keyed by them, once per process.

Examples
--------
>>> from workbench.closed_loop import ClosedLoop
>>> structure = ClosedLoop.build("adaptive").structure
>>> structure.memory, structure.signals
(('theta_hat',), ('theta_hat', 'e1', 'e2'))
>>> structure.parameters[:3]
('T_c', 'c_s', 'c_u')
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, fields

__all__ = ["LoopStructure", "loop_structure"]

#: Everything :meth:`LoopStructure.law_at_rest` returns, in order.
AT_REST = ("command", "command_row", "update", "moved", "kept")


@dataclass(frozen=True, eq=False)
class LoopStructure:
    """The structure of a closed loop (see the module docstring).

    Attributes
    ----------
    key : str
        The cache key (``loop-…``).
    states, outputs : tuple of str
        The plant's state and output names.
    memory, signals : tuple of str
        The law's memory and logged-signal names.
    parameters : tuple of str
        The names of the runtime parameter vector ``p``, in its order (the literal
        placeholders last).
    literals : int
        How many of :attr:`parameters` are placeholders of a ``build`` law's literal
        numbers (their numbers come from that law, per parameter set).
    passive : bool
        The command is 0 whatever the numbers.
    bounded : tuple of int
        Indices of the states whose magnitude is bounded by the divergence check.
    tracked : int or None
        Index of the state the reference is for.
    non_real : tuple of str
        The law's outputs whose expressions hold a non-real constant (``sympy.I``), as
        messages name them (``its command``, ``its update of M``, ``its signal S``): no
        backend can compute such a law (empty for every sane law).
    """

    key: str
    states: tuple[str, ...]
    outputs: tuple[str, ...]
    memory: tuple[str, ...]
    signals: tuple[str, ...]
    parameters: tuple[str, ...]
    literals: int
    passive: bool
    bounded: tuple[int, ...]
    tracked: int | None
    non_real: tuple[str, ...] = ()
    functions: dict = None  # generated code: {"law_at_rest": …}

    @property
    def rows(self) -> tuple[str, ...]:
        """Names of the per-sample rows, in order: states, ``u``, ``u_applied``, the law's
        signals, the plant's outputs."""
        return (*self.states, "u", "u_applied", *self.signals, *self.outputs)

    @property
    def output_names(self) -> tuple[str, ...]:
        """How each of the law's outputs ``[u, m_next…, signals…]`` is named in messages:
        ``its command``, ``its update of theta_hat``, ``its signal e1``."""
        return ("its command", *(f"its update of {m}" for m in self.memory),
                *(f"its signal {name}" for name in self.signals))

    @property
    def sizes(self) -> dict[str, int]:
        """``nx``, ``nm``, ``ns``, ``ny`` and ``rows`` (per-sample rows)."""
        nx, nm, ns, ny = (len(self.states), len(self.memory), len(self.signals),
                          len(self.outputs))
        return {"nx": nx, "nm": nm, "ns": ns, "ny": ny, "rows": nx + 2 + ns + ny}

    @property
    def named_parameters(self) -> tuple[str, ...]:
        """:attr:`parameters` without the literal placeholders."""
        return self.parameters[:len(self.parameters) - self.literals]

    def law_at_rest(self, values: dict[str, float], memory) -> dict:
        """The law at rest at these numbers (``values`` by name, ``memory`` the frozen
        memory), as floats: ``command`` (a number), ``command_row`` (∂u/∂(x, I, u_{k−d})),
        ``update`` (the memory update), ``moved`` (its Jacobian in x, the reference, I,
        u_{k−d}) and ``kept`` (in the memory). Raises ``ValueError`` if one is not a real
        number there (a law not differentiable at rest)."""
        try:
            out = self.functions["law_at_rest"](values, tuple(memory))
            return {name: _real(value) for name, value in zip(AT_REST, out, strict=True)}
        except (ArithmeticError, ValueError, TypeError) as exc:
            raise ValueError(f"not differentiable to a number at rest ({type(exc).__name__}"
                             f": {exc})") from None

    def to_json(self) -> bytes:
        return json.dumps({f.name: getattr(self, f.name) for f in fields(self)
                           if f.name != "functions"}).encode()

    @classmethod
    def from_json(cls, data: bytes, functions: dict) -> LoopStructure:
        doc = json.loads(data)
        return cls(str(doc["key"]), tuple(doc["states"]), tuple(doc["outputs"]),
                   tuple(doc["memory"]), tuple(doc["signals"]), tuple(doc["parameters"]),
                   int(doc["literals"]), bool(doc["passive"]),
                   tuple(int(i) for i in doc["bounded"]),
                   None if doc["tracked"] is None else int(doc["tracked"]),
                   tuple(doc["non_real"]), functions)


def _real(value):
    """``value`` (a number or nested tuples of numbers) as floats; ``ValueError`` if one is
    complex or not a number."""
    if isinstance(value, tuple | list):
        return [_real(v) for v in value]
    if isinstance(value, complex):
        if value.imag != 0:
            raise ValueError(f"a complex value {value}")
        value = value.real
    return float(value)


_MEMO: dict[str, LoopStructure] = {}


def loop_structure(loop) -> LoopStructure:
    """The :class:`LoopStructure` of ``loop`` (a :class:`~workbench.closed_loop.ClosedLoop`):
    from the cache for a built-in plant and controller, else derived from the expressions.
    ``ValueError`` if the structure is unusable (a law reading what it may not, signal
    names clashing with the rows)."""
    plant, controller = loop.plant, loop.controller
    plant_source, controller_source = plant.own_source_key, controller.own_source_key
    if plant_source is not None and controller_source is not None and controller.split:
        from workbench.core.source_digest import derivation_key
        key = "loop-" + derivation_key("loop", plant_source, controller_source,
                                       controller.key_of(loop.controller_params, loop.settings))
        found = _MEMO.get(key)
        if found is None:
            found = _cached(key, lambda: _symbolic_parts(loop))
            _MEMO[key] = found
        return found
    parts = _symbolic_parts(loop)
    key = "loop-" + _symbolic_key(loop, parts)
    found = _MEMO.get(key)
    if found is None:
        found = _derive(key, loop, parts)
        if len(_MEMO) > 512:
            _MEMO.clear()
        _MEMO[key] = found
    return found


def _cached(key: str, parts: Callable) -> LoopStructure:
    """The structure ``key`` from the store, derived (and saved) only if it is absent."""
    from workbench.core.cache import Store
    from workbench.core.numeric_code import load_functions
    store = Store("forms")
    meta = store.load(f"{key}.json")
    if meta is not None:
        try:
            structure = LoopStructure.from_json(meta, None)
            functions = load_functions(store, f"{key}.py", lambda: _source(*parts()))
            return LoopStructure(**{**{f.name: getattr(structure, f.name)
                                       for f in fields(structure)}, "functions": functions})
        except (ValueError, KeyError, TypeError):
            pass
    derived = parts()
    source = _source(*derived)
    structure = _derive(key, derived[0], derived, source)
    store.save(f"{key}.py", source.encode())
    store.save(f"{key}.json", structure.to_json())
    return structure


def _symbolic_parts(loop):
    """``(loop, law, literals)``: the law with its numbers as symbols — a split
    controller's structure, or a ``build`` law with its literal numbers lifted to
    placeholders — and those placeholders."""
    controller = loop.controller
    if controller.split:
        law = controller.law_structure(loop.plant, loop.controller_params, loop.settings)
        return loop, law, ()
    from dataclasses import replace

    from workbench.controllers.lifting import lifted_law
    built = loop.law
    lifted = lifted_law(built)
    law = replace(built, command=lifted.command, update=lifted.update,
                  signals=dict(lifted.signals), parameters=tuple(built.values),
                  values={})
    return loop, law, lifted.literals


def _symbolic_key(loop, parts) -> str:
    import sympy as sp

    from workbench.core.source_digest import derivation_key
    _, law, literals = parts
    m = loop.plant.symbolic
    return derivation_key("loop-symbolic", sp.srepr((
        m.states, m.actuator, m.road, m.rhs, tuple(m.outputs.items()),
        tuple(sorted(m.symbols.items())), m.bounded, m.tracked, law.command, law.update,
        tuple(law.signals.items()), law.memory, law.parameters, literals)))


def _sorted_parameters(loop, law, literals) -> tuple:
    import sympy as sp

    from workbench.controllers.law import T_c
    symbols = {*loop.plant.symbolic.symbols.values(), *law.parameters, T_c}
    return (*sorted(symbols, key=sp.default_sort_key), *literals)


def _derive(key: str, loop, parts, source: str | None = None) -> LoopStructure:
    from workbench.core.numeric_code import load_source
    _, law, literals = parts
    plant = loop.plant
    shape = plant.shape
    names = (*shape.states, "u", "u_applied", *law.signals, *shape.outputs)
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ValueError(f"controller {loop.controller.name}: signal names "
                         f"{', '.join(duplicates)} clash with the plant's states, outputs or "
                         "u/u_applied")
    parameters = tuple(str(s) for s in _sorted_parameters(loop, law, literals))
    import sympy as sp
    outputs = [law.command, *law.update, *law.signals.values()]
    what = ("its command", *(f"its update of {m}" for m in law.memory),
            *(f"its signal {name}" for name in law.signals))
    non_real = tuple(w for w, e in zip(what, outputs, strict=True) if e.has(sp.I))
    return LoopStructure(
        key=key, states=shape.states, outputs=shape.outputs,
        memory=tuple(map(str, law.memory)), signals=tuple(law.signals),
        parameters=parameters, literals=len(literals), passive=bool(law.command == 0),
        bounded=shape.bounded, tracked=shape.tracked, non_real=non_real,
        functions=load_source(source if source is not None else _source(*parts)))


def _source(loop, law, literals) -> str:
    """Generated code of the law at rest (see :meth:`LoopStructure.law_at_rest`)."""
    import sympy as sp

    from workbench.controllers.law import REFERENCE, I, u
    from workbench.core.numeric_code import Function, python_source
    plant = loop.plant
    inputs = (*plant.states, *REFERENCE, I, plant.actuator)
    rest = dict.fromkeys(inputs, 0)
    updates = [e.xreplace({u: law.command}) for e in law.update]

    def jacobian(exprs, symbols):
        if not exprs or not symbols:
            return [[] for _ in exprs]
        matrix = sp.Matrix(list(exprs)).jacobian(sp.Matrix(list(symbols))).xreplace(rest)
        return [[matrix[i, j] for j in range(matrix.cols)] for i in range(matrix.rows)]

    command_row = jacobian([law.command], (*plant.states, I, plant.actuator))[0]
    outputs = [law.command.xreplace(rest), command_row,
               [e.xreplace(rest) for e in updates], jacobian(updates, inputs),
               jacobian(updates, law.memory)]
    return python_source([Function("law_at_rest", outputs, {"m": law.memory})])

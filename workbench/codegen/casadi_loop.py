"""A closed loop as casadi Functions, lowered from its sympy expressions.

Every Function is built from the plant's and the law's expressions through
:func:`workbench.codegen.lowering.to_casadi`; nothing is retyped, nothing depends on which plant
or controller the loop holds. The same Functions feed the casadi backend (casadi's virtual
machine) and the C code of :mod:`workbench.codegen`. Sizes: ``nx`` states, ``nm`` memory
values, ``ns`` logged signals, ``ny`` plant outputs
(:class:`workbench.closed_loop.ClosedLoop`).

Two forms (:func:`casadi_functions`, ``runtime_parameters``):

* **constants** (the default): every parameter is a casadi constant, folded by casadi; one
  set of Functions per parameter set. The embedded C package (one controller for one
  parameter set) and the checks against the sympy expressions use this form.
* **runtime parameters**: the parameters are inputs. ``wb_parameters(p) -> P`` takes
  ``p``, the numbers of :func:`parameter_symbols` in that order (:func:`parameter_vector`),
  and appends the numbers derived from them alone (the parts of the expression graph that
  depend on the parameters only, ``1/m_u``, ``k1·k2``, …, found by
  :func:`casadi.extract_parametric`): computed once per parameter set, as the constant
  form folds them (the same operations, so the same results), instead of every step.
  Every other Function takes ``P`` as one more input. The Functions then do not depend on
  the numbers: they are built once per *structure* (:func:`structure`: the plant's and the
  law's expressions, the parameter symbols, ``dt`` and, for ``wb_period``, the control
  period and the delay) and shared by every loop of it, and so is the ``c`` backend's
  compiled library. Literal Floats in the law's expressions (a law that does not put its
  numbers in :attr:`Law.values`) are lifted into ``p`` as well (:func:`lifted_law`), so
  such a law shares them too unless its numbers change the shape of its expressions (a
  zero that sympy drops, a number in an exponent).

Functions (names as in the generated C; ``P`` only in the runtime form):

* ``wb_plant(x, u_applied, q, qdot[, P]) -> xdot``;
* ``wb_outputs(x, u_applied, q, qdot[, P]) -> y`` — the plant's outputs, in order;
* ``wb_control(x, ref, I, u_applied, m[, P]) -> (u, m_next, signals)`` — the law: command,
  memory update (at the command) and logged signals;
* ``wb_rk4(x, u_applied, road[, P]) -> x_next`` — one classical RK4 step, ``road`` =
  (q, q̇) at the start, midpoint and end (left limit) of the step;
* ``wb_step(x, u_applied, road[, P]) -> (x_next, y)`` — the RK4 step with the outputs at
  its start (the first stage's ẋ reused where an output is a state derivative would be an
  optimisation the plant does not declare; the outputs are evaluated once);
* ``wb_period(state, ref, roads, u_applied[, P]) -> (state_next, samples, u)`` — one
  control period of the whole loop (``state`` = x, m, the in-flight sum of the delay
  line), the command reaching the plant given (the caller keeps the delay line);
* ``wb_parameters(p) -> P`` (runtime form only).

Examples
--------
>>> from workbench.closed_loop import ClosedLoop
>>> loop = ClosedLoop.build("passive")
>>> float(casadi_functions(loop)["wb_plant"]([0, 0, 0, 0], 324.0, 0, 0)[1])
1.0
>>> f = casadi_functions(loop, runtime_parameters=True)
>>> full = f["wb_parameters"](parameter_vector(loop))
>>> float(f["wb_plant"]([0, 0, 0, 0], 324.0, 0, 0, full)[1])
1.0
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np
import sympy as sp

from workbench.codegen.lowering import law_arguments, law_expressions, plant_arguments, to_casadi
from workbench.controllers.law import u
from workbench.controllers.lifting import LiftedLaw, lifted_law
from workbench.core.expression import as_expression

__all__ = ["LiftedLaw", "Structure", "casadi_functions", "casadi_simulator", "lifted_law",
           "parameter_symbols", "parameter_vector", "sizes", "structure"]


def sizes(loop) -> dict[str, int]:
    """``nx``, ``nm``, ``ns``, ``ny`` and ``rows`` (per-sample rows) of a loop
    (:attr:`~workbench.loop_structure.LoopStructure.sizes`)."""
    return loop.structure.sizes


# --- the runtime parameters ----------------------------------------------------------------

def parameter_symbols(loop) -> tuple[sp.Symbol, ...]:
    """The order of the runtime parameter vector ``p``: every symbol of ``loop.values``
    (the plant's, the law's, ``T_c``) sorted by name (:func:`sympy.default_sort_key`, so
    that the order does not depend on how a law filled its dict), then the placeholders
    of the law's literals (:func:`lifted_law`)."""
    return (*_sorted_symbols(frozenset(loop.values)), *lifted_law(loop.law).literals)


@lru_cache(maxsize=64)
def _sorted_symbols(symbols: frozenset) -> tuple[sp.Symbol, ...]:
    # Sorting by default_sort_key prints every symbol: once per set, not once per point.
    return tuple(sorted(symbols, key=sp.default_sort_key))


def parameter_vector(loop) -> np.ndarray:
    """``p`` of ``loop``: the numbers of :func:`parameter_symbols`, in that order (the
    loop's own :attr:`~workbench.closed_loop.ClosedLoop.parameter_vector`, which needs no
    sympy; the order is the same sort of the same symbols)."""
    return loop.parameter_vector


class Structure:
    """A loop standing for every loop of its structure: equal and hashed by
    :attr:`key`, the cache key of the runtime-parameter forms.

    Attributes
    ----------
    loop : ClosedLoop
        The loop it was made from (any loop of the structure builds the same forms).
    key : tuple
        The plant's states, inputs and expressions, the law's memory and lifted
        expressions, :func:`parameter_symbols`, ``dt`` and, with ``period``, the control
        period and the delay (``wb_period`` holds them; the C library does not).
    """

    __slots__ = ("_hash", "key", "loop")

    def __init__(self, loop, period: bool = True) -> None:
        plant, settings, lifted = loop.plant, loop.settings, lifted_law(loop.law)
        key = (plant.states, plant.actuator, tuple(plant.road), tuple(plant.rhs),
               tuple(plant.outputs.items()), loop.law.memory, lifted.command, lifted.update,
               lifted.signals, parameter_symbols(loop), settings.dt)
        if period:
            key += (settings.control_period, loop.delay_steps)
        self.loop, self.key, self._hash = loop, key, hash(key)

    def __eq__(self, other) -> bool:
        return isinstance(other, Structure) and self.key == other.key

    def __hash__(self) -> int:
        return self._hash


def structure(loop, period: bool = True) -> Structure:
    """The :class:`Structure` of ``loop`` (``period``: with the control period and the
    delay, which only ``wb_period`` depends on), made once per loop (a sweep asks for it
    per point; hashing its key walks every expression)."""
    core = loop.core
    name = "_structure_with_period" if period else "_structure"
    made = core.__dict__.get(name)
    if made is None:
        made = Structure(core, period)
        object.__setattr__(core, name, made)
    return made


# --- the Functions ---------------------------------------------------------------------------

def casadi_functions(loop, runtime_parameters: bool = False) -> dict[str, ca.Function]:
    """The casadi Functions of one closed loop (see the module docstring).

    ``runtime_parameters=False``: the parameters as constants, cached per parameter set;
    ``True``: one more input ``P`` (``wb_parameters(p)``, ``p`` = :func:`parameter_vector`)
    and the Function ``wb_parameters``, cached per :func:`structure`.
    """
    if runtime_parameters:
        return _runtime_functions(structure(loop))
    return _functions(loop.core)


@lru_cache(maxsize=32)
def _functions(loop) -> dict[str, ca.Function]:
    # Parameters enter as casadi constants, not as numbers substituted in sympy: sympy would
    # distribute a numeric factor over a sum (θ·(f + u) → θ·f_1 + θ·f_2 + …), longer code.
    constants = {symbol: ca.SX(float(value)) for symbol, value in loop.values.items()}
    return _build(loop, constants, law_expressions(loop))


@lru_cache(maxsize=32)
def _runtime_functions(key: Structure) -> dict[str, ca.Function]:
    loop, lifted = key.loop, lifted_law(key.loop.law)
    symbols = parameter_symbols(loop)
    substituted = [e.xreplace({u: lifted.command}) for e in
                   (*lifted.update, *(e for _, e in lifted.signals))]
    law_exprs = [lifted.command, *substituted]
    p = ca.SX.sym("p", len(symbols))
    named = {symbol: p[i] for i, symbol in enumerate(symbols)}
    # Whole subexpressions in the parameters alone (1/m_u) become inputs before they are
    # lowered: lowered, x·(1/m_u) would be fused by casadi into a division at every step.
    derived = _parameter_subexpressions([*loop.plant.rhs, *loop.plant.outputs.values(),
                                         *law_exprs], set(symbols))
    d = ca.SX.sym("d", len(derived))
    inputs = {**named, **{e: d[j] for j, e in enumerate(derived)}}
    values = ca.vertcat(p, *(to_casadi(e, named) for e in derived))
    return _build(loop, inputs, law_exprs, (p, ca.vertcat(p, d), values))


def _parameter_subexpressions(exprs, symbols: set) -> list[sp.Expr]:
    """The largest subexpressions of ``exprs`` in the parameters alone, each once, in the
    order met (:func:`workbench.codegen.lowering.to_casadi` looks a subexpression up in its
    inputs before it lowers it: the same operations as the constant form's folding)."""
    found: dict[sp.Expr, None] = {}
    seen: set = set()

    def walk(e):
        if e in seen or not e.args:
            return
        seen.add(e)
        free = e.free_symbols
        if free and free <= symbols:
            found.setdefault(e)
            return
        for a in e.args:
            walk(a)

    for e in exprs:
        walk(as_expression(e, "expression"))
    return list(found)


def _build(loop, parameters: dict, law_exprs: list, runtime: tuple | None = None
            ) -> dict[str, ca.Function]:
    """The Functions with ``parameters`` ({symbol or subexpression: SX}) and the law's
    ``[u, m_next…, signals…]`` (command substituted). ``runtime``: ``(p, base, values)``,
    the parameter symbols, the SX the parameters were given as (``p`` and the whole
    subexpressions of :func:`_parameter_subexpressions`) and their values in ``p``: the
    runtime form (``P`` appended to every Function's inputs, and ``wb_parameters``)."""
    n = sizes(loop)
    settings = loop.settings
    x = ca.SX.sym("x", n["nx"])
    u_applied, q, qdot = ca.SX.sym("u_applied"), ca.SX.sym("q"), ca.SX.sym("qdot")
    ref, integral = ca.SX.sym("ref", 3), ca.SX.sym("I")
    m = ca.SX.sym("m", n["nm"])
    plant_in = dict(zip(plant_arguments(loop), [*ca.vertsplit(x), u_applied, q, qdot],
                        strict=True))

    def lower(expr, inputs):
        return to_casadi(expr, {**inputs, **parameters})

    xdot = ca.vertcat(*[lower(e, plant_in) for e in loop.plant.rhs])
    y = ca.vertcat(*[lower(e, plant_in) for e in loop.plant.outputs.values()])
    law_in = dict(zip(law_arguments(loop),
                      [*ca.vertsplit(x), *ca.vertsplit(ref), integral, u_applied,
                       *(ca.vertsplit(m) if n["nm"] else [])], strict=True))
    exprs = [lower(e, law_in) for e in law_exprs]
    u_k = exprs[0]
    m_next = ca.vertcat(*exprs[1:1 + n["nm"]])
    signals = ca.vertcat(*exprs[1 + n["nm"]:])
    extra, extra_names, functions = [], [], {}
    if runtime is not None:
        # The rest of what depends on the parameters alone (a product of two gains inside
        # a longer product, …: the parts the constant form folds) is computed once per
        # parameter set by wb_parameters too, not at every step: the same operations on
        # the same numbers, so the same results as the constant form, at its speed.
        p, base, values = runtime
        (xdot, y, u_k, m_next, signals), derived, more = ca.extract_parametric(
            [xdot, y, u_k, m_next, signals], base)
        extra, extra_names = [ca.vertcat(base, *derived)], ["P"]
        full = ca.vertcat(values, *ca.substitute(more, [base], [values]))
        functions["wb_parameters"] = ca.Function("wb_parameters", [p], [full], ["p"], ["P"])

    def function(name, inputs, outputs, names_in, names_out):
        return ca.Function(name, [*inputs, *extra], outputs, [*names_in, *extra_names],
                           names_out)

    plant = function("wb_plant", [x, u_applied, q, qdot], [xdot],
                     ["x", "u_applied", "q", "qdot"], ["xdot"])
    outputs = function("wb_outputs", [x, u_applied, q, qdot], [y],
                       ["x", "u_applied", "q", "qdot"], ["y"])
    control = function("wb_control", [x, ref, integral, u_applied, m],
                       [u_k, m_next, signals],
                       ["x", "ref", "I", "u_applied", "m"], ["u", "m_next", "signals"])

    # Classical RK4 (the contract): the force held, the road at the stage times.
    road = ca.SX.sym("road", 6)  # q, q̇ at start, midpoint, end (left limit)
    dt = settings.dt
    k1 = plant(x, u_applied, road[0], road[1], *extra)
    k2 = plant(x + dt / 2 * k1, u_applied, road[2], road[3], *extra)
    k3 = plant(x + dt / 2 * k2, u_applied, road[2], road[3], *extra)
    k4 = plant(x + dt * k3, u_applied, road[4], road[5], *extra)
    x_next = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    rk4 = function("wb_rk4", [x, u_applied, road], [x_next],
                   ["x", "u_applied", "road"], ["x_next"])
    # The step and the outputs at its start in one Function, common subexpressions merged
    # (ca.cse): an output that is a state derivative (z̈_s) is then the first stage's,
    # not a fifth evaluation of the plant (and a runtime 1/m_s is computed once, not four
    # times).
    merged = ca.cse([x_next, outputs(x, u_applied, road[0], road[1], *extra)])
    step = function("wb_step", [x, u_applied, road], merged,
                    ["x", "u_applied", "road"], ["x_next", "y"])

    # The whole loop over one control period (per RK4 steps), outputs of every sample.
    # The command reaching the plant, u_{k−d}, is an input: the caller keeps the delay line
    # (for d >= 1 that command is known before the period starts; for d = 0 it is the
    # period's own command and the input is ignored). A delay line inside the Function
    # would make its size, build time and memory grow with d (a 0.5 s delay: 2.3 GB).
    d = loop.delay_steps
    per = settings.steps_per_control
    state = ca.SX.sym("state", n["nx"] + n["nm"] + 1)  # x, m, in-flight sum
    roads = ca.SX.sym("roads", 6, per)
    fed = ca.SX.sym("u_applied")
    xs, ms, flight = state[:n["nx"]], state[n["nx"]:n["nx"] + n["nm"]], state[-1]
    arriving = fed if d else ca.SX(0.0)  # d = 0: the law reads 0 (its own command)
    u_k, m_next_k, signals_k = control(xs, ref, settings.control_period * flight, arriving,
                                       ms, *extra)
    if d:
        ua_k = fed
        flight_next = flight + (u_k - ua_k)  # the same order as the other backends
    else:
        ua_k, flight_next = u_k, flight
    columns = []
    xk = xs
    for j in range(per):
        yk = outputs(xk, ua_k, roads[0, j], roads[1, j], *extra)
        columns.append(ca.vertcat(xk, u_k, ua_k, signals_k, yk))
        xk = rk4(xk, ua_k, roads[:, j], *extra)
    period = function("wb_period", [state, ref, roads, fed],
                      [ca.vertcat(xk, m_next_k, flight_next), ca.horzcat(*columns), u_k],
                      ["state", "ref", "roads", "u_applied"],
                      ["state_next", "samples", "u"])
    functions.update({f.name(): f for f in (plant, outputs, control, rk4, step, period)})
    return functions


def casadi_simulator(functions: dict[str, ca.Function], periods: int) -> ca.Function:
    """``wb_simulate(state0, refs, roads, applied[, p]) -> (states, samples, commands)`` over
    ``periods`` control periods (``p`` if ``functions`` are of the runtime form).

    ``refs`` is 3 × periods, ``roads`` 6 × (per·periods), ``applied`` 1 × periods (the
    command reaching the plant in each period); ``samples`` has one row per name of
    :attr:`ClosedLoop.rows` and per·periods columns, ``states`` the state after each
    period, ``commands`` the command of each period.
    """
    period = functions["wb_period"]
    mapped = period.mapaccum("wb_horizon", periods, [0], [0])
    state0 = ca.MX.sym("state0", period.size1_in(0))
    refs = ca.MX.sym("refs", 3, periods)
    per = period.size2_in(2)
    roads = ca.MX.sym("roads", 6, per * periods)
    applied = ca.MX.sym("applied", 1, periods)
    inputs, names = [state0, refs, roads, applied], ["state0", "refs", "roads", "applied"]
    if "wb_parameters" in functions:  # the runtime form: P once, the same in every period
        p = ca.MX.sym("p", functions["wb_parameters"].size1_in(0))
        full = ca.repmat(functions["wb_parameters"](p), 1, periods)
        states, samples, commands = mapped(*inputs, full)
        inputs, names = [*inputs, p], [*names, "p"]
    else:
        states, samples, commands = mapped(*inputs)
    return ca.Function("wb_simulate", inputs, [states, samples, commands], names,
                       ["states", "samples", "commands"])

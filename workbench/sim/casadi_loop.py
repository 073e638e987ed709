"""A closed loop as casadi Functions, lowered from its sympy expressions.

Every Function is built from the plant's and the law's expressions through
:func:`workbench.sim.lowering.to_casadi` with the parameters as casadi constants; nothing
is retyped, nothing depends on which plant or controller the loop holds. The same
Functions feed the casadi backend (casadi's virtual machine) and the C code of
:mod:`workbench.codegen`. Sizes: ``nx`` states, ``nm`` memory values, ``ns`` logged
signals, ``ny`` plant outputs (:class:`workbench.closed_loop.ClosedLoop`).

Functions (names as in the generated C):

* ``wb_plant(x, u_applied, q, qdot) -> xdot``;
* ``wb_outputs(x, u_applied, q, qdot) -> y`` — the plant's outputs, in order;
* ``wb_control(x, ref, I, u_applied, m) -> (u, m_next, signals)`` — the law: command,
  memory update (at the command) and logged signals;
* ``wb_rk4(x, u_applied, road) -> x_next`` — one classical RK4 step, ``road`` =
  (q, q̇) at the start, midpoint and end (left limit) of the step;
* ``wb_step(x, u_applied, road) -> (x_next, y)`` — the RK4 step with the outputs at its
  start (the first stage's ẋ reused where an output is a state derivative would be an
  optimisation the plant does not declare; the outputs are evaluated once);
* ``wb_period(state, ref, roads, u_applied) -> (state_next, samples, u)`` — one control
  period of the whole loop (``state`` = x, m, the in-flight sum of the delay line), the
  command reaching the plant given (the caller keeps the delay line).

Examples
--------
>>> from workbench.closed_loop import ClosedLoop
>>> f = casadi_functions(ClosedLoop.build("passive"))
>>> float(f["wb_plant"]([0, 0, 0, 0], 324.0, 0, 0)[1])
1.0
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from workbench.sim.lowering import law_arguments, law_expressions, plant_arguments, to_casadi

__all__ = ["casadi_functions", "casadi_simulator", "sizes"]


def sizes(loop) -> dict[str, int]:
    """``nx``, ``nm``, ``ns``, ``ny`` and ``rows`` (per-sample rows) of a loop."""
    nx, nm = len(loop.plant.states), len(loop.law.memory)
    ns, ny = len(loop.law.signals), len(loop.plant.outputs)
    return {"nx": nx, "nm": nm, "ns": ns, "ny": ny, "rows": nx + 2 + ns + ny}


def casadi_functions(loop) -> dict[str, ca.Function]:
    """The casadi Functions of one closed loop (see the module docstring)."""
    return _functions(loop.core)


@lru_cache(maxsize=32)
def _functions(loop) -> dict[str, ca.Function]:
    n = sizes(loop)
    settings = loop.settings
    # Parameters enter as casadi constants, not as numbers substituted in sympy: sympy would
    # distribute a numeric factor over a sum (θ·(f + u) → θ·f_1 + θ·f_2 + …), longer code.
    constants = {symbol: ca.SX(float(value)) for symbol, value in loop.values.items()}

    x = ca.SX.sym("x", n["nx"])
    u_applied, q, qdot = ca.SX.sym("u_applied"), ca.SX.sym("q"), ca.SX.sym("qdot")
    ref, integral = ca.SX.sym("ref", 3), ca.SX.sym("I")
    m = ca.SX.sym("m", n["nm"])
    plant_in = dict(zip(plant_arguments(loop), [*ca.vertsplit(x), u_applied, q, qdot],
                        strict=True))

    def lower(expr, inputs):
        return to_casadi(expr, {**inputs, **constants})

    xdot = ca.vertcat(*[lower(e, plant_in) for e in loop.plant.rhs])
    plant = ca.Function("wb_plant", [x, u_applied, q, qdot], [xdot],
                        ["x", "u_applied", "q", "qdot"], ["xdot"])
    y = ca.vertcat(*[lower(e, plant_in) for e in loop.plant.outputs.values()])
    outputs = ca.Function("wb_outputs", [x, u_applied, q, qdot], [y],
                          ["x", "u_applied", "q", "qdot"], ["y"])
    law_in = dict(zip(law_arguments(loop),
                      [*ca.vertsplit(x), *ca.vertsplit(ref), integral, u_applied,
                       *(ca.vertsplit(m) if n["nm"] else [])], strict=True))
    exprs = [lower(e, law_in) for e in law_expressions(loop)]
    u_k = exprs[0]
    m_next = ca.vertcat(*exprs[1:1 + n["nm"]])
    signals = ca.vertcat(*exprs[1 + n["nm"]:])
    control = ca.Function("wb_control", [x, ref, integral, u_applied, m],
                          [u_k, m_next, signals],
                          ["x", "ref", "I", "u_applied", "m"], ["u", "m_next", "signals"])

    # Classical RK4 (the contract): the force held, the road at the stage times.
    road = ca.SX.sym("road", 6)  # q, q̇ at start, midpoint, end (left limit)
    dt = settings.dt
    k1 = plant(x, u_applied, road[0], road[1])
    k2 = plant(x + dt / 2 * k1, u_applied, road[2], road[3])
    k3 = plant(x + dt / 2 * k2, u_applied, road[2], road[3])
    k4 = plant(x + dt * k3, u_applied, road[4], road[5])
    x_next = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    rk4 = ca.Function("wb_rk4", [x, u_applied, road], [x_next],
                      ["x", "u_applied", "road"], ["x_next"])
    # The step and the outputs at its start in one Function, common subexpressions merged
    # (ca.cse): an output that is a state derivative (z̈_s) is then the first stage's,
    # not a fifth evaluation of the plant.
    merged = ca.cse([x_next, outputs(x, u_applied, road[0], road[1])])
    step = ca.Function("wb_step", [x, u_applied, road], merged,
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
                                       ms)
    if d:
        ua_k = fed
        flight_next = flight + (u_k - ua_k)  # the same order as the other backends
    else:
        ua_k, flight_next = u_k, flight
    columns = []
    xk = xs
    for j in range(per):
        yk = outputs(xk, ua_k, roads[0, j], roads[1, j])
        columns.append(ca.vertcat(xk, u_k, ua_k, signals_k, yk))
        xk = rk4(xk, ua_k, roads[:, j])
    period = ca.Function("wb_period", [state, ref, roads, fed],
                         [ca.vertcat(xk, m_next_k, flight_next), ca.horzcat(*columns), u_k],
                         ["state", "ref", "roads", "u_applied"],
                         ["state_next", "samples", "u"])
    return {f.name(): f for f in (plant, outputs, control, rk4, step, period)}


def casadi_simulator(functions: dict[str, ca.Function], periods: int) -> ca.Function:
    """``wb_simulate(state0, refs, roads, applied) -> (states, samples, commands)`` over
    ``periods`` control periods.

    ``refs`` is 3 × periods, ``roads`` 6 × (per·periods), ``applied`` 1 × periods (the
    command reaching the plant in each period); ``samples`` has one row per name of
    :attr:`ClosedLoop.rows` and per·periods columns, ``states`` the state after each
    period, ``commands`` the command of each period.
    """
    mapped = functions["wb_period"].mapaccum("wb_horizon", periods, [0], [0])
    state0 = ca.MX.sym("state0", functions["wb_period"].size1_in(0))
    refs = ca.MX.sym("refs", 3, periods)
    per = functions["wb_period"].size2_in(2)
    roads = ca.MX.sym("roads", 6, per * periods)
    applied = ca.MX.sym("applied", 1, periods)
    states, samples, commands = mapped(state0, refs, roads, applied)
    return ca.Function("wb_simulate", [state0, refs, roads, applied],
                       [states, samples, commands],
                       ["state0", "refs", "roads", "applied"],
                       ["states", "samples", "commands"])

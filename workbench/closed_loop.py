"""The closed loop as casadi Functions, lowered from the symbolic model.

Every Function is built from the sympy expressions of :mod:`workbench.model` through
:func:`workbench.lowering.to_casadi` with the parameters substituted as numbers; nothing is
retyped. The same Functions feed the casadi backend (casadi's virtual machine) and the C
code of :mod:`workbench.codegen`.

Functions (names as in the generated C):

* ``wb_plant(x, u_applied, q, qdot) -> xdot`` — Eq. 2;
* ``wb_outputs(x, u_applied, q, qdot) -> [z̈_s, dynamic tyre load]``;
* ``wb_control(x, I, theta_hat, ref) -> (u, theta_hat_rate, e1, e2)`` — Eqs. 5-12;
* ``wb_adapt(theta_hat, theta_hat_rate) -> theta_hat_next`` — Eq. 11, Euler + clip;
* ``wb_rk4(x, u_applied, road) -> x_next`` — one classical RK4 step, ``road`` =
  (q, q̇) at the start, midpoint and end (left limit) of the step;
* ``wb_step(x, u_applied, road) -> (x_next, [z̈_s, tyre load])`` — the RK4 step with the
  sample's outputs (z̈_s is the first stage's ẋ2), for the c backend's loop;
* ``wb_period(state, ref, roads, u_applied) -> (state_next, samples, u)`` — one control
  period of the whole loop, the command reaching the plant given (the caller keeps the
  delay line), and ``wb_simulate`` — many periods as one ``mapaccum`` (the casadi
  backend).

Examples
--------
>>> from workbench.controllers import CONTROLLERS
>>> from workbench.params import ControllerGains, SimulationSettings, Vehicle
>>> f = casadi_functions(CONTROLLERS["passive"], Vehicle(), ControllerGains(),
...                      SimulationSettings())
>>> float(f["wb_plant"]([0, 0, 0, 0], 324.0, 0, 0)[1])
1.0
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from workbench import model
from workbench.controllers import Controller
from workbench.lowering import parameter_values, to_casadi
from workbench.params import ControllerGains, SimulationSettings, Vehicle, delay_steps

__all__ = ["OUTPUT_NAMES", "casadi_functions", "casadi_simulator"]

#: Rows of the per-sample outputs, in order (the arrays of a SimulationResult).
OUTPUT_NAMES = ("z_s", "zdot_s", "z_u", "zdot_u", "u", "u_applied", "theta_hat", "e1", "e2",
                "sprung_acc", "tire_load")


@lru_cache(maxsize=32)
def casadi_functions(controller: Controller, vehicle: Vehicle, gains: ControllerGains,
                     settings: SimulationSettings, e2_theta: str = "estimate",
                     ) -> dict[str, ca.Function]:
    """The casadi Functions of one closed loop (see the module docstring).

    ``settings`` fixes ``dt``, the control period and the delay ``d`` (the ring size);
    its duration is not used.
    """
    values = parameter_values(vehicle, gains)
    values[model.T_c] = settings.control_period

    x = ca.SX.sym("x", 4)
    u_applied, q, qdot = ca.SX.sym("u_applied"), ca.SX.sym("q"), ca.SX.sym("qdot")
    integral, theta_hat = ca.SX.sym("I"), ca.SX.sym("theta_hat")
    ref = ca.SX.sym("ref", 3)
    rate = ca.SX.sym("theta_hat_rate")
    signals = {**{s: x[i] for i, s in enumerate(model.STATES)},
               model.u_delayed: u_applied, model.q: q, model.qdot: qdot, model.I: integral,
               model.theta_hat: theta_hat, model.x1r: ref[0], model.x1r_dot: ref[1],
               model.x1r_ddot: ref[2], model.theta_hat_rate: rate}

    # Parameters enter as casadi constants, not as numbers substituted in sympy: sympy would
    # distribute a numeric factor over a sum (θ·(f + u) → θ·f_1 + θ·f_2 + …), longer code.
    constants = {symbol: ca.SX(float(value)) for symbol, value in values.items()}

    def lower(expr):
        return to_casadi(expr, {**signals, **constants})

    xdot = ca.vertcat(*[lower(e) for e in model.plant_rhs()])
    plant = ca.Function("wb_plant", [x, u_applied, q, qdot], [xdot],
                        ["x", "u_applied", "q", "qdot"], ["xdot"])
    outputs = ca.Function("wb_outputs", [x, u_applied, q, qdot],
                          [ca.vertcat(lower(model.plant_rhs()[1]),
                                      lower(model.dynamic_tire_force()))],
                          ["x", "u_applied", "q", "qdot"], ["y"])
    exprs = model.control_expressions(controller.active, controller.compensation, e2_theta)
    control = ca.Function("wb_control", [x, integral, theta_hat, ref],
                          [lower(exprs.u), lower(exprs.theta_hat_rate), lower(exprs.e1),
                           lower(exprs.e2)],
                          ["x", "I", "theta_hat", "ref"], ["u", "theta_hat_rate", "e1", "e2"])
    adapt = ca.Function("wb_adapt", [theta_hat, rate], [lower(model.discrete_adaptive_update())],
                        ["theta_hat", "theta_hat_rate"], ["theta_hat_next"])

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
    # The step and the sample's outputs in one Function: z̈_s is the first stage's ẋ2, so
    # the loop does not evaluate the plant a fifth time.
    tire = to_casadi(model.dynamic_tire_force(),
                     {**signals, **constants, model.q: road[0], model.qdot: road[1]})
    step = ca.Function("wb_step", [x, u_applied, road], [x_next, ca.vertcat(k1[1], tire)],
                       ["x", "u_applied", "road"], ["x_next", "y"])

    # The whole loop over one control period (per RK4 steps), outputs of every sample.
    # The command reaching the plant, u_{k−d}, is an input: the caller keeps the delay line
    # (for d >= 1 that command is known before the period starts; for d = 0 it is the
    # period's own command and the input is ignored). A delay line inside the Function
    # would make its size, build time and memory grow with d (a 0.5 s delay: 2.3 GB).
    d = delay_steps(settings)
    per = settings.steps_per_control
    state = ca.SX.sym("state", 6)  # x(4), theta_hat, in_flight
    roads = ca.SX.sym("roads", 6, per)
    fed = ca.SX.sym("u_applied")
    xs, th, flight = state[:4], state[4], state[5]
    u_k, rate_k, e1_k, e2_k = control(xs, settings.control_period * flight, th, ref)
    if d:
        ua_k = fed
        flight_next = flight + (u_k - ua_k)  # the same order as the other backends
    else:
        ua_k, flight_next = u_k, flight
    th_next = adapt(th, rate_k)
    columns = []
    xk = xs
    for j in range(per):
        y = outputs(xk, ua_k, roads[0, j], roads[1, j])
        columns.append(ca.vertcat(xk, u_k, ua_k, th, e1_k, e2_k, y))
        xk = rk4(xk, ua_k, roads[:, j])
    period = ca.Function("wb_period", [state, ref, roads, fed],
                         [ca.vertcat(xk, th_next, flight_next), ca.horzcat(*columns), u_k],
                         ["state", "ref", "roads", "u_applied"],
                         ["state_next", "samples", "u"])
    return {f.name(): f for f in (plant, outputs, control, adapt, rk4, step, period)}


def casadi_simulator(functions: dict[str, ca.Function], periods: int) -> ca.Function:
    """``wb_simulate(state0, refs, roads, applied) -> (states, samples, commands)`` over
    ``periods`` control periods.

    ``refs`` is 3 × periods, ``roads`` 6 × (per·periods), ``applied`` 1 × periods (the
    command reaching the plant in each period); ``samples`` is 11 × (per·periods), rows
    :data:`OUTPUT_NAMES`, ``states`` the state after each period, ``commands`` the command
    of each period.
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

"""The model's symbols as functions of time, and time derivatives along the plant.

:mod:`workbench.models.quarter_car` writes every signal as a plain symbol (what a controller
samples).
To differentiate along a trajectory the derivations turn them into functions of ``t``:
states ``z_s(t)…``, the reference ``x1r(t)`` with ``ẋ1r``, ``ẍ1r`` its derivatives, the
command ``u(t)`` and the compensation integral ``∫_{t−τ}^{t} u(s) ds`` as a sympy
``Integral``, whose derivative sympy takes by its own Leibniz rule. The plant's
derivatives come from :func:`workbench.models.quarter_car.plant_rhs` (Eq. 2) with the delayed force
``u(t − τ)``.
"""

from __future__ import annotations

from functools import lru_cache

import sympy as sp

from workbench.controllers import backstepping as bs
from workbench.controllers import controller as law_inputs
from workbench.core.expression import as_expression
from workbench.models import quarter_car as model

__all__ = [
    "DELTA_U",
    "E1",
    "E2",
    "FU",
    "TAU",
    "THETA_HAT_DOT",
    "THETA_TILDE",
    "J",
    "S",
    "along_trajectory",
    "compensation_integral",
    "error_coordinates",
    "state_functions",
    "theta_hat_t",
    "time_derivative",
    "u_t",
]

t = model.t
TAU = sp.Symbol("tau", positive=True)
S = sp.Symbol("s", real=True)
u_t = sp.Function("u", real=True)
theta_hat_t = sp.Function("thetahat", positive=True)
_x1r_t = sp.Function("x1r", real=True)
_q_t = sp.Function("q", real=True)


def state_functions() -> dict[sp.Symbol, sp.Expr]:
    """``{z_s: z_s(t), …}`` for the four states."""
    return {x: sp.Function(x.name, real=True)(t) for x in model.STATES}


def compensation_integral() -> sp.Integral:
    """``∫_{t−τ}^{t} u(s) ds`` (Eq. 6), unevaluated."""
    return sp.Integral(u_t(S), (S, t - TAU, t))


def along_trajectory(expr: sp.Expr, estimate_varies: bool = False) -> sp.Expr:
    """``expr`` with its signals replaced by functions of time.

    Parameters
    ----------
    expr : sympy.Expr
        An expression in :mod:`workbench.models.quarter_car` symbols.
    estimate_varies : bool
        Replace θ̂ by a function ``θ̂(t)`` (the adaptive estimate); otherwise θ̂ stays a
        constant symbol.
    """
    x1r = _x1r_t(t)
    mapping = {**state_functions(),
               law_inputs.x1r: x1r, law_inputs.x1r_dot: sp.diff(x1r, t),
               law_inputs.x1r_ddot: sp.diff(x1r, t, 2),
               law_inputs.I: compensation_integral(), law_inputs.u: u_t(t),
               model.u_delayed: u_t(t - TAU),
               model.q: _q_t(t), model.qdot: sp.diff(_q_t(t), t)}
    if estimate_varies:
        mapping[bs.theta_hat] = theta_hat_t(t)
    if not isinstance(expr, sp.MatrixBase):  # an expression or a number; text refused
        expr = as_expression(expr, "expression")
    return expr.xreplace(mapping)


def time_derivative(expr_t: sp.Expr) -> sp.Expr:
    """d/dt of a time-function expression, state derivatives replaced by Eq. 2.

    The integral is differentiated by sympy (Leibniz rule), not by hand.
    """
    states = state_functions()
    rhs = along_trajectory(model.plant_rhs())
    plant = {sp.Derivative(states[x], t): rhs[i] for i, x in enumerate(model.STATES)}
    return sp.diff(expr_t, t).doit().xreplace(plant)


# --- Error coordinates ----------------------------------------------------------------------

#: Symbols of the error coordinates: e1, e2, J = ∫_{t−τ}^{t} u ds, θ̃ = θ̂ − θ, and the
#: signals the Lyapunov argument keeps as such: Δu = u(t) − u(t−τ), FU = f(z, t) + u(t),
#: θ̂̇ (the adaptation rate).
E1, E2 = bs.e1, bs.e2
J, THETA_TILDE, DELTA_U, FU, THETA_HAT_DOT = sp.symbols(
    "J thetatilde Deltau FU thetahat_dot", real=True)


@lru_cache(maxsize=64)
def error_coordinates(expr_t: sp.Expr, estimate: bool = False) -> sp.Expr:
    """Rewrite a closed-loop time expression in the error coordinates.

    The command ``u(t)`` is replaced by the control law (Eq. 12,
    :mod:`workbench.controllers.backstepping`) with the e2 of Eq. 6 (true θ, or θ̂ if
    ``estimate``); ``u(t − τ)`` by ``u(t) − Δu``;
    the integral by ``J``; θ̂ by ``θ + θ̃`` and its rate by ``θ̂̇``; then ``z_s`` and ``ż_s``
    are eliminated through ``e1 = z_s − x1r`` (Eq. 5) and the chosen ``e2`` (Eq. 6).
    """
    states = state_functions()
    theta_e2 = bs.theta_hat if estimate else model.theta
    e2_expr = along_trajectory(bs.error_e2(True, theta_e2), estimate_varies=estimate)
    law = along_trajectory(bs.control_law(bs.error_e2(True, theta_e2)),
                           estimate_varies=estimate)
    out = expr_t.xreplace({u_t(t - TAU): u_t(t) - DELTA_U})
    out = out.xreplace({u_t(t): law})
    out = out.xreplace({sp.Derivative(theta_hat_t(t), t): THETA_HAT_DOT})
    x1r = _x1r_t(t)
    zs_value = E1 + x1r
    zdot_value = sp.solve(sp.Eq(E2, e2_expr.xreplace({states[model.z_s]: zs_value})),
                          states[model.zdot_s])[0]
    out = out.xreplace({states[model.z_s]: zs_value}).xreplace(
        {states[model.zdot_s]: zdot_value})
    out = out.xreplace({compensation_integral(): J, theta_hat_t(t): model.theta + THETA_TILDE,
                        bs.theta_hat: model.theta + THETA_TILDE})
    return sp.simplify(sp.expand(out))

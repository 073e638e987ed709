"""The paper's adaptive backstepping controller (Eqs. 5-12) and its three cases.

* ``passive`` — no actuator (u = 0), case (c);
* ``adaptive`` — adaptive backstepping with the delay compensation of Eq. 6, case (a);
* ``adaptive-nocomp`` — the same without the compensation integral in ``e2``, case (b).

The expressions (error coordinates, virtual control, control law, projection adaptive
law, the discrete update and the Lyapunov candidate of Eq. 13) are written here once, in
the quarter car's symbols; the checks in ``derivations/`` import the same objects. The
law reads the four sampled states, the reference and the window integral ``I`` and keeps
one memory value, the estimate ``θ̂`` of ``θ = 1/m_s`` (Eq. 11), with its parameters in
:class:`workbench.controllers.adaptive.AdaptiveParameters`. The controllers themselves are declared,
without sympy, in :mod:`workbench.controllers.adaptive`.

Examples
--------
>>> virtual_control_rate()
k1*x1r_dot - k1*zdot_s + x1r_ddot
>>> from workbench.models.registry import get_plant
>>> law_structure(get_plant("quarter-car"), True, True, "estimate").memory
(theta_hat,)
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from workbench.controllers.law import I, Law, T_c, u, x1r, x1r_ddot, x1r_dot
from workbench.models.quarter_car import (
    STATES,
    f_cs,
    f_ks,
    suspension_force_f,
    theta,
    z_s,
    z_u,
    zdot_s,
    zdot_u,
)

__all__ = [
    "GAINS", "ControlExpressions", "adaptive_law", "adaptive_rate_raw",
    "control_expressions", "control_law", "discrete_adaptive_update", "e1", "e2", "error_e1",
    "error_e2", "k1", "k2", "law_structure", "lyapunov_candidate", "r", "theta_hat",
    "theta_hat_rate", "theta_max", "theta_min", "virtual_control", "virtual_control_rate",
]

# Controller (Eqs. 9-12) and adaptation (Eq. 11).
k1, k2 = sp.symbols("k1 k2", positive=True)
r = sp.Symbol("r", nonnegative=True)
theta_hat = sp.Symbol("theta_hat", positive=True)
theta_min, theta_max = sp.symbols("theta_min theta_max", positive=True)
#: The gain symbols, by the name of their field in AdaptiveParameters.
GAINS = {"k1": k1, "k2": k2, "r": r, "theta_min": theta_min, "theta_max": theta_max}
#: The adaptive rate θ̂̇ as a symbol of the discrete update.
theta_hat_rate = sp.Symbol("theta_hat_rate", real=True)


# --- Error coordinates and control law (Eqs. 5-12) ----------------------------------------

def error_e1() -> sp.Expr:
    """Tracking error ``e1 = x1 − x1r`` (Eq. 5)."""
    return z_s - x1r


def virtual_control() -> sp.Expr:
    """Virtual control ``x2d = ẋ1r − k1·e1`` (Eq. 9)."""
    return x1r_dot - k1 * error_e1()


def _time_derivative(expr: sp.Expr) -> sp.Expr:
    """d/dt of an expression in ``x1`` and the reference along the trajectory.

    Uses ``ẋ1 = x2`` and the reference's own derivatives; refuses expressions that
    would need the unmeasured ``ẋ2`` (the controller could not compute them).
    """
    chain = {z_s: zdot_s, x1r: x1r_dot, x1r_dot: x1r_ddot}
    forbidden = expr.free_symbols & {zdot_s, z_u, zdot_u, x1r_ddot, I, theta_hat}
    if forbidden:
        raise ValueError(f"cannot differentiate along the trajectory: depends on {forbidden}")
    return sum((sp.diff(expr, s) * ds for s, ds in chain.items()), sp.Integer(0))


def virtual_control_rate() -> sp.Expr:
    """``ẋ2d`` from Eq. 9 by the chain rule: ``ẍ1r − k1·(x2 − ẋ1r)``.

    Only measured quantities appear (``ė1 = x2 − ẋ1r``), so the controller can compute it.
    """
    return _time_derivative(virtual_control())


def error_e2(compensation: bool = True, theta_in_e2: sp.Expr = theta_hat) -> sp.Expr:
    """Second error coordinate (Eq. 6).

    Parameters
    ----------
    compensation : bool
        With the delay compensation ``θ·∫_{t−τ}^{t} u ds`` (Eq. 6) or without it
        (``e2 = x2 − x2d``, the paper's "without time-delay compensation" case).
    theta_in_e2 : sympy.Expr
        The θ multiplying the integral. Eq. 6 has the true ``theta``, which a controller
        cannot know; the implementable controller uses the estimate ``theta_hat``
        (default).
    """
    e2_expr = zdot_s - virtual_control()
    if compensation:
        e2_expr += theta_in_e2 * I
    return e2_expr


def control_law(e2_expr: sp.Expr | None = None) -> sp.Expr:
    """Active control force, Eq. 12.

    ``u = f_cs(ż_s − ż_u) + f_ks(z_s − z_u) + (ẋ2d − k2·e2 − e1)/θ̂``.
    """
    if e2_expr is None:
        e2_expr = error_e2()
    return (f_cs(zdot_s - zdot_u) + f_ks(z_s - z_u)
            + (virtual_control_rate() - k2 * e2_expr - error_e1()) / theta_hat)


def adaptive_rate_raw(e2_expr: sp.Expr | None = None, u_expr: sp.Expr = u) -> sp.Expr:
    """Unprojected adaptive rate ``r·e2·[f(z, t) + u(t)]`` (Eq. 11, "else" branch)."""
    if e2_expr is None:
        e2_expr = error_e2()
    return r * e2_expr * (suspension_force_f() + u_expr)


def adaptive_law(e2_expr: sp.Expr | None = None, u_expr: sp.Expr = u) -> sp.Piecewise:
    """Projection adaptive law, Eq. 11.

    The rate is zero when θ̂ sits on a bound and the raw rate points outwards. The paper
    writes ``θ̂ = θ_max``; ``>=`` is used so that a step that lands past the bound (before
    the clip of the discrete implementation) is treated the same.
    """
    rate = adaptive_rate_raw(e2_expr, u_expr)
    outward = sp.Or(sp.And(theta_hat >= theta_max, rate > 0),
                    sp.And(theta_hat <= theta_min, rate < 0))
    return sp.Piecewise((0, outward), (rate, True), evaluate=False)


def discrete_adaptive_update() -> sp.Expr:
    """One control period of Eq. 11: forward Euler, then the clip to [θ_min, θ_max].

    ``θ̂_{k+1} = min(max(θ̂_k + T_c·θ̂̇_k, θ_min), θ_max)`` (the discrete-time contract):
    the clip keeps the estimate inside Eq. 3's set when a step overshoots a bound.
    """
    return sp.Min(sp.Max(theta_hat + T_c * theta_hat_rate, theta_min), theta_max)


def lyapunov_candidate(e1_expr: sp.Expr, e2_expr: sp.Expr, integral: sp.Expr,
                       theta_tilde: sp.Expr) -> sp.Expr:
    """Lyapunov candidate, Eq. 13: ``½e1² + ½e2² + ½θ(∫u)² + θ̃²/(2r)``."""
    return (e1_expr**2 / 2 + e2_expr**2 / 2 + theta * integral**2 / 2
            + theta_tilde**2 / (2 * r))


# Symbols standing for the error coordinates (used by derivations).
e1, e2 = sp.symbols("e1 e2", real=True)


@dataclass(frozen=True)
class ControlExpressions:
    """What one controller computes each control period, as sympy expressions.

    Attributes
    ----------
    e1, e2 : sympy.Expr
        Error coordinates (Eqs. 5-6).
    u : sympy.Expr
        Command (Eq. 12); zero for the passive suspension.
    theta_hat_rate : sympy.Expr
        Projected adaptive rate (Eq. 11), evaluated at the command ``u``.
    """

    e1: sp.Expr
    e2: sp.Expr
    u: sp.Expr
    theta_hat_rate: sp.Expr


@lru_cache(maxsize=16)
def control_expressions(active: bool, compensation: bool,
                        e2_theta: str = "estimate") -> ControlExpressions:
    """The expressions of one of the paper's three cases.

    Pure sympy in the gains' symbols (the numbers are the law's ``values``), so they are
    built once per case and shared (cached: ~30 ms each, at every law built for a new
    parameter set otherwise); sympy expressions are immutable.

    Parameters
    ----------
    active : bool
        ``False`` for the passive suspension (u = 0, no adaptation).
    compensation : bool
        With the delay compensation of Eq. 6 (case a) or without (case b).
    e2_theta : {"estimate", "true"}
        θ in Eq. 6: the estimate θ̂ (implementable, default) or the true θ (oracle).
    """
    if e2_theta not in ("estimate", "true"):
        raise ValueError(f"e2_theta must be 'estimate' or 'true' (got {e2_theta!r})")
    e2_expr = error_e2(compensation, theta_hat if e2_theta == "estimate" else theta)
    if not active:
        return ControlExpressions(error_e1(), e2_expr, sp.Integer(0), sp.Integer(0))
    u_expr = control_law(e2_expr)
    return ControlExpressions(error_e1(), e2_expr, u_expr, adaptive_law(e2_expr, u_expr))


# --- The three cases' law structure ------------------------------------------------------

def law_structure(plant, active: bool, compensation: bool, e2_theta: str) -> Law:
    """The law of one of the paper's three cases on ``plant``, its gains as the symbols of
    :data:`GAINS` (their numbers and θ̂(0) come from
    :mod:`workbench.controllers.adaptive`'s ``numbers``): ``structure`` of the
    controllers ``passive``, ``adaptive`` and ``adaptive-nocomp``."""
    missing = set(STATES) - set(plant.states)
    if missing:
        raise ValueError(f"the paper's controllers read z_s, zdot_s, z_u, zdot_u; plant "
                         f"{plant.name} has no {', '.join(sorted(map(str, missing)))}")
    exprs = control_expressions(active, compensation, e2_theta)
    signals = {"theta_hat": theta_hat, "e1": exprs.e1, "e2": exprs.e2}
    # Nothing adapts in the passive case: θ̂ stays at θ̂(0).
    update = _update(compensation, e2_theta) if active else theta_hat
    return Law(command=exprs.u, memory=(theta_hat,), initial=(0.0,), update=(update,),
               signals=signals, parameters=tuple(GAINS.values()))


@lru_cache(maxsize=16)
def _update(compensation: bool, e2_theta: str) -> sp.Expr:
    """The discrete update of θ̂ with the rate of Eq. 11 at the period's command (the symbol
    u: computed once), per case (cached, as :func:`control_expressions`)."""
    exprs = control_expressions(True, compensation, e2_theta)
    return discrete_adaptive_update().xreplace({theta_hat_rate: adaptive_law(exprs.e2, u)})

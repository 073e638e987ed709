"""The symbolic model: the single source of truth of the workbench.

Everything the simulator, the C generator and the frequency analysis run is generated
from the sympy expressions defined here; the checks in ``derivations/`` import the same
objects. Equation numbers are those of Yao et al. (2019).

Signals (all ``sympy.Symbol``, real):

* states ``x = (z_s, zdot_s, z_u, zdot_u)`` = ``(x1, x2, x3, x4)`` (Eq. 2);
* road ``q, qdot``; delayed actuator force ``u_delayed`` = u(t − τ); command ``u``;
* compensation integral ``I`` = ∫_{t−τ}^{t} u(s) ds (Eq. 6);
* estimate ``theta_hat`` of θ = 1/m_s; reference and its derivatives ``x1r, x1r_dot,
  x1r_ddot``.

Parameters are symbols too (``PARAMETERS``); :mod:`workbench.lowering` substitutes the
numbers of :mod:`workbench.params`.

Examples
--------
>>> plant_rhs()[0]
zdot_s
>>> virtual_control_rate()
k1*x1r_dot - k1*zdot_s + x1r_ddot
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

__all__ = [
    "PARAMETERS",
    "STATES",
    "ControlExpressions",
    "I",
    "T_c",
    "adaptive_law",
    "adaptive_rate_raw",
    "c_s",
    "c_u",
    "control_expressions",
    "control_law",
    "delta_s",
    "discrete_adaptive_update",
    "dynamic_tire_force",
    "e1",
    "e2",
    "error_e1",
    "error_e2",
    "f_cs",
    "f_cu",
    "f_ks",
    "f_ku",
    "k1",
    "k2",
    "k_s",
    "k_u",
    "lyapunov_candidate",
    "m_s",
    "m_u",
    "newton_residuals",
    "plant_rhs",
    "q",
    "qdot",
    "r",
    "suspension_force_f",
    "t",
    "theta",
    "theta_hat",
    "theta_hat_rate",
    "theta_max",
    "theta_min",
    "u",
    "u_delayed",
    "virtual_control",
    "virtual_control_rate",
    "x1r",
    "x1r_ddot",
    "x1r_dot",
    "z_s",
    "z_u",
    "zdot_s",
    "zdot_u",
]

t = sp.Symbol("t", real=True)

# States (Eq. 2): x1 = z_s, x2 = ż_s, x3 = z_u, x4 = ż_u.
z_s, zdot_s, z_u, zdot_u = sp.symbols("z_s zdot_s z_u zdot_u", real=True)
STATES = (z_s, zdot_s, z_u, zdot_u)

# Inputs.
q, qdot = sp.symbols("q qdot", real=True)
u = sp.Symbol("u", real=True)  # command u(t)
u_delayed = sp.Symbol("u_delayed", real=True)  # force reaching the plant, u(t − τ)
I = sp.Symbol("I", real=True)  # noqa: E741  ∫_{t−τ}^{t} u(s) ds (Eq. 6)

# Reference x1r(t) and its first two derivatives (Eq. 5, Eq. 9).
x1r, x1r_dot, x1r_ddot = sp.symbols("x1r x1r_dot x1r_ddot", real=True)

# Vehicle parameters (Table 1); theta = 1/m_s (Eq. 2).
m_s, m_u, k_s, k_u = sp.symbols("m_s m_u k_s k_u", positive=True)
delta_s, c_s, c_u = sp.symbols("delta_s c_s c_u", nonnegative=True)
theta = sp.Symbol("theta", positive=True)

# Controller (Eqs. 9-12) and adaptation (Eq. 11).
k1, k2 = sp.symbols("k1 k2", positive=True)
r = sp.Symbol("r", nonnegative=True)
theta_hat = sp.Symbol("theta_hat", positive=True)
theta_min, theta_max = sp.symbols("theta_min theta_max", positive=True)

#: Every parameter symbol, by the name of its field in :mod:`workbench.params`.
PARAMETERS = {
    "m_s": m_s, "m_u": m_u, "k_s": k_s, "delta_s": delta_s, "k_u": k_u,
    "c_s": c_s, "c_u": c_u, "k1": k1, "k2": k2, "r": r,
    "theta_min": theta_min, "theta_max": theta_max,
}


# --- Suspension forces (below Eq. 1) ------------------------------------------------------

def f_cs(relative_velocity: sp.Expr) -> sp.Expr:
    """Suspension damper force ``c_s·(ż_s − ż_u)`` [N]."""
    return c_s * relative_velocity


def f_ks(deflection: sp.Expr) -> sp.Expr:
    """Suspension spring force ``k_s·Δ + δ_s·Δ³`` (cubic spring) [N]."""
    return k_s * deflection + delta_s * deflection**3


def f_cu(relative_velocity: sp.Expr) -> sp.Expr:
    """Tyre damping force ``c_u·(ż_u − q̇)`` [N]."""
    return c_u * relative_velocity


def f_ku(deflection: sp.Expr) -> sp.Expr:
    """Tyre spring force ``k_u·(z_u − q)`` [N]."""
    return k_u * deflection


def suspension_force_f() -> sp.Expr:
    """``f(z, t) = −f_cs(ż_s − ż_u) − f_ks(z_s − z_u)`` (below Eq. 2)."""
    return -f_cs(zdot_s - zdot_u) - f_ks(z_s - z_u)


def dynamic_tire_force() -> sp.Expr:
    """Dynamic tyre load ``f_cu(ż_u − q̇) + f_ku(z_u − q)`` [N] (Eq. 4a)."""
    return f_cu(zdot_u - qdot) + f_ku(z_u - q)


# --- Plant -------------------------------------------------------------------------------

def newton_residuals(zddot_s: sp.Expr, zddot_u: sp.Expr) -> tuple[sp.Expr, sp.Expr]:
    """Newton's second law for both masses, Eq. 1a and 1b, as ``lhs − rhs``.

    Eq. 1a is written with the spring acting on ``z_s − z_u``: the transcription's
    ``f_ks(ż_s − z_u)`` is a typo (Eq. 2 and the physics agree).
    """
    eq1a = m_s * zddot_s + f_cs(zdot_s - zdot_u) + f_ks(z_s - z_u) - u_delayed
    eq1b = (m_u * zddot_u - f_cs(zdot_s - zdot_u) - f_ks(z_s - z_u)
            + f_cu(zdot_u - qdot) + f_ku(z_u - q) + u_delayed)
    return eq1a, eq1b


def plant_rhs() -> sp.Matrix:
    """State-space form of the plant, Eq. 2: ``ẋ = F(x, u(t−τ), q, q̇)``.

    ``ẋ2 = θ[f(z, t) + u(t − τ)]`` with ``θ = 1/m_s`` (Eq. 2b) and
    ``ẋ4 = (1/m_u)[f_cs + f_ks − f_cu − f_ku − u(t − τ)]`` (Eq. 2d).
    """
    return sp.Matrix([
        zdot_s,
        theta * (suspension_force_f() + u_delayed),
        zdot_u,
        (f_cs(zdot_s - zdot_u) + f_ks(z_s - z_u) - f_cu(zdot_u - qdot) - f_ku(z_u - q)
         - u_delayed) / m_u,
    ])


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


#: Control period T_c and the adaptive rate, symbols of the discrete adaptive update.
T_c = sp.Symbol("T_c", positive=True)
theta_hat_rate = sp.Symbol("theta_hat_rate", real=True)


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


def control_expressions(active: bool, compensation: bool,
                        e2_theta: str = "estimate") -> ControlExpressions:
    """The expressions of one of the paper's three cases.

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

"""The paper's nonlinear quarter car (Eqs. 1-2, 4) as a :class:`~workbench.models.plant.Plant`.

The single source of truth of the quarter car: the simulator, the C generator, the
frequency analysis and the checks in ``derivations/`` use these sympy expressions.
Equation numbers are those of Yao et al. (2019).

Signals (all ``sympy.Symbol``, real): states ``x = (z_s, zdot_s, z_u, zdot_u)`` =
``(x1, x2, x3, x4)`` (Eq. 2); road ``q, qdot``; the force reaching the plant
``u_delayed`` = u(t − τ). Parameters are symbols too (:data:`PARAMETERS`), with the
numbers of :class:`workbench.models.quarter_car_declaration.QuarterCarParameters`.

The source of two plants (their declarations, without sympy, are in
:mod:`workbench.models.registry`): :func:`quarter_car_model` (the paper's; the spring law
is a parameter, the cubic spring of the paper by default) and, by
:mod:`workbench.models.actuator_lag`, the same car behind a first-order actuator.

Examples
--------
>>> plant_rhs()[0]
zdot_s
>>> quarter_car().rhs[1]
theta*(-c_s*(zdot_s - zdot_u) - delta_s*(z_s - z_u)**3 - k_s*(z_s - z_u) + u_delayed)
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import sympy as sp

from workbench.models.plant import Plant, PlantModel
from workbench.models.quarter_car_declaration import (
    QuarterCarParameters,
    quarter_car_declaration,
    quarter_car_numbers,
)

__all__ = [
    "PARAMETERS",
    "STATES",
    "SYMBOLS",
    "c_s",
    "c_u",
    "delta_s",
    "dynamic_tire_force",
    "f_cs",
    "f_cu",
    "f_ks",
    "f_ku",
    "k_s",
    "k_u",
    "m_s",
    "m_u",
    "newton_residuals",
    "plant_rhs",
    "q",
    "qdot",
    "quarter_car",
    "quarter_car_model",
    "quarter_car_values",
    "suspension_force_f",
    "t",
    "theta",
    "u_delayed",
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
u_delayed = sp.Symbol("u_delayed", real=True)  # force reaching the plant, u(t − τ)

# Vehicle parameters (Table 1); theta = 1/m_s (Eq. 2).
m_s, m_u, k_s, k_u = sp.symbols("m_s m_u k_s k_u", positive=True)
delta_s, c_s, c_u = sp.symbols("delta_s c_s c_u", nonnegative=True)
theta = sp.Symbol("theta", positive=True)

#: Every parameter symbol, by the name of its field in
#: :class:`workbench.models.quarter_car_declaration.QuarterCarParameters`.
PARAMETERS = {
    "m_s": m_s, "m_u": m_u, "k_s": k_s, "delta_s": delta_s, "k_u": k_u,
    "c_s": c_s, "c_u": c_u,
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


def plant_rhs(spring: Callable[[sp.Expr], sp.Expr] = f_ks,
              force: sp.Expr = u_delayed) -> sp.Matrix:
    """State-space form of the plant, Eq. 2: ``ẋ = F(x, u(t−τ), q, q̇)``.

    ``ẋ2 = θ[f(z, t) + u(t − τ)]`` with ``θ = 1/m_s`` (Eq. 2b) and
    ``ẋ4 = (1/m_u)[f_cs + f_ks − f_cu − f_ku − u(t − τ)]`` (Eq. 2d).

    Parameters
    ----------
    spring : callable
        The suspension spring force of a deflection (default :func:`f_ks`, the cubic
        spring of the paper).
    force : sympy.Expr
        The actuator force between the masses (default ``u_delayed``; an actuator model
        puts its force state here).
    """
    deflection = z_s - z_u
    f = -f_cs(zdot_s - zdot_u) - spring(deflection)
    return sp.Matrix([
        zdot_s,
        theta * (f + force),
        zdot_u,
        (f_cs(zdot_s - zdot_u) + spring(deflection) - f_cu(zdot_u - qdot) - f_ku(z_u - q)
         - force) / m_u,
    ])


def quarter_car_values(vehicle: QuarterCarParameters) -> dict[sp.Symbol, float]:
    """The numbers of :data:`PARAMETERS` and of ``θ = 1/m_s`` for a
    :class:`QuarterCarParameters`."""
    numbers = quarter_car_numbers(vehicle)
    return {symbol: numbers[name] for name, symbol in SYMBOLS.items()}


#: Every parameter symbol of the source, θ included, by the name of its number.
SYMBOLS = {**PARAMETERS, "theta": theta}


def outputs(force: sp.Expr = u_delayed, spring: Callable[[sp.Expr], sp.Expr] = f_ks,
            ) -> dict[str, sp.Expr]:
    """The named outputs: z̈_s (Eq. 2b), travel (Eq. 4b), dynamic tyre load (Eq. 4a) and
    tyre deflection ``z_u − q``."""
    return {"sprung_acc": plant_rhs(spring, force)[1], "suspension_travel": z_s - z_u,
            "tire_load": dynamic_tire_force(), "tire_deflection": z_u - q}


def quarter_car_model(spring: Callable[[sp.Expr], sp.Expr] = f_ks) -> PlantModel:
    """The symbolic source of the quarter car (Eq. 2) with ``spring`` as the suspension
    spring force (default :func:`f_ks`, the paper's cubic spring)."""
    return PlantModel(states=STATES, actuator=u_delayed, road=(q, qdot),
                      rhs=tuple(plant_rhs(spring)), outputs=outputs(spring=spring),
                      symbols=SYMBOLS, bounded=(z_s, z_u), tracked=z_s)


@lru_cache(maxsize=8)
def quarter_car(spring: Callable[[sp.Expr], sp.Expr] = f_ks, name: str = "quarter-car",
                label: str = "Quarter car (cubic spring)") -> Plant:
    """The paper's quarter car (Eq. 2) as a :class:`Plant`, parameters
    :class:`QuarterCarParameters`.

    A plant of its own, whose derived forms are keyed by its expressions (derived with
    sympy in each process): for the paper's car use the built-in
    ``workbench.models.registry.get_plant("quarter-car")``, whose forms are cached on disk.
    ``spring`` replaces the cubic suspension spring :func:`f_ks` (e.g. a linear one for a
    study). Built once per spring (cached), so the compiled forms cached on it are reused.
    """
    return quarter_car_declaration(name, label, lambda: quarter_car_model(spring),
                                   source_key=None)

"""Eqs. 9-12: the closed-loop error dynamics under the control law, and the adaptive law.

The command of Eq. 12 and the adaptive law of Eq. 11 are those of
:mod:`workbench.models.quarter_car` and :mod:`workbench.controllers.backstepping` (the ones
the simulator runs), substituted into the derivatives of
:mod:`workbench.derivations.error_dynamics` and rewritten in the error coordinates
``(e1, e2, J = ∫_{t−τ}^{t} u ds, θ̃ = θ̂ − θ)``.

Run: ``python -m workbench.derivations.control_adaptation``.
"""

from __future__ import annotations

from functools import lru_cache

import sympy as sp

from workbench.controllers import backstepping as bs
from workbench.controllers import controller as law_inputs
from workbench.derivations.checks import Check, identity_verdict, main
from workbench.derivations.error_dynamics import e1_t, e2_t
from workbench.derivations.trajectory import (
    E1,
    E2,
    FU,
    THETA_TILDE,
    J,
    along_trajectory,
    error_coordinates,
    time_derivative,
)
from workbench.models import quarter_car as wb

__all__ = ["check_eq9", "check_eq11", "check_eq12", "checks", "closed_loop", "f_plus_u",
           "paper_e1_dot", "paper_e2_dot"]


def paper_e1_dot() -> sp.Expr:
    """ė1 under Eq. 9 as the paper uses it in Eq. 16: ``−k1 e1 + e2 − θ∫u``."""
    return -bs.k1 * E1 + E2 - wb.theta * J


def paper_e2_dot() -> sp.Expr:
    """ė2 under Eq. 12 as the paper uses it in Eq. 16: ``−k2 e2 − e1 − θ̃(f + u)``."""
    return -bs.k2 * E2 - E1 - THETA_TILDE * FU


@lru_cache(maxsize=4)
def f_plus_u(estimate: bool = False) -> sp.Expr:
    """``f(z, t) + u(t)`` under Eq. 12, in the error coordinates."""
    return error_coordinates(along_trajectory(wb.suspension_force_f() + law_inputs.u,
                                              estimate_varies=estimate), estimate)


@lru_cache(maxsize=4)
def closed_loop(estimate: bool = False) -> tuple[sp.Expr, sp.Expr]:
    """Derived ``(ė1, ė2)`` in the error coordinates, with ``FU`` for ``f + u``.

    ``estimate`` selects the implementable e2 (θ̂(t) in Eq. 6). Derived once per case
    (cached: sympy expressions are immutable, and several checks start from it).
    """
    e1_dot = error_coordinates(time_derivative(e1_t()), estimate)
    e2_dot = error_coordinates(time_derivative(e2_t(estimate)), estimate)
    # An exact rewrite, not a claim: ė2 + θ̃·(f + u) − θ̃·FU, simplified, is ė2 with the
    # θ̃·(f + u) term carried by the symbol FU.
    e2_dot = sp.expand(sp.simplify(e2_dot + THETA_TILDE * (f_plus_u(estimate) - FU)))
    return e1_dot, e2_dot


def check_eq9(claim: sp.Expr | None = None) -> Check:
    """ė1 under the virtual control x2d = ẋ1r − k1 e1 (Eqs. 7, 9)."""
    claim = paper_e1_dot() if claim is None else claim
    e1_dot, _ = closed_loop()
    text = r"\dot e_1 = -k_1 e_1 + e_2 - \theta\int_{t-\tau}^{t}u(s)\,ds"
    if identity_verdict(e1_dot - claim):
        return Check("eq9", ["7", "9"], text, "holds", None,
                     f"Eq. 7 with Eq. 9 gives ė1 = {sp.sstr(e1_dot)}")
    return Check("eq9", ["7", "9"], text, "fails", None,
                 f"derived ė1 = {sp.sstr(e1_dot)}",
                 correct=sp.latex(sp.Eq(sp.Symbol(r"\dot e_1"), e1_dot)))


def check_eq12(claim: sp.Expr | None = None) -> Check:
    """ė2 under the control law of Eq. 12 (substituted into Eq. 8)."""
    claim = paper_e2_dot() if claim is None else claim
    e2_dot = error_coordinates(time_derivative(e2_t()))
    claimed = claim.subs(FU, f_plus_u())
    text = (r"u = f_{cs} + f_{ks} + \tfrac{1}{\hat\theta}(\dot x_{2d} - k_2 e_2 - e_1)"
            r"\ \Rightarrow\ \dot e_2 = -k_2 e_2 - e_1 - \tilde\theta\,[f(z,t) + u(t)]")
    if identity_verdict(e2_dot - claimed):
        return Check("eq12", ["8", "10", "12"], text, "holds", None,
                     "Eq. 12 makes θ̂(f + u) = ẋ2d − k2 e2 − e1, so Eq. 8 becomes "
                     "ė2 = −k2 e2 − e1 − θ̃(f + u) with θ̃ = θ̂ − θ (Eq. 10); identity "
                     "checked in the error coordinates")
    return Check("eq12", ["8", "10", "12"], text, "fails", None,
                 f"derived ė2 − claim = {sp.sstr(sp.simplify(e2_dot - claimed))}",
                 correct=sp.latex(sp.Eq(sp.Symbol(r"\dot e_2"), e2_dot)))


def check_eq11(law: sp.Expr | None = None) -> Check:
    """Eq. 11 cancels the θ̃ term of V̇; at the projection bounds what remains is ≤ 0."""
    # The model's law, with f + u named FU: u = FU − f.
    if law is None:
        law = bs.adaptive_law(E2, FU - wb.suspension_force_f())
    raw = law.args[-1][0] if isinstance(law, sp.Piecewise) else law
    # θ̃-terms of V̇ = e2·ė2 + θ̃·θ̂̇/r: from e2·(−θ̃·FU) and the law (θ̇ = 0).
    cross = sp.expand(E2 * (-THETA_TILDE * FU) + THETA_TILDE * raw / bs.r)
    text = (r"\dot{\hat\theta} = r e_2[f(z,t) + u(t)]\ (\text{projected onto }"
            r"[\theta_{\min},\theta_{\max}])\ \Rightarrow\ e_2\dot e_2|_{\tilde\theta} + "
            r"r^{-1}\tilde\theta\dot{\hat\theta} \le 0")
    if not identity_verdict(cross):
        return Check("eq11", ["10", "11"], text, "fails", None,
                     f"the θ̃ terms of V̇ do not cancel: {sp.sstr(cross)}",
                     correct=r"\dot{\hat\theta} = r e_2[f(z,t) + u(t)]")
    # On a bound with the raw rate pointing outwards, the model's law gives 0 and V̇ keeps
    # −θ̃·e2·FU. Write θ = bound ∓ δ (δ >= 0 exactly when θ lies inside the bounds).
    rho, r_pos, delta = sp.symbols("rho r_pos delta", positive=True)
    leftover_max = (-(bs.theta_max - wb.theta) * E2 * FU).subs(wb.theta, bs.theta_max - delta)
    leftover_min = (-(bs.theta_min - wb.theta) * E2 * FU).subs(wb.theta, bs.theta_min + delta)
    # Outward rate: r·e2·FU = ±ρ (ρ > 0), i.e. e2·FU = ±ρ/r.
    at_max = leftover_max.subs(E2 * FU, rho / r_pos)
    at_min = leftover_min.subs(E2 * FU, -rho / r_pos)
    stops = True
    if isinstance(law, sp.Piecewise):
        probe = {bs.r: r_pos, bs.theta_hat: bs.theta_max}
        positive_e2, positive_fu = sp.symbols("e2p FUp", positive=True)
        stops = (law.subs({E2: positive_e2, FU: positive_fu}).subs(probe) == 0
                 and law.subs({E2: positive_e2, FU: -positive_fu})
                 .subs({bs.r: r_pos, bs.theta_hat: bs.theta_min}) == 0)
    if not (stops and at_max.is_nonpositive and at_min.is_nonpositive):
        return Check("eq11", ["10", "11"], text, "fails", None,
                     f"at the bounds V̇ keeps {sp.sstr(at_max)} and {sp.sstr(at_min)}")
    return Check(
        "eq11", ["3", "10", "11"], text, "holds", None,
        "inside the bounds the law cancels the θ̃·e2·(f + u) term of V̇ exactly; on a bound "
        "with the rate pointing out the model's law stops (θ̂̇ = 0) and V̇ keeps "
        "−θ̃·e2·(f + u), which is <= 0 exactly when the true θ lies in [θ_min, θ_max] — "
        "the paper's own hypothesis (Eq. 3), hence 'holds'. Also needed, and given by the "
        "projection: θ̂(0) in [θ_min, θ_max] so that 1/θ̂ in Eq. 12 exists; the switching "
        "law has solutions in the Filippov sense.")


def checks() -> list[Check]:
    """Every check of this group."""
    return [check_eq9(), check_eq12(), check_eq11()]


if __name__ == "__main__":
    main(checks())

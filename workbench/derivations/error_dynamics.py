"""Eqs. 5-8: the error coordinates and their time derivatives.

The derivative of the moving-window integral ``∫_{t−τ}^{t} u(s) ds`` is taken by sympy's
Leibniz rule (``Integral.diff``), the states' derivatives from Eq. 2. Also derived: the
implementable variant with the estimate θ̂(t) in Eq. 6, and the terms it adds to ė2.

Run: ``python -m workbench.derivations.error_dynamics``.
"""

from __future__ import annotations

import sympy as sp

from workbench.controllers import backstepping as bs
from workbench.controllers import controller as law_inputs
from workbench.derivations.checks import Check, identity_verdict, main
from workbench.derivations.trajectory import (
    TAU,
    along_trajectory,
    compensation_integral,
    t,
    theta_hat_t,
    time_derivative,
    u_t,
)
from workbench.models import quarter_car as wb

__all__ = ["PAPER", "check_eq6_implementable", "check_eq7", "check_eq8", "check_leibniz",
           "checks", "e1_t", "e2_t", "paper_eq7", "paper_eq8"]


def e1_t() -> sp.Expr:
    """e1(t) = x1 − x1r (Eq. 5)."""
    return along_trajectory(bs.error_e1())


def e2_t(estimate: bool = False) -> sp.Expr:
    """e2(t) of Eq. 6 with the true θ (paper) or the estimate θ̂(t) (implementable)."""
    theta_e2 = bs.theta_hat if estimate else wb.theta
    return along_trajectory(bs.error_e2(True, theta_e2), estimate_varies=estimate)


def _f_t() -> sp.Expr:
    return along_trajectory(wb.suspension_force_f())


def paper_eq7(e2: sp.Symbol = bs.e2) -> sp.Expr:
    """Right side of Eq. 7 as printed: ``e2 + x2d − ẋ1r − θ∫u``."""
    return (e2 + along_trajectory(bs.virtual_control()) - along_trajectory(law_inputs.x1r_dot)
            - wb.theta * compensation_integral())


def paper_eq8() -> tuple[sp.Expr, sp.Expr]:
    """Both right sides of Eq. 8 as printed.

    ``θ[f + u(t−τ)] − ẋ2d + θ[u(t) − u(t−τ)]`` and ``θ[f + u(t)] − ẋ2d``.
    """
    x2d_dot = along_trajectory(bs.virtual_control_rate())
    middle = (wb.theta * (_f_t() + u_t(t - TAU)) - x2d_dot
              + wb.theta * (u_t(t) - u_t(t - TAU)))
    final = wb.theta * (_f_t() + u_t(t)) - x2d_dot
    return middle, final


#: The paper's right sides, by equation (what the checks compare against by default).
PAPER = {"7": paper_eq7, "8": paper_eq8}


def check_leibniz() -> Check:
    """d/dt ∫_{t−τ}^{t} u(s) ds = u(t) − u(t − τ), by sympy."""
    derivative = sp.diff(compensation_integral(), t)
    ok = identity_verdict(derivative - (u_t(t) - u_t(t - TAU)))
    claim = r"\frac{d}{dt}\int_{t-\tau}^{t}u(s)\,ds = u(t) - u(t-\tau)"
    return Check("eq8-leibniz", ["6", "8"], claim, "holds" if ok else "fails", None,
                 f"sympy's Leibniz rule gives {sp.sstr(derivative)}")


def check_eq7(claim: sp.Expr | None = None) -> Check:
    """Eq. 7: ė1 from Eq. 5 with x2 eliminated through Eq. 6."""
    claim = paper_eq7() if claim is None else claim
    e1_dot = time_derivative(e1_t())
    # Substitute the definition of e2 (Eq. 6, true θ) into the claimed right side.
    claimed = claim.xreplace({bs.e2: e2_t()})
    ok = identity_verdict(e1_dot - claimed)
    text = r"\dot e_1 = e_2 + x_{2d} - \dot x_{1r} - \theta\int_{t-\tau}^{t}u(s)\,ds"
    if ok:
        return Check("eq7", ["5", "6", "7"], text, "holds", None,
                     "ė1 = ż_s − ẋ1r; with e2 of Eq. 6 (true θ) the printed right side "
                     "equals it identically")
    return Check("eq7", ["5", "6", "7"], text, "fails", None,
                 f"ė1 − claim = {sp.sstr(sp.simplify(e1_dot - claimed))} ≠ 0",
                 correct=r"\dot e_1 = \dot x_1 - \dot x_{1r}")


def check_eq8(claims: tuple[sp.Expr, sp.Expr] | None = None) -> Check:
    """Eq. 8: ė2 of Eq. 6 (true θ, constant) along Eq. 2, Leibniz rule by sympy."""
    middle, final = paper_eq8() if claims is None else claims
    e2_dot = time_derivative(e2_t())
    bad = [name for name, rhs in (("middle", middle), ("final", final))
           if not identity_verdict(e2_dot - rhs)]
    text = (r"\dot e_2 = \theta[f(z,t) + u(t-\tau)] - \dot x_{2d} + \theta[u(t) - u(t-\tau)]"
            r" = \theta[f(z,t) + u(t)] - \dot x_{2d}")
    if bad:
        residual = sp.simplify(e2_dot - (final if "final" in bad else middle))
        return Check("eq8", ["2", "6", "8"], text, "fails", None,
                     f"the {' and '.join(bad)} form differs from the derived ė2 by "
                     f"{sp.sstr(residual)}",
                     correct=sp.latex(sp.Eq(sp.Symbol(r"\dot e_2"), e2_dot)))
    return Check("eq8", ["2", "6", "8"], text, "holds", None,
                 "d/dt of Eq. 6 along Eq. 2b, with θ constant and the integral "
                 "differentiated by sympy (u(t) − u(t−τ)), equals both printed forms: the "
                 "delayed force u(t−τ) cancels exactly")


def implementable_extra_terms() -> sp.Expr:
    """ė2 − θ[f + u(t)] + ẋ2d for e2 with θ̂(t) in Eq. 6 (what Eq. 8 misses)."""
    _, final = paper_eq8()
    return sp.expand(time_derivative(e2_t(estimate=True)) - final)


def check_eq6_implementable() -> Check:
    """Eq. 8 for the implementable e2 (θ̂(t) instead of the unknown θ in Eq. 6)."""
    extra = implementable_extra_terms()
    theta_tilde, rate = sp.symbols("thetatilde thetahat_dot")
    pretty = sp.collect(sp.expand(extra.subs(sp.Derivative(theta_hat_t(t), t), rate)
                                  .subs(theta_hat_t(t), wb.theta + theta_tilde)),
                        [compensation_integral(), theta_tilde])
    text = (r"\text{(workbench)}\ e_2 = x_2 - x_{2d} + \hat\theta\int_{t-\tau}^{t}u(s)\,ds"
            r"\ \Rightarrow\ \dot e_2 = \theta[f(z,t) + u(t)] - \dot x_{2d}")
    if identity_verdict(extra):
        return Check("eq6-implementable", ["6", "8"], text, "holds", None,
                     "no extra terms with θ̂(t) in Eq. 6")
    return Check(
        "eq6-implementable", ["6", "8"], text, "not-established", None,
        "the workbench's question, not a claim of the paper: the paper's analysis does not "
        "cover an implementable controller. Eq. 6 needs the unknown θ; a controller must "
        "use θ̂(t). Then ė2 = θ[f + u(t)] "
        f"− ẋ2d + ({sp.sstr(pretty)}) with θ̃ = θ̂ − θ: the delayed force no longer "
        "cancels unless θ̂ = θ, and the adaptation rate enters ė2.",
        correct=sp.latex(sp.Eq(sp.Symbol(r"\dot e_2"), sp.Symbol(r"\theta[f + u(t)] - "
                                                                  r"\dot x_{2d}") + pretty)))


def checks() -> list[Check]:
    """Every check of this group."""
    return [check_leibniz(), check_eq7(), check_eq8(), check_eq6_implementable()]


if __name__ == "__main__":
    main(checks())

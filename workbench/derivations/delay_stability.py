"""The paper's stability argument redone with delay-system tools: what can be proven.

* ``lk-linearised``, ``lk-linearised-nocomp`` — the loops of Eq. 12 (with and without the
  compensation of Eq. 6) linearised at rest at the default gains, θ̂ frozen at θ̂(0), get a
  Lyapunov–Krasovskii certificate from the Bessel–Legendre LMI hierarchy
  (:mod:`workbench.lti.delay_certificate`, verified after solving): exponentially stable
  for every constant delay in (0, τ̄]. The state is the whole car (z_s, ż_s, z_u, ż_u) and,
  with compensation, the window integral on its invariant hyperplane.
* ``lk-nonlinear`` — why the paper's V extended by the family
  ``V + ∫_{t−τ}^{t} (S + c(s − t + τ)) u(s)² ds`` (S, c ≥ 0) cannot close for the nonlinear
  adaptive loop: sympy shows the Jensen upper bound W of its V̇ is indefinite for every
  S, c ≥ 0, and W is the supremum of V̇ over histories nearly constant on the window, so V̇
  itself takes positive values. Other functionals over (e1, e2, ∫u, θ̃) (cross terms such
  as e1·∫u, other kernels) are not covered.
* ``eq14-zero-dynamics`` — the unsprung mass under the delayed command, which the paper
  never bounds: its equation, and the delay margin of its linear part.

Run: ``python -m workbench.derivations.delay_stability``.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import sympy as sp

from workbench.closed_loop import ClosedLoop
from workbench.controllers import backstepping as bs
from workbench.controllers import controller as law_inputs
from workbench.derivations.checks import Check, main, quadratic_form_matrix
from workbench.derivations.trajectory import E1, E2, TAU, J
from workbench.models import quarter_car as wb

__all__ = ["CERTIFICATE_ORDER", "check_lk_linearised", "check_lk_nonlinear",
           "check_zero_dynamics", "checks", "zero_dynamics"]

#: Bessel–Legendre order and bisection tolerance of the verdicts' certificates (order 2 is
#: within 1 % of the exact margins here; `workbench certify --order N` goes further).
CERTIFICATE_ORDER, _RTOL = 2, 1e-2


@lru_cache(maxsize=4)
def _certificate(controller: str) -> dict:
    """The certified bound of one paper loop at the default gains (cached: SDPs)."""
    from workbench.lti.delay_certificate import certify_loop
    from workbench.lti.linear_loop import linearize
    return certify_loop(linearize(ClosedLoop.build(controller)), (CERTIFICATE_ORDER,),
                        rtol=_RTOL)


def _floor(value: float, digits: int = 4) -> float:
    """``value`` rounded down to ``digits`` significant digits (a bound stays a bound)."""
    scale = 10 ** (digits - 1 - math.floor(math.log10(value)))
    return math.floor(value * scale) / scale


def check_lk_linearised(controller: str = "adaptive") -> Check:
    """What the verified LMI certificate proves for a paper loop linearised at rest."""
    compensated = controller == "adaptive"
    cid = "lk-linearised" if compensated else "lk-linearised-nocomp"
    found = _certificate(controller)
    text = (r"\text{(workbench)}\ \exists\,V(x_t):\ \dot V < 0\ \text{along the loop "
            r"linearised at rest (}\hat\theta = \hat\theta(0)\text{) for every constant }"
            r"\tau \in (0, \bar\tau]")
    which = ("with the compensation of Eq. 6 (augmented by w = ∫u, on the hyperplane "
             "c = w − ∫(Kx + k_I w) = 0 that excludes the spurious root s = 0)" if compensated
             else "without compensation (ẋ = A x + bK x(t − τ))")
    if not (found["verified"] and found["bound"]):
        return Check(cid, ["12", "17", "18", "19"], text, "not-established", None,
                     f"no verified certificate for the loop {which}: {found['reason']}")
    bound = _floor(found["bound"])
    margin = found["exact_margin"]
    checked = found["orders"][CERTIFICATE_ORDER].verification
    worst = max(v for k, v in checked["relative_extreme_eigenvalues"].items()
                if k.startswith("derivative"))
    return Check(
        cid, ["12", "17", "18", "19"], text, "holds-if", f"tau <= {bound!r}",
        f"a Lyapunov-Krasovskii functional (Bessel-Legendre order {CERTIFICATE_ORDER}, "
        f"solved by {found['orders'][CERTIFICATE_ORDER].solver} and verified afterwards: "
        f"largest eigenvalue of V̇'s LMI {worst:.2g} times its norm, every block with a "
        f"margin) proves the loop {which}, linearised at rest at the default gains with θ̂ "
        f"frozen at θ̂(0), exponentially stable for every constant delay in (0, "
        f"{bound!r}] s; the exact margin (crossing method) is {margin:.6g} s, so the "
        f"certificate reaches {100 * found['bound'] / margin:.3f} % of it, and the paper's "
        "τ = 0.01 s is inside. This is the decay Eq. 19 was to give and does not (eq19), "
        "for the whole state, the unsprung mass included (eq14-zero-dynamics), and without "
        "any bound on α. It is a statement about the linearisation: for the nonlinear loop "
        "with θ̂ frozen it implies local exponential stability by the principle of "
        "linearised stability for retarded functional differential equations (with "
        "compensation in the augmented form, whose invariant c persists in the nonlinear "
        "loop; a theorem not re-checked here); it says nothing global, and nothing about "
        "the adaptation "
        "(θ̂ moving, eq18-theta-tilde, eq16-varying-theta).")


def check_lk_nonlinear(v_dot_identity: sp.Expr, delta_u: sp.Symbol) -> Check:
    """Can a Lyapunov–Krasovskii term in u close the paper's argument (Eqs. 13–19)?

    ``v_dot_identity`` is V̇ of Eq. 16 (first line, checked by ``eq16-identity``) with
    ``delta_u`` for u(t) − u(t − τ). The family ``V + ∫_{t−τ}^{t}(S + c(s − t + τ))u² ds``,
    S, c ≥ 0, adds ``(S + cτ)u(t)² − S u(t−τ)² − c∫u²`` to V̇, and Jensen's inequality
    ``∫u² ≥ J²/τ`` bounds the last term. The result must be negative semidefinite in
    (e1, e2, J, u(t), u(t − τ)) — u(t) and u(t − τ) are free there: they depend on z_u, ż_u,
    which are not coordinates of V.

    W is only an upper bound of V̇_LK; the bound is tight: for histories of u that are
    constant on the window (the constant adjusted so that ∫u = J) except on short end
    pieces that reach u(t − τ) and u(t), ``∫u² → J²/τ`` as the pieces shrink while J, u(t),
    u(t − τ) stay fixed, so the supremum of V̇_LK over
    histories with given (e1, e2, J, u(t), u(t − τ)) is W. Hence W > 0 somewhere means
    V̇_LK > 0 somewhere. The claim is for this family only, not for every functional over
    (e1, e2, ∫u, θ̃).
    """
    s, c = sp.symbols("S c", nonnegative=True)
    u_now, u_past = sp.symbols("u_t u_past", real=True)
    w = (v_dot_identity.subs(delta_u, u_now - u_past) + (s + c * TAU) * u_now**2
         - s * u_past**2 - c * J**2 / TAU)
    variables = [E1, E2, J, u_now, u_past]
    m = quadratic_form_matrix(w, variables)
    u_diagonal = sp.simplify(m[3, 3])
    # With S = c = 0 (forced by u_diagonal <= 0) the principal minor on (J, u(t)):
    minor = sp.factor(m.subs({s: 0, c: 0}).extract([2, 3], [2, 3]).det())
    text = (r"V_{LK} = v + \int_{t-\tau}^{t}\big(S + c\,(s - t + \tau)\big)u(s)^2\,ds,\ "
            r"S, c \ge 0:\ \dot V_{LK} \le -\varepsilon\,(e_1^2 + e_2^2 + J^2)")
    if u_diagonal.is_nonnegative and minor.is_negative:
        return Check(
            "lk-nonlinear", ["13", "16", "18", "19"], text, "fails", None,
            f"V̇_LK <= W, a quadratic form in (e1, e2, J, u(t), u(t−τ)) whose u(t)² "
            f"coefficient is {sp.sstr(u_diagonal)} >= 0: W <= 0 for all values needs it = 0, "
            f"i.e. S = c = 0, and then the principal minor on (J, u(t)) is "
            f"{sp.sstr(minor)} < 0 (θ > 0): W is "
            "indefinite for every S, c >= 0. W came from Jensen's ∫u² >= J²/τ, an upper "
            "bound of V̇_LK; it is tight: histories of u constant on the window (with ∫u = "
            "J) except on short end pieces reaching u(t − τ) and u(t) keep J, u(t), "
            "u(t − τ) and make ∫u² → J²/τ as the pieces shrink, so sup V̇_LK over the "
            "histories = W > 0 somewhere — V̇_LK itself is positive at some states, and "
            "no member of the family closes the argument. "
            "Only this family is covered (not, e.g., cross terms e1·∫u or other kernels). "
            "The reason it fails is the term θ·u(t)·J of the paper's V̇: u(t) (Eq. 12) "
            "is a function of z_u, ż_u, which the family does not see; and V̇ has no θ̃ "
            "term at all (eq18-theta-tilde), so θ̃ can at best be bounded, not decay. The "
            "natural remedy is a functional of the whole state (the car's four states and "
            "the window of u): for the linearisation that is what the LMI certificate "
            "finds (lk-linearised); for the nonlinear adaptive loop it would further need "
            "the cubic spring bounded (a sector on a region) and θ̂'s products of small "
            "signals — not attempted.",
            correct=r"V = \xi^\top P\xi + \int x^\top S x + h\int\!\!\int \dot x^\top R\dot x"
                    r"\ \text{over the full state (lk-linearised)}")
    return Check("lk-nonlinear", ["13", "16", "18", "19"], text, "not-established", None,
                 f"u(t)² coefficient {sp.sstr(u_diagonal)}, (J, u) minor {sp.sstr(minor)}")


def zero_dynamics() -> dict:
    """The unsprung mass under the cancellation of Eq. 12 arriving τ late.

    With perfect tracking (z_s = ż_s = x1r = 0, e1 = e2 = 0, ∫u = 0) the command of Eq. 12
    is ``u = f_cs + f_ks``-cancelling, ``u(t) = −g(z_u, ż_u)``, g = c_s ż_u + k_s z_u + δ_s z_u³;
    it reaches the plant τ later, so Eq. 2's unsprung mass obeys
    ``m_u z̈_u = −g(t) + g(t − τ) − c_u ż_u − k_u z_u`` (road at rest). Returns the
    right-hand side, its linear part ``ẋ = A x + A_d x(t − τ)`` (x = (z_u, ż_u)) at the
    default car, and that part's exact delay margin.
    """
    from workbench.lti.spectral_roots import axis_crossings
    rest = {wb.z_s: 0, wb.zdot_s: 0, law_inputs.x1r: 0, law_inputs.x1r_dot: 0,
            law_inputs.x1r_ddot: 0, law_inputs.I: 0}
    command = sp.simplify(bs.control_law().subs(rest))
    past = sp.symbols("z_u_past zdot_u_past", real=True)
    arriving = command.subs({wb.z_u: past[0], wb.zdot_u: past[1]})
    rhs = wb.plant_rhs()[3].subs({wb.z_s: 0, wb.zdot_s: 0, wb.q: 0, wb.qdot: 0})
    rhs = sp.expand(rhs.subs(wb.u_delayed, arriving))
    values = ClosedLoop.build("adaptive").values
    at_rest = {wb.z_u: 0, wb.zdot_u: 0, past[0]: 0, past[1]: 0}
    field = sp.Matrix([wb.zdot_u, rhs])

    def numbers(symbols):
        return np.array(field.jacobian(list(symbols)).subs(at_rest).xreplace(values).evalf(),
                        dtype=float)
    a, ad = numbers([wb.z_u, wb.zdot_u]), numbers(past)
    return {"command": command, "rhs": rhs, "a": a, "ad": ad,
            "crossings": axis_crossings(a, ad)}


def check_zero_dynamics() -> Check:
    """(e) of the audit: the unsprung-mass dynamics under u(t − τ) are never bounded."""
    zd = zero_dynamics()
    depends = sorted(map(str, bs.control_law().free_symbols & {wb.z_u, wb.zdot_u}))
    linear = zd["crossings"]
    if linear["reason"] == "no crossing":
        verdict_linear = ("its linear part is stable for every delay (no imaginary-axis "
                          "crossing, Chen-Gu-Nett, at the default car)")
    elif linear["delay_margin"] is not None:
        verdict_linear = (f"its linear part loses stability at τ = "
                          f"{linear['delay_margin']:.4g} s")
    else:
        verdict_linear = f"its linear part: {linear['reason']}"
    text = (r"\text{(implicit in Eqs. 14, 16)}\ z_u,\ \dot z_u\ \text{stay bounded under}"
            r"\ u(t-\tau)")
    return Check(
        "eq14-zero-dynamics", ["2", "12", "14", "16"], text, "not-established", None,
        f"u of Eq. 12 depends on {depends}, so bounding u (and α) needs the unsprung mass "
        "bounded, which the paper never shows. Under its own cancellation arriving τ late "
        f"(e1 = e2 = ∫u = 0, road at rest) Eq. 2 gives z̈_u = {sp.sstr(zd['rhs'])} with "
        "z_u_past = z_u(t − τ): a nonlinear delay equation g(t − τ) − g(t) with the cubic "
        f"spring; {verdict_linear}. With the errors nonzero, u(t − τ) also carries e1, e2 "
        "and ∫u as inputs: boundedness needs an input-to-state argument for this delayed "
        "subsystem, which nobody gave. For the linearised loop the whole state, z_u "
        "included, is certified (lk-linearised).")


def checks(v_dot_identity: sp.Expr | None = None, delta_u: sp.Symbol | None = None
           ) -> list[Check]:
    """The checks of this module (``lk-nonlinear`` only when V̇ of Eq. 16 is given)."""
    out = [check_lk_linearised("adaptive"), check_lk_linearised("adaptive-nocomp")]
    if v_dot_identity is not None:
        out.append(check_lk_nonlinear(v_dot_identity, delta_u))
    return [*out, check_zero_dynamics()]


if __name__ == "__main__":  # lk-nonlinear: python -m workbench.derivations.lyapunov
    main(checks())

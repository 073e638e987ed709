"""Eqs. 13-19: the Lyapunov argument, step by step.

Everything is in the error coordinates ``(e1, e2, J = ∫_{t−τ}^{t} u ds, θ̃)`` with
``Δu = u(t) − u(t−τ)``; ``ė1, ė2`` are the derived closed-loop dynamics of
:mod:`workbench.derivations.control_adaptation`, ``J̇ = Δu`` is sympy's Leibniz rule and θ̃̇ = θ̂̇ the
model's adaptive law (inside the projection bounds; on them :func:`check_eq11` applies).
The inequalities are decided exactly as quadratic forms (:mod:`workbench.derivations.checks`).

Run: ``python -m workbench.derivations.lyapunov``.
"""

from __future__ import annotations

import sympy as sp

from workbench.controllers import backstepping as bs
from workbench.controllers import controller as law_inputs
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.derivations.checks import (
    Check,
    identity_verdict,
    main,
    principal_minors,
    quadratic_form_matrix,
    semidefinite_verdict,
)
from workbench.derivations.control_adaptation import closed_loop
from workbench.derivations.trajectory import (
    DELTA_U,
    E1,
    E2,
    FU,
    THETA_HAT_DOT,
    THETA_TILDE,
    J,
    t,
)
from workbench.models import quarter_car as wb

__all__ = [
    "LAM",
    "check_eq12_reference",
    "check_eq13",
    "check_eq14_alpha",
    "check_eq14_invariance",
    "check_eq15a",
    "check_eq15b",
    "check_eq16_bound",
    "check_eq16_identity",
    "check_eq16_implementable",
    "check_eq16_varying_theta",
    "check_eq17",
    "check_eq18",
    "check_eq18_from_bound",
    "check_eq18_theta_tilde",
    "check_eq19",
    "check_eq19_conclusion",
    "check_eq19_solution",
    "checks",
    "paper",
    "v_dot",
]

#: λ of Eqs. 17-19 (``lambda`` is a Python keyword, so conditions name it ``lam``).
LAM = sp.Symbol("lam", real=True)
_V0, _ALPHA = sp.symbols("v0 alpha", real=True)
#: The adaptation gain, "a positive constant" (below Eq. 11). The model allows r = 0
#: (adaptation off), for which Eq. 13 is undefined.
_R = sp.Symbol("r", positive=True)
#: The workbench's default θ_max, to say what a condition means for a real car.
_THETA_MAX_DEFAULT = sp.nsimplify(AdaptiveParameters().theta_max)


def paper() -> dict[str, sp.Expr]:
    """The paper's expressions, retyped from Eqs. 13-19 (in the error coordinates)."""
    theta, k1, k2 = wb.theta, bs.k1, bs.k2
    return {
        "V": bs.lyapunov_candidate(E1, E2, J, THETA_TILDE).subs(bs.r, _R),           # 13
        "15a": (E1 * J, E1**2 + J**2 / 4),                                           # lhs, rhs
        "15b": (DELTA_U * J, J**2 + DELTA_U**2 / 4),
        "16-identity": -k1 * E1**2 - k2 * E2**2 - E1 * theta * J + theta * DELTA_U * J,
        "16-bound": -(k1 - theta) * E1**2 - k2 * E2**2 + 2 * theta * J**2 + DELTA_U**2 / 4,
        "alpha": DELTA_U**2 / 4,
        "17": sp.Min(k1 - bs.theta_max, k2, -2 * bs.theta_max, 0, evaluate=False),
        "19": _ALPHA / (2 * LAM) + (_V0 - _ALPHA / (2 * LAM)) * sp.exp(-2 * LAM * t),
    }


def v_dot(estimate: bool = False) -> sp.Expr:
    """V̇ of Eq. 13 along the closed loop (inside the projection bounds).

    ``estimate`` uses the implementable e2 (θ̂(t) in Eq. 6) in V and in the dynamics.
    """
    v = paper()["V"]
    e1_dot, e2_dot = closed_loop(estimate)
    rate = bs.adaptive_rate_raw(E2, FU - wb.suspension_force_f()).subs(bs.r, _R)
    e2_dot = e2_dot.subs(THETA_HAT_DOT, rate)
    return sp.expand(sp.diff(v, E1) * e1_dot + sp.diff(v, E2) * e2_dot
                     + sp.diff(v, J) * DELTA_U + sp.diff(v, THETA_TILDE) * rate)


def check_eq13(v: sp.Expr | None = None) -> Check:
    """V of Eq. 13 is positive definite in (e1, e2, J, θ̃)."""
    v = paper()["V"] if v is None else v
    m = quadratic_form_matrix(v, [E1, E2, J, THETA_TILDE])
    leading = [m[:k, :k].det() for k in range(1, 5)]
    ok = all(sp.simplify(d).is_positive for d in leading)
    text = (r"v = \tfrac12 e_1^2 + \tfrac12 e_2^2 + \tfrac12\theta\Big(\int_{t-\tau}^{t}"
            r"u\,ds\Big)^2 + \tfrac12 r^{-1}\tilde\theta^2 > 0")
    return Check("eq13", ["13", "14"], text, "holds" if ok else "fails", None,
                 f"leading principal minors {sp.sstr(leading)} are positive for θ, r > 0 "
                 "(Sylvester): v is positive definite, so its sublevel set A of Eq. 14 is "
                 "a compact ellipsoid" if ok else f"leading minors {sp.sstr(leading)}")


def check_eq14_alpha() -> Check:
    """Eq. 14's claim that on A the delayed increment u(t) − u(t−τ) is bounded."""
    state_free = bs.control_law().free_symbols & {wb.z_u, wb.zdot_u}
    text = (r"\text{on } A:\ \|u(t) - u(t-\tau)\| \text{ has a maximum}")
    return Check(
        "eq14-alpha", ["14", "16"], text, "not-established", None,
        f"u(t) of Eq. 12 depends on {sorted(map(str, state_free))} (through f_cs, f_ks), "
        "which are not coordinates of A = {v <= ζ}; and u(t − τ) is a past value, not a "
        "function of the present (e1, e2, ∫u, θ̃). So v <= ζ bounds neither u(t) nor "
        "u(t − τ): a bound on α = ¼Δu² needs a bound on the unsprung-mass (zero) dynamics, "
        "which the paper does not analyse. Continuity of u gives boundedness on compact "
        "time intervals only.")


def check_eq15a(claim: tuple[sp.Expr, sp.Expr] | None = None) -> Check:
    """Eq. 15a: e1·∫u ≤ e1² + ¼(∫u)² for all values."""
    lhs, rhs = paper()["15a"] if claim is None else claim
    verdict, condition, detail = semidefinite_verdict(rhs - lhs, [E1, J])
    text = (r"e_1\int_{t-\tau}^{t}u\,ds \le e_1^2 + \tfrac14\Big(\int_{t-\tau}^{t}"
            r"u\,ds\Big)^2")
    return Check("eq15a", ["15a"], text, verdict, condition,
                 detail + "; rhs − lhs = (e1 − J/2)², Eq. 16 needs it with −e1, which holds "
                 "likewise ((e1 + J/2)² >= 0)" if verdict == "holds" else detail)


def check_eq15b(claim: tuple[sp.Expr, sp.Expr] | None = None) -> Check:
    """Eq. 15b: Δu·∫u ≤ (∫u)² + ¼Δu² for all values."""
    lhs, rhs = paper()["15b"] if claim is None else claim
    verdict, condition, detail = semidefinite_verdict(rhs - lhs, [J, DELTA_U])
    text = (r"(u(t)-u(t-\tau))\int_{t-\tau}^{t}u\,ds \le \Big(\int_{t-\tau}^{t}u\,ds\Big)^2"
            r" + \tfrac14[u(t)-u(t-\tau)]^2")
    return Check("eq15b", ["15b"], text, verdict, condition, detail)


def check_eq16_identity(claim: sp.Expr | None = None) -> Check:
    """Eq. 16, first line: V̇ as an identity along the closed loop."""
    claim = paper()["16-identity"] if claim is None else claim
    derived = v_dot()
    text = (r"\dot v = -k_1e_1^2 - k_2e_2^2 - e_1\theta\int_{t-\tau}^{t}u\,ds + "
            r"\theta[u(t)-u(t-\tau)]\int_{t-\tau}^{t}u\,ds")
    if identity_verdict(derived - claim):
        return Check("eq16-identity", ["13", "16"], text, "holds", None,
                     "V̇ from Eqs. 7-12 (e1·e2 terms cancel, the θ̃ terms cancel by Eq. 11, "
                     "J̇ = Δu by Leibniz) equals the printed expression; inside the "
                     "projection bounds (on them V̇ is smaller, see eq11)")
    return Check("eq16-identity", ["13", "16"], text, "fails", None,
                 f"derived V̇ − claim = {sp.sstr(sp.factor(derived - claim))}",
                 correct=sp.latex(sp.Eq(sp.Symbol(r"\dot v"), derived)))


def check_eq16_implementable() -> Check:
    """V̇ for the implementable e2 (θ̂(t) in Eq. 6): the terms the paper's V̇ lacks."""
    extra = sp.factor_terms(sp.expand(v_dot(estimate=True) - paper()["16-identity"]))
    text = (r"\text{(workbench)}\ e_2 = x_2 - x_{2d} + \hat\theta\int u\,ds\ \Rightarrow\ "
            r"\dot v = -k_1e_1^2 - k_2e_2^2 - e_1\theta\int u\,ds + \theta\Delta u\int u\,ds")
    if identity_verdict(extra):
        return Check("eq16-implementable", ["6", "16"], text, "holds", None,
                     "no extra terms")
    return Check("eq16-implementable", ["6", "11", "16"], text, "not-established", None,
                 "the workbench's question, not a claim of the paper: the paper's argument "
                 "uses the unknown θ inside e2 (Eq. 6, hence Eq. 12). "
                 f"With θ̂ in Eq. 6 (what a controller can compute) V̇ gains "
                 f"{sp.sstr(sp.collect(extra, [THETA_TILDE, J]))} (J = ∫u, Deltau = Δu, "
                 "thetatilde = θ̂ − θ): sign-indefinite terms in θ̃ that Eq. 11 does not "
                 "cancel, so the paper's argument does not cover the implementable "
                 "controller",
                 correct=sp.latex(sp.Eq(sp.Symbol(r"\dot v"), v_dot(estimate=True))))


def check_eq16_bound(claim: sp.Expr | None = None) -> Check:
    """Eq. 16, second line: the bound on V̇ (via 15a, 15b), as a quadratic form."""
    bound = paper()["16-bound"] if claim is None else claim
    verdict, condition, detail = semidefinite_verdict(
        bound - paper()["16-identity"], [E1, E2, J, DELTA_U], wb.theta,
        sample={wb.theta: sp.Rational(1, 324)})
    text = (r"\dot v \le -(k_1-\theta)e_1^2 - k_2e_2^2 + 2\theta\Big(\int_{t-\tau}^{t}u\,ds"
            r"\Big)^2 + \alpha,\quad \alpha = \tfrac14[u(t)-u(t-\tau)]^2")
    if verdict == "holds-if":
        # The route the paper names: 15a (with −e1) on −θe1J and 15b on θΔuJ.
        _, rhs_a = paper()["15a"]
        _, rhs_b = paper()["15b"]
        route = (-bs.k1 * E1**2 - bs.k2 * E2**2 + wb.theta * rhs_a.subs(E1, -E1)
                 + wb.theta * rhs_b)
        slack = sp.expand(bound - route)
        _, route_condition, _ = semidefinite_verdict(slack, [E1, E2, J, DELTA_U], wb.theta)
        detail += (f"; by 15a and 15b as the paper names them, v̇ <= {sp.sstr(route)}, and "
                   f"the printed bound exceeds that by {sp.sstr(slack)} (>= 0 when "
                   f"{route_condition}; θ = 1/m_s <= 1 for any car above 1 kg)")
    return Check("eq16-bound", ["15a", "15b", "16"], text, verdict, condition, detail,
                 correct=None)


def check_eq17(lam: sp.Expr | None = None) -> Check:
    """Eq. 17: is λ a positive decay rate, as Eqs. 18-19 use it?"""
    lam = paper()["17"] if lam is None else lam
    args = lam.args if isinstance(lam, sp.Min) else (lam,)
    negative = [a for a in args if a.is_negative]
    text = r"\lambda = \min\{k_1-\theta_{\max},\ k_2,\ -2\theta_{\max},\ 0\}"
    if negative:
        value = sp.Min(*args)  # sympy orders the entries by the symbols' signs
        example = value.subs(bs.theta_max, _THETA_MAX_DEFAULT)
        return Check(
            "eq17", ["17", "18", "19"], text, "fails", None,
            f"the set contains {sp.sstr(negative[0])} < 0 (θ_max > 0), so λ < 0 for every "
            f"choice of gains; with k1, k2 > 0 the minimum is exactly λ = {sp.sstr(value)} "
            f"(the entry 0 alone already forces λ <= 0). λ is never a decay rate, and −2λv in "
            f"Eq. 18 is a growth term (at θ_max = {_THETA_MAX_DEFAULT}: λ = {example})",
            correct=r"\lambda = " + sp.latex(value) + " < 0")
    return Check("eq17", ["17", "18", "19"], text, "holds-if",
                 sp.sstr(sp.And(*[sp.Gt(a, 0) for a in args])),
                 "λ > 0 exactly when every entry of the min is positive")


def _nonnegative_for_all_theta(minors) -> list[sp.Expr] | None:
    """Conditions on the gains under which every minor is >= 0 for all θ in (0, θ_max].

    Each minor is factored; positive factors and even powers are dropped. What remains
    must be linear in θ (Eq. 3 allows any θ <= θ_max): its worst case is θ = θ_max when it
    decreases with θ and θ → 0 when it increases. Returns ``None`` when some minor is
    negative whatever the gains.
    """
    theta, conditions = wb.theta, []
    for minor in minors:
        minor = sp.factor(minor)
        if minor.is_nonnegative:
            continue
        numerator, _ = sp.fraction(minor)  # denominators are products of r, numbers
        coefficient, factors = sp.factor_list(numerator)
        sign = 1 if coefficient > 0 else -1
        rest = sp.Integer(sign)
        for factor, power in factors:
            if factor.is_positive or power % 2 == 0:
                continue
            rest *= factor**power
        if rest.is_number:
            if rest < 0:
                return None
            continue
        slope = sp.diff(rest, theta)
        if sp.diff(slope, theta) != 0:
            raise ValueError(f"minor not linear in theta: {rest}")
        worst = rest.subs(theta, bs.theta_max if slope.is_negative else 0)
        worst = sp.factor(worst)
        kept = sp.Integer(1)
        for factor, power in sp.factor_list(worst)[1]:
            if not (factor.is_positive or power % 2 == 0):
                kept *= factor**power
        if sp.factor_list(worst)[0] < 0:
            kept = -kept
        if kept.is_number:
            if kept < 0:
                return None
            continue
        conditions.append(sp.Ge(kept, 0))
    return _strongest(conditions)


def _strongest(conditions: list[sp.Expr]) -> list[sp.Expr]:
    """Of conditions linear in k1 (``k1 >= L_i``), keep those no other one implies."""
    bounds, other = [], []
    for c in conditions:
        expr = c.lhs - c.rhs
        if bs.k1 in expr.free_symbols and sp.diff(expr, bs.k1).is_positive \
                and sp.diff(expr, bs.k1, 2) == 0:
            bounds.append(sp.solve(sp.Eq(expr, 0), bs.k1)[0])
        else:
            other.append(c)
    keep = [b for i, b in enumerate(bounds)
            if not any(j != i and (other_b - b).is_positive
                       for j, other_b in enumerate(bounds))]
    return [sp.Ge(bs.k1, b) for b in dict.fromkeys(keep)] + other


def check_eq18(lam: sp.Expr | None = None) -> Check:
    """Eq. 18 from Eq. 16's identity: does v̇ <= −2λv + α hold with λ of Eq. 17?

    With v̇ the exact expression of Eq. 16 (first line) and α = ¼Δu², the claim is that the
    quadratic form −2λv + α − v̇ in (e1, e2, ∫u, θ̃, Δu) is positive semidefinite, for
    every θ in (0, θ_max].
    """
    lam = paper()["17"] if lam is None else lam
    p = paper()
    lam_value = sp.Min(*lam.args) if isinstance(lam, sp.Min) else lam  # evaluated
    form = -2 * lam_value * p["V"] + p["alpha"] - p["16-identity"]
    m = quadratic_form_matrix(form, [E1, E2, J, THETA_TILDE, DELTA_U])
    conditions = _nonnegative_for_all_theta(principal_minors(m))
    text = r"\dot v \le -2\lambda v + \alpha"
    if conditions is None:
        return Check("eq18", ["16", "17", "18"], text, "fails", None,
                     f"with λ = {sp.sstr(lam_value)} a principal minor of −2λv + α − v̇ is "
                     "negative for every choice of gains",
                     correct=r"\lambda \le \min\{k_2,\,-\theta_{\max}\}\ \text{and}\ "
                             r"(k_1-\lambda)(-\lambda-\theta) \ge \theta/4")
    if not conditions:
        return Check("eq18", ["16", "17", "18"], text, "holds", None,
                     f"with λ = {sp.sstr(lam_value)} −2λv + α − v̇ is positive semidefinite "
                     "for every admissible value")
    condition = sp.And(*conditions)
    defaults = AdaptiveParameters()
    at_default = bool(condition.subs({bs.theta_max: _THETA_MAX_DEFAULT,
                                      bs.k1: sp.nsimplify(defaults.k1)}))
    return Check(
        "eq18", ["16", "17", "18"], text, "holds-if", sp.sstr(condition),
        f"the paper's λ is {sp.sstr(lam_value)} (eq17). From the exact v̇ (Eq. 16, first "
        f"line), −2λv + α − v̇ is positive semidefinite for all θ in (0, θ_max] exactly when "
        f"{sp.sstr(condition)} (all principal minors >= 0, worst case θ = θ_max); at the "
        f"default gains (k1 = {defaults.k1:g}, θ_max = {_THETA_MAX_DEFAULT}) that is "
        f"{at_default}. So Eq. 18 can hold, but only with λ <= 0: it bounds growth, not decay "
        "(eq19). Through the printed bound instead of the identity it needs more "
        "(eq18-from-bound).")


def check_eq18_from_bound(lam: sp.Expr | None = None) -> Check:
    """Eq. 18 from Eq. 16's printed bound: for which λ does v̇ <= −2λv + α follow?"""
    lam_paper = paper()["17"] if lam is None else lam
    p = paper()
    form = -2 * LAM * p["V"] - (p["16-bound"] - p["alpha"])
    m = quadratic_form_matrix(form, [E1, E2, J, THETA_TILDE])
    if not m.is_diagonal():
        raise ValueError("the Eq. 18 form is expected to be diagonal")
    # Each diagonal coefficient >= 0 is linear in λ: λ <= bound_i.
    bounds = [sp.solve(sp.Eq(m[i, i], 0), LAM)[0] for i in range(4)]
    worst = [sp.simplify(b.subs(wb.theta, bs.theta_max)) for b in bounds]  # θ <= θ_max
    needed = sp.Min(*worst)
    per_term = ", ".join(f"{name}: λ <= {sp.sstr(b)}"
                         for name, b in zip(("e1²", "e2²", "(∫u)²", "θ̃²"), worst, strict=True))
    text = (r"\dot v \le -(k_1-\theta)e_1^2 - k_2e_2^2 + 2\theta\Big(\int u\Big)^2 + \alpha"
            r"\ \Rightarrow\ \dot v \le -2\lambda v + \alpha")
    # The paper's λ = min{…}: λ <= b holds iff some entry is <= b.
    unmet = []
    for b in worst:
        holds = [sp.simplify(sp.Le(a, b)) for a in lam_paper.args] \
            if isinstance(lam_paper, sp.Min) else [sp.simplify(sp.Le(lam_paper, b))]
        if sp.true in holds:
            continue
        unmet.append((b, [h for h in holds if h is not sp.false]))
    correct = (r"\dot v \le -2\lambda v + \alpha\ \text{ for }\ \lambda \le " +
               sp.latex(needed) + r"\ (<0)")
    if not unmet:
        return Check("eq18-from-bound", ["16", "17", "18"], text, "holds", None,
                     f"the given λ satisfies λ <= {sp.sstr(needed)}")
    impossible = [b for b, options in unmet if not options]
    if impossible:
        return Check("eq18-from-bound", ["16", "17", "18"], text, "fails", None,
                     f"the given λ = {sp.sstr(lam_paper)} can never satisfy λ <= "
                     f"{sp.sstr(impossible[0])}; this route needs λ <= {sp.sstr(needed)}",
                     correct=correct)
    conditions = [_weakest_lower_bound(options) for _, options in unmet]
    condition = sp.And(*conditions)
    at_default = condition.subs(bs.theta_max, _THETA_MAX_DEFAULT)
    return Check(
        "eq18-from-bound", ["16", "17", "18"], text, "holds-if", sp.sstr(condition),
        f"every diagonal coefficient of −2λv − (bound − α) must be >= 0 ({per_term}), so "
        f"from the printed bound Eq. 18 follows for λ <= {sp.sstr(needed)} and only for such "
        f"λ. The paper's λ meets that only if {sp.sstr(condition)}, i.e. a lightest sprung "
        f"mass 1/θ_max of at most {sp.sstr(1 / _solve_bound(condition))} kg: at the default "
        f"θ_max = {_THETA_MAX_DEFAULT} the condition is {bool(at_default)}. Either way λ < 0.",
        correct=correct)


def _solve_bound(condition) -> sp.Expr:
    """The number L of a condition ``theta_max >= L``."""
    return sp.solve(sp.Eq(condition.lhs, condition.rhs), bs.theta_max)[0]


def _weakest_lower_bound(options) -> sp.Expr:
    """Of conditions ``θ_max >= L_i`` (L_i may hold k1 > 0), the one implied by the others.

    Each option is solved for θ_max; an option whose bound exceeds another's for every
    admissible k1 is dropped (θ_max >= k1 + 2 implies θ_max >= 1).
    """
    bounds = [sp.solve(sp.Eq(o.lhs, o.rhs), bs.theta_max)[0] for o in options]
    keep = [i for i, b in enumerate(bounds)
            if not any(j != i and (b - other).is_positive for j, other in enumerate(bounds))]
    return sp.Or(*[sp.Ge(bs.theta_max, bounds[i]) for i in keep])


def check_eq19_solution(bound: sp.Expr | None = None) -> Check:
    """Eq. 19 as the solution of the comparison equation ẏ = −2λy + α, y(0) = v(0)."""
    y = paper()["19"] if bound is None else bound
    residual = sp.simplify(sp.diff(y, t) - (-2 * LAM * y + _ALPHA))
    initial = sp.simplify(y.subs(t, 0) - _V0)
    text = (r"v(t) \le \frac{\alpha}{2\lambda} + \Big(v(0) - \frac{\alpha}{2\lambda}\Big)"
            r"e^{-2\lambda t}")
    if residual == 0 and initial == 0:
        return Check("eq19-solution", ["18", "19"], text, "holds-if", "Ne(lam, 0)",
                     "solves ẏ = −2λy + α with y(0) = v(0) (sympy), so by the comparison "
                     "lemma it bounds v for λ ≠ 0 (lam = λ) and a constant α; α = ¼Δu² "
                     "varies, so α must be read as its supremum, which eq14-alpha finds "
                     "unestablished")
    return Check("eq19-solution", ["18", "19"], text, "fails", None,
                 f"ẏ + 2λy − α = {sp.sstr(residual)}, y(0) − v(0) = {sp.sstr(initial)}",
                 correct=r"v(t) \le \frac{\alpha}{2\lambda} + \Big(v(0) - "
                         r"\frac{\alpha}{2\lambda}\Big)e^{-2\lambda t}")


def check_eq19(lam: sp.Expr | None = None) -> Check:
    """Eq. 19's conclusion: e1, e2 and ∫u stay bounded as t → ∞."""
    p = paper()
    lam = sp.Min(*p["17"].args) if lam is None else lam  # the paper's λ, evaluated
    limit = sp.limit(p["19"].subs(LAM, lam).subs({_V0: 1, _ALPHA: 1}), t, sp.oo)
    text = (r"t\to\infty:\ e_1,\ e_2,\ \int_{t-\tau}^{t}u\,ds\ \text{bounded}")
    if limit.is_finite:
        return Check("eq19", ["17", "18", "19"], text, "holds-if", "lam > 0",
                     f"at λ = {sp.sstr(lam)} the bound tends to {limit}")
    # No positive λ can satisfy Eq. 18: at e1 = e2 = θ̃ = Δu = 0, J ≠ 0, v̇ = α = 0 while
    # −2λv = −λθJ² < 0.
    point = {E1: 0, E2: 0, THETA_TILDE: 0, DELTA_U: 0}
    gap = sp.factor((-2 * LAM * p["V"] + p["alpha"] - p["16-identity"]).subs(point))
    return Check(
        "eq19", ["14", "17", "18", "19"], text, "not-established", None,
        f"no λ > 0 can satisfy Eq. 18: at e1 = e2 = θ̃ = Δu = 0 with ∫u = J ≠ 0, v̇ = α = 0 "
        f"but −2λv + α − v̇ = {sp.sstr(gap)}, negative for λ > 0; so Eq. 18 holds at best "
        f"with λ <= 0 (eq18), and Eq. 19's bound then grows: at the paper's λ = "
        f"{sp.sstr(lam)}, with v(0) = α = 1, it tends to {limit} as t → ∞. The α it uses is a "
        "supremum nobody has shown to exist (eq14-alpha). Missing for the stability claim: "
        "a v̇ with a negative (∫u)² term (e.g. a Lyapunov-Krasovskii functional with "
        "∫_{t−τ}^{t}∫_s^t u² dr ds), a bound of u(t) − u(t−τ) by the state including the "
        "unsprung mass, and an analysis that covers θ̂ in Eq. 6 (eq16-implementable).")


# --- hypotheses the argument uses silently (an audit; each one a checked verdict) ---------

def check_eq18_theta_tilde(derived: sp.Expr | None = None) -> Check:
    """(a) Eq. 18 with λ > 0 fails along θ̃ as well: V̇ has no θ̃ term.

    ``derived``: V̇ to examine (default :func:`v_dot`, the exact one along the loop).
    """
    p = paper()
    derived = v_dot() if derived is None else derived
    coefficient = sp.expand(sp.diff(derived, THETA_TILDE, 2) / 2)
    point = {E1: 0, E2: 0, J: 0, DELTA_U: 0}
    # α of Eq. 18 is the supremum over A (Eq. 14), a constant > 0, not ¼Δu² at the point.
    alpha, lam, square = sp.symbols("alpha lam thetatilde2", positive=True)
    gap = sp.factor((-2 * lam * p["V"] + alpha - derived).subs(point))
    text = r"\dot v \le -2\lambda v + \alpha\ \ (\lambda > 0)\ \text{along}\ \tilde\theta"
    if coefficient == 0 and THETA_TILDE not in derived.free_symbols:
        threshold = sp.solve(sp.Eq(gap.subs(THETA_TILDE**2, square), 0), square)
        fails_beyond = sp.solve_univariate_inequality(
            gap.subs(THETA_TILDE**2, square) < 0, square)
        spread = bs.theta_max - bs.theta_min
        return Check(
            "eq18-theta-tilde", ["11", "13", "16", "18"], text, "fails", None,
            f"V̇ (inside the projection bounds, eq16-identity) has no θ̃ at all (θ̃² "
            f"coefficient {coefficient}): at e1 = e2 = ∫u = Δu = 0, θ̃ ≠ 0, v̇ = 0 while "
            f"v = θ̃²/(2r), so with α the constant of Eq. 14 (a supremum over A, > 0) "
            f"−2λv + α − v̇ = {sp.sstr(gap)}, negative exactly when θ̃² > "
            f"{sp.sstr(threshold[0]) if len(threshold) == 1 else threshold} (sympy: "
            f"{sp.sstr(fails_beyond.subs(square, THETA_TILDE**2))}): Eq. 18 fails for λ > 0 "
            "wherever the estimation error exceeds √(rα/λ) — the second direction, beside "
            "∫u (eq19), in which no decay rate exists, only a bounded region. The usual "
            "repair is a bound, not a decay: if θ̂(0) ∈ [θ_min, θ_max] the projection (and "
            "the model's clip) keeps θ̂(t) there, θ lies there by Eq. 3, so θ̃² <= "
            "(θ_max − θ_min)²: the θ̃ direction breaks Eq. 18 only if (θ_max − θ_min)² > "
            "rα/λ, and since −2λ·θ̃²/(2r) >= −λ(θ_max − θ_min)²/r, Eq. 18 holds along it "
            f"once α is raised by λ·({sp.sstr(spread)})²/r — the e1, e2 and ∫u directions "
            "still need a rate "
            "(eq19, lk-nonlinear).",
            correct=(r"\dot v \le -2\lambda\Big(v - \frac{\tilde\theta^2}{2r}\Big) + \alpha "
                     r"\le -2\lambda v + \alpha + \frac{\lambda(\theta_{\max}-\theta_{\min})^2}"
                     r"{r}\ \ \text{if}\ \hat\theta(0) \in [\theta_{\min}, \theta_{\max}]"))
    return Check("eq18-theta-tilde", ["11", "13", "16", "18"], text, "holds-if", "lam > 0",
                 f"V̇ has the θ̃² coefficient {sp.sstr(coefficient)}")


def check_eq16_varying_theta() -> Check:
    """(b) Eq. 3 lets θ vary with the load; Eqs. 8 and 16 assume θ̇ = 0."""
    p = paper()
    theta_dot = sp.Symbol("thetadot", real=True)
    # With θ(t): V = ½e1² + ½e2² + ½θJ² + θ̃²/(2r) gains ∂V/∂θ·θ̇ (its explicit θ), θ̃ =
    # θ̂ − θ gains −θ̇ in its rate, and e2 of Eq. 6 (θ∫u) gains ∂e2/∂θ·θ̇ = ∫u·θ̇ in ė2.
    e2_in_theta = sp.diff(bs.error_e2(True, wb.theta), wb.theta).xreplace({law_inputs.I: J})
    extra = sp.factor(theta_dot * (sp.diff(p["V"], wb.theta) + sp.diff(p["V"], E2) * e2_in_theta
                                   - sp.diff(p["V"], THETA_TILDE)))
    text = (r"\dot\theta = 0\ \text{(implicit in Eqs. 8, 10, 16; Eq. 3 lets}\ \theta = 1/m_s"
            r"\ \text{vary)}")
    return Check(
        "eq16-varying-theta", ["3", "8", "10", "16"], text, "holds-if", "Eq(thetadot, 0)",
        f"Eq. 16 follows for a constant θ only. With θ = θ(t) (a load that changes), V̇ gains "
        f"{sp.sstr(extra)} (thetadot = θ̇, J = ∫u, thetatilde = θ̃; sympy: ∂V/∂θ·θ̇, e2·"
        "(∂e2/∂θ)·θ̇ from e2 = … + θ∫u, and θ̃·(−θ̇)/r from θ̃̇ = θ̂̇ − θ̇): sign-indefinite "
        "and linear in θ̇. A proof for a varying load needs |θ̇| bounded and these terms "
        "carried into Eq. 18 (with θ̃ bounded by the projection, −θ̃θ̇/r is at most "
        "(θ_max − θ_min)|θ̇|/r: another constant in α, not a decay).",
        correct=sp.latex(sp.Eq(sp.Symbol(r"\dot v"), sp.Symbol(r"\dot v|_{\dot\theta=0}")
                               + extra)))


def check_eq12_reference() -> Check:
    """(c) bounding u needs ẋ1r and ẍ1r bounded; the paper assumes |x1r| <= ε0 only."""
    law = bs.control_law()
    rates = {name: sp.simplify(sp.diff(law, symbol))
             for name, symbol in (("ẋ1r", law_inputs.x1r_dot), ("ẍ1r", law_inputs.x1r_ddot))}
    text = r"|x_{1r}| \le \varepsilon_0\ \Rightarrow\ u\ \text{bounded on}\ A"
    if all(r != 0 for r in rates.values()):
        return Check(
            "eq12-reference", ["12", "14"], text, "not-established", None,
            "u of Eq. 12 is affine in the reference's derivatives: "
            + ", ".join(f"∂u/∂{k} = {sp.sstr(v)}" for k, v in rates.items())
            + " (sympy, on the model's law). A bound of u on A — hence of α — needs "
            "sup|ẋ1r| and sup|ẍ1r| besides |x1r| <= ε0, and a reference twice "
            "differentiable; the paper states only the first.")
    return Check("eq12-reference", ["12", "14"], text, "holds", None,
                 "u does not depend on the reference's derivatives")


def check_eq14_invariance() -> Check:
    """(d) bounding α on A presumes A forward-invariant, which Eqs. 18-19 were to prove."""
    zeta = sp.Symbol("zeta", positive=True)
    boundary_j = sp.sqrt(2 * zeta / wb.theta)  # ½θJ² = ζ: a point of ∂A
    point = {E1: 0, E2: 0, THETA_TILDE: 0, J: boundary_j}
    rate = sp.factor(v_dot().subs(point))
    text = (r"\alpha = \sup_A \tfrac14[u(t)-u(t-\tau)]^2\ \text{with}\ A = \{v \le \zeta\}"
            r"\ \text{invariant}")
    return Check(
        "eq14-invariance", ["14", "16", "18", "19"], text, "not-established", None,
        f"α is a supremum over A, so it bounds Δu along a trajectory only while the "
        f"trajectory stays in A. On ∂A, at e1 = e2 = θ̃ = 0 and ∫u = √(2ζ/θ), the exact "
        f"v̇ (eq16-identity) is {sp.sstr(rate)}: positive whenever Δu > 0, so the "
        "trajectory leaves A unless Δu is already bounded there. A is forward-invariant "
        "only if v̇ <= 0 on ∂A, which is Eq. 18-19's conclusion: the argument is circular "
        "(bound α by assuming invariance, prove invariance from the bound).")


def check_eq19_conclusion() -> Check:
    """(f) Eq. 19 even if it held: ultimate boundedness of (e1, e2, ∫u, θ̃) only."""
    p = paper()
    lam = sp.Symbol("lam", positive=True)
    ultimate = sp.limit(p["19"].subs(LAM, lam), t, sp.oo)
    unseen = {wb.z_u, wb.zdot_u} - p["V"].free_symbols
    text = r"\text{Eq. 19}\ \Rightarrow\ z_s \to 0\ (\text{Eq. 4c}),\ \text{all states bounded}"
    return Check(
        "eq19-conclusion", ["4", "13", "19"], text, "not-established", None,
        f"with λ > 0 Eq. 19's bound tends to {sp.sstr(ultimate)} (sympy), positive when "
        "α > 0: v is ultimately bounded, not → 0, so e1 = z_s − x1r is only bounded, "
        "|e1| <= √(α/λ), and z_s → 0 (Eq. 4c) does not follow unless α = 0 (no delay "
        f"effect at all). V contains none of {sorted(map(str, unseen))}: Eq. 19 says "
        "nothing of the unsprung mass (eq14-zero-dynamics).")


def checks() -> list[Check]:
    """Every check of this group (and those of :mod:`workbench.derivations.delay_stability`)."""
    from workbench.derivations import delay_stability
    return [check_eq13(), check_eq14_alpha(), check_eq15a(), check_eq15b(),
            check_eq16_identity(), check_eq16_implementable(), check_eq16_bound(),
            check_eq17(), check_eq18(), check_eq18_from_bound(), check_eq19_solution(),
            check_eq19(), *delay_stability.checks(paper()["16-identity"], DELTA_U),
            check_eq18_theta_tilde(), check_eq16_varying_theta(), check_eq12_reference(),
            check_eq14_invariance(), check_eq19_conclusion()]


if __name__ == "__main__":
    main(checks())


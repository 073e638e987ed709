"""Every verdict of the symbolic verification, and every checker on a wrong variant."""

import json

import numpy as np
import pytest
import sympy as sp

from workbench import derivations
from workbench.cli import main
from workbench.controllers import backstepping as bs
from workbench.derivations import control_adaptation as ca
from workbench.derivations import error_dynamics as ed
from workbench.derivations import lyapunov as ly
from workbench.derivations import model as dm
from workbench.derivations.checks import Check, semidefinite_verdict
from workbench.derivations.trajectory import DELTA_U, E1, E2, FU, TAU, THETA_TILDE, J, t, u_t
from workbench.models import quarter_car as wb

EXPECTED = {
    "eq2": "holds", "eq1a-transcription": "fails", "eq8-leibniz": "holds", "eq7": "holds",
    "eq8": "holds", "eq6-implementable": "not-established", "eq9": "holds", "eq12": "holds",
    "eq11": "holds", "eq13": "holds", "eq14-alpha": "not-established",
    "eq15a": "holds", "eq15b": "holds", "eq16-identity": "holds",
    "eq16-implementable": "not-established", "eq16-bound": "holds-if", "eq17": "fails",
    "eq18": "holds-if", "eq18-from-bound": "holds-if", "eq19-solution": "holds-if",
    "eq19": "not-established",
    # issue 14: the certificate and the audit's hypotheses
    "lk-linearised": "holds-if", "lk-linearised-nocomp": "holds-if", "lk-nonlinear": "fails",
    "eq14-zero-dynamics": "not-established", "eq18-theta-tilde": "fails",
    "eq16-varying-theta": "holds-if", "eq12-reference": "not-established",
    "eq14-invariance": "not-established", "eq19-conclusion": "not-established",
}
REQUIRED = {"eq2", "eq7", "eq8", "eq11", "eq12", "eq15a", "eq15b", "eq16-identity",
            "eq16-bound", "eq17", "eq18", "eq19"}


@pytest.fixture(scope="module")
def document():
    return derivations.run()


def test_every_verdict(document):
    got = {c["id"]: c["verdict"] for c in document["checks"]}
    assert got == EXPECTED
    assert REQUIRED <= got.keys()


def test_conditions_are_exact_and_parsable(document):
    by_id = {c["id"]: c for c in document["checks"]}
    theta, theta_max = sp.Symbol("theta"), sp.Symbol("theta_max")
    assert sp.sympify(by_id["eq16-bound"]["condition"]) == (theta <= sp.Rational(7, 4))
    k1 = sp.Symbol("k1")
    assert sp.sympify(by_id["eq18"]["condition"]) == (k1 >= sp.Rational(1, 4) - 2 * theta_max)
    assert sp.sympify(by_id["eq18-from-bound"]["condition"]) == (theta_max >= 1)
    for c in document["checks"]:
        assert (c["condition"] is not None) == (c["verdict"] == "holds-if")


def test_eq16_bound_condition_is_sharp():
    # The quadratic form rhs − lhs of Eq. 16: PSD just below θ = 7/4, indefinite above.
    form = ly.paper()["16-bound"] - ly.paper()["16-identity"]
    from workbench.derivations.checks import quadratic_form_matrix
    m = quadratic_form_matrix(form, [E1, E2, J, DELTA_U])
    for value, sign in ((1.74, 1), (1.76, -1)):
        smallest = np.linalg.eigvalsh(np.array(m.subs(wb.theta, value), dtype=float))[0]
        assert np.sign(smallest) == sign or (sign == 1 and smallest > -1e-12)


def test_eq18_condition_is_sharp_numerically():
    # −2λv + α − v̇ with the paper's λ = −2θ_max: PSD for all θ <= θ_max iff
    # k1 + 2θ_max >= 1/4. Check the smallest eigenvalue either side, at θ = θ_max.
    from workbench.derivations.checks import quadratic_form_matrix
    p = ly.paper()
    form = (-2 * (-2 * bs.theta_max) * p["V"] + p["alpha"] - p["16-identity"])
    m = quadratic_form_matrix(form, [E1, E2, J, THETA_TILDE, DELTA_U])
    r = next(s for s in m.free_symbols if s.name == "r")
    for k1, sign in ((0.25 - 2 * 0.01 + 0.02, 1), (0.25 - 2 * 0.01 - 0.02, -1)):
        values = {bs.k1: k1, bs.k2: 5.0, bs.theta_max: 0.01, wb.theta: 0.01, r: 1e-5}
        smallest = np.linalg.eigvalsh(np.array(m.subs(values), dtype=float))[0]
        assert np.sign(smallest) == sign, (k1, smallest)


def test_json_command(capsys):
    assert main(["derive", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["seconds"] > 0 and len(data["checks"]) == len(EXPECTED)
    for c in data["checks"]:
        assert set(c) >= {"id", "equations", "claim", "verdict", "condition", "detail"}
    assert main(["derive"]) == 0
    out = capsys.readouterr().out
    assert "eq18" in out and "not-established" in out


# --- each checker can answer "fails" (or changes its answer) on a wrong variant ----------

def _flip(expr, old, new):
    return expr.xreplace({old: new})


def test_eq2_wrong_plant():
    wrong = wb.plant_rhs().copy()
    wrong[1] = _flip(wrong[1], wb.u_delayed, -wb.u_delayed)
    assert dm.check_eq2(wrong).verdict == "fails"


def test_eq7_wrong_sign():
    wrong = ed.paper_eq7() + 2 * wb.theta * ed.compensation_integral()
    assert ed.check_eq7(wrong).verdict == "fails"


def test_eq8_wrong_sign():
    middle, final = ed.paper_eq8()
    assert ed.check_eq8((middle, final - 2 * wb.theta * u_t(t))).verdict == "fails"
    assert ed.check_eq8((middle + wb.theta * u_t(t - TAU), final)).verdict == "fails"


def test_eq9_and_eq12_wrong_sign():
    assert ca.check_eq9(-bs.k1 * E1 - E2 - wb.theta * J).verdict == "fails"
    assert ca.check_eq12(-bs.k2 * E2 + E1 - THETA_TILDE * FU).verdict == "fails"


def test_semidefinite_verdict_refuses_unsigned_parameter():
    x, y, a = sp.symbols("x y a")
    with pytest.raises(ValueError, match="must be declared positive"):
        semidefinite_verdict((a**2 - 1) * x**2 + y**2, [x, y], a)


def test_eq11_wrong_law():
    assert ca.check_eq11(-bs.r * E2 * FU).verdict == "fails"
    assert ca.check_eq11(2 * bs.r * E2 * FU).verdict == "fails"


def test_eq15_wrong_coefficient():
    assert ly.check_eq15a((E1 * J, E1**2 + J**2 / 8)).verdict == "fails"
    assert ly.check_eq15b((DELTA_U * J, J**2 / 2 + DELTA_U**2 / 4)).verdict == "fails"


def test_eq13_wrong_sign():
    v = ly.paper()["V"] - E2**2
    assert ly.check_eq13(v).verdict == "fails"


def test_eq16_identity_and_bound_wrong_sign():
    wrong = ly.paper()["16-identity"] + 2 * bs.k1 * E1**2
    assert ly.check_eq16_identity(wrong).verdict == "fails"
    bound = ly.paper()["16-bound"] - 2 * wb.theta * E1**2   # −(k1 + θ) e1²
    assert ly.check_eq16_bound(bound).verdict == "fails"


def test_eq17_eq18_on_corrected_lambda():
    good = sp.Min(bs.k1 - bs.theta_max, bs.k2, -2)
    assert ly.check_eq18_from_bound(good).verdict == "holds"
    assert ly.check_eq18_from_bound(bs.k2 + 1).verdict == "fails"
    assert ly.check_eq18(bs.k2 + 1).verdict == "fails"      # e2² coefficient k2 − λ < 0
    assert ly.check_eq18(-bs.k2 - bs.k1 - 1).verdict in ("holds", "holds-if")
    assert ly.check_eq17(sp.Min(bs.k1, bs.k2)).verdict == "holds-if"


def test_eq19_wrong_solution_and_positive_rate():
    lam, v0, alpha = ly.LAM, sp.Symbol("v0", real=True), sp.Symbol("alpha", real=True)
    wrong = alpha / (2 * lam) + (v0 - alpha / (2 * lam)) * sp.exp(2 * lam * t)
    assert ly.check_eq19_solution(wrong).verdict == "fails"
    assert ly.check_eq19(sp.Integer(2)).verdict == "holds-if"
    assert ly.check_eq19().verdict == "not-established"


def test_implementable_terms_vanish_for_the_oracle():
    # With θ̂ ≡ θ (θ̃ = 0, no adaptation) the extra terms of ė2 and V̇ vanish.
    extra = ed.implementable_extra_terms()
    from workbench.derivations.trajectory import theta_hat_t
    assert sp.simplify(extra.subs(theta_hat_t(t), wb.theta).doit()) == 0
    vdot_extra = ly.v_dot(estimate=True) - ly.paper()["16-identity"]
    no_adaptation = {THETA_TILDE: 0, **{s: 0 for s in vdot_extra.free_symbols if s.name == "r"}}
    assert sp.expand(vdot_extra.subs(no_adaptation)) == 0


def test_semidefinite_verdict_units():
    x, y = sp.symbols("x y")
    p = sp.Symbol("p", positive=True)
    assert semidefinite_verdict((x - y) ** 2, [x, y])[0] == "holds"
    assert semidefinite_verdict(x**2 - y**2, [x, y])[0] == "fails"
    verdict, condition, _ = semidefinite_verdict(x**2 + p * x * y + y**2, [x, y], p)
    assert verdict == "holds-if" and sp.sympify(condition) == (sp.Symbol("p") <= 2)


def test_check_validates_itself():
    with pytest.raises(ValueError, match="verdict must be one of"):
        Check("x", ["1"], "", "maybe", None, "")
    with pytest.raises(ValueError, match="condition is given exactly"):
        Check("x", ["1"], "", "holds-if", None, "")


# --- issue 14: the Lyapunov-Krasovskii verdicts and the audit's hypotheses -----------------

def test_lk_linearised_bounds_are_certified_and_below_the_exact_margins(document):
    from workbench.closed_loop import ClosedLoop
    from workbench.lti.linear_loop import linearize
    from workbench.lti.margins import delay_margin
    by_id = {c["id"]: c for c in document["checks"]}
    tau = sp.Symbol("tau")
    for cid, name in (("lk-linearised", "adaptive"), ("lk-linearised-nocomp",
                                                     "adaptive-nocomp")):
        condition = sp.sympify(by_id[cid]["condition"])
        assert condition.lhs == tau  # tau <= b
        bound = float(condition.rhs)
        exact = delay_margin(linearize(ClosedLoop.build(name))).delay_margin
        assert 0.9 * exact <= bound <= exact
        assert condition.subs(tau, 0.01)  # the paper's delay is covered


def test_lk_nonlinear_changes_its_answer_without_the_delay_term():
    from workbench.derivations import delay_stability as ds
    assert ds.check_lk_nonlinear(ly.paper()["16-identity"], DELTA_U).verdict == "fails"
    # Without θΔuJ (a loop whose V̇ had no u in it) the (J, u) minor is no longer negative.
    undelayed = -bs.k1 * E1**2 - bs.k2 * E2**2 - wb.theta * E1 * J
    assert ds.check_lk_nonlinear(undelayed, DELTA_U).verdict == "not-established"


def test_varying_theta_terms_by_direct_differentiation():
    # Independently: θ(t), J(t), e2 = p(t) + θ(t)J(t) and V = ½e2² + ½θJ² + (θ̂ − θ)²/(2r);
    # the terms of dV/dt in θ̇.
    th, jt, pt, thh = (sp.Function(n)(t) for n in ("th", "Jt", "pt", "thh"))
    r = sp.Symbol("r", positive=True)
    e2 = pt + th * jt
    v = e2**2 / 2 + th * jt**2 / 2 + (thh - th) ** 2 / (2 * r)
    theta_dot = sp.Symbol("thetadot")
    coefficient = sp.expand(sp.diff(v, t).subs(sp.Derivative(th, t), theta_dot)).coeff(
        theta_dot)
    expected = e2 * jt + jt**2 / 2 - (thh - th) / r
    assert sp.simplify(coefficient - expected) == 0
    check = ly.check_eq16_varying_theta()
    extra = sp.sympify(check.detail.split("V̇ gains ")[1].split(" (thetadot")[0])
    # The same polynomial (compared by symbol names at a point: the parsed text's symbols
    # carry no assumptions).
    point = {"thetadot": 0.7, "J": 1.3, "e2": -0.4, "thetatilde": 2e-4, "r": 1e-5}
    theirs = 0.7 * (-0.4 * 1.3 + 1.3**2 / 2 - 2e-4 / 1e-5)
    mine = float(extra.subs({sym: point[sym.name] for sym in extra.free_symbols}))
    assert mine == pytest.approx(theirs, rel=1e-12)


def test_zero_dynamics_linear_part_by_hand():
    from workbench.derivations import delay_stability as ds
    from workbench.models.quarter_car_declaration import QuarterCarParameters
    car = QuarterCarParameters()
    zd = ds.zero_dynamics()
    np.testing.assert_allclose(zd["a"], [[0, 1], [-(car.k_s + car.k_u) / car.m_u,
                                                 -(car.c_s + car.c_u) / car.m_u]])
    np.testing.assert_allclose(zd["ad"], [[0, 0], [car.k_s / car.m_u, car.c_s / car.m_u]])
    assert zd["crossings"]["reason"] == "no crossing"


def test_audit_verdicts_can_change():
    # eq12-reference: the partial derivatives it quotes are the law's.
    from workbench.controllers import controller as law_inputs
    law = bs.control_law()
    assert sp.simplify(sp.diff(law, law_inputs.x1r_ddot) - 1 / bs.theta_hat) == 0
    assert "1/theta_hat" in ly.check_eq12_reference().detail
    # eq18-theta-tilde: with an added −θ̃² term in V̇ the direction would decay.
    assert ly.check_eq18_theta_tilde().verdict == "fails"
    damped = ly.v_dot() - THETA_TILDE**2
    assert ly.check_eq18_theta_tilde(damped).verdict == "holds-if"
    assert "θ̃² <= (θ_max − θ_min)²" in ly.check_eq18_theta_tilde().detail
    assert "alpha/(2*lam)" in ly.check_eq19_conclusion().detail



def test_no_verdict_text_holds_control_characters(document):
    # LaTeX written through an interpreted string turns \alpha, \text, \frac, \varepsilon
    # into BEL, TAB, FF, VT + the rest (this happened): no text may hold one.
    import re
    control = re.compile(r"[\x00-\x1f\x7f]")
    for c in document["checks"]:
        for key in ("claim", "detail", "correct", "condition"):
            value = c.get(key)
            assert value is None or not control.search(value), (c["id"], key, value)


def test_eq18_theta_tilde_uses_alpha_as_the_constant_it_is():
    # α of Eq. 14 is a supremum over A (> 0): at e1 = e2 = ∫u = Δu = 0 Eq. 18 reads
    # 0 <= −λθ̃²/r + α, which fails exactly when θ̃² > rα/λ (by hand).
    detail = ly.check_eq18_theta_tilde().detail
    assert "θ̃² > alpha*r/lam" in detail
    assert "v̇ = α = 0" not in detail


def test_lk_nonlinear_states_the_tightness_step_and_its_scope():
    from workbench.derivations import delay_stability as ds
    detail = ds.check_lk_nonlinear(ly.paper()["16-identity"], DELTA_U).detail
    assert "∫u² → J²/τ" in detail and "sup V̇_LK" in detail
    assert "Only this family" in detail
    assert "no functional over (e1, e2, ∫u, θ̃)" not in detail
    # The tightness step by hand: u ≡ J/τ on [δ, τ − δ], linear end pieces to u(t − τ)
    # and u(t) (the constant adjusted for ∫u = J): ∫u² − J²/τ → 0 as δ → 0.
    tau_, j_, u0, u1, d = 0.7, 1.3, -2.0, 3.0, 1e-4
    grid = np.linspace(0, tau_, 2_000_001)
    c = (j_ - d * (u0 + u1) / 2) / (tau_ - d)  # ∫ of the end pieces ≈ d(u0 + c)/2 + …
    u = np.full_like(grid, c)
    left, right = grid < d, grid > tau_ - d
    u[left] = u0 + (c - u0) * grid[left] / d
    u[right] = c + (u1 - c) * (grid[right] - (tau_ - d)) / d
    assert np.trapezoid(u, grid) == pytest.approx(j_, rel=1e-3)
    assert np.trapezoid(u**2, grid) == pytest.approx(j_**2 / tau_, rel=1e-3)

"""Every verdict of the symbolic verification, and every checker on a wrong variant."""

import json

import numpy as np
import pytest
import sympy as sp

import derivations
from derivations import control_adaptation as ca
from derivations import error_dynamics as ed
from derivations import lyapunov as ly
from derivations import model as dm
from derivations.checks import Check, semidefinite_verdict
from derivations.trajectory import DELTA_U, E1, E2, FU, TAU, THETA_TILDE, J, t, u_t
from workbench.cli import main
from workbench.controllers import backstepping as bs
from workbench.models import quarter_car as wb

EXPECTED = {
    "eq2": "holds", "eq1a-transcription": "fails", "eq8-leibniz": "holds", "eq7": "holds",
    "eq8": "holds", "eq6-implementable": "not-established", "eq9": "holds", "eq12": "holds",
    "eq11": "holds", "eq13": "holds", "eq14-alpha": "not-established",
    "eq15a": "holds", "eq15b": "holds", "eq16-identity": "holds",
    "eq16-implementable": "not-established", "eq16-bound": "holds-if", "eq17": "fails",
    "eq18": "holds-if", "eq18-from-bound": "holds-if", "eq19-solution": "holds-if",
    "eq19": "not-established",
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
    from derivations.checks import quadratic_form_matrix
    m = quadratic_form_matrix(form, [E1, E2, J, DELTA_U])
    for value, sign in ((1.74, 1), (1.76, -1)):
        smallest = np.linalg.eigvalsh(np.array(m.subs(wb.theta, value), dtype=float))[0]
        assert np.sign(smallest) == sign or (sign == 1 and smallest > -1e-12)


def test_eq18_condition_is_sharp_numerically():
    # −2λv + α − v̇ with the paper's λ = −2θ_max: PSD for all θ <= θ_max iff
    # k1 + 2θ_max >= 1/4. Check the smallest eigenvalue either side, at θ = θ_max.
    from derivations.checks import quadratic_form_matrix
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
    from derivations.trajectory import theta_hat_t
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

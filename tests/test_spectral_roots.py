"""Characteristic roots by spectral discretisation: closed forms, other methods, the s = 0 mode."""

import dataclasses
import itertools
import json
from dataclasses import replace

import numpy as np
import pytest
from scipy import linalg
from scipy.special import lambertw

from workbench.cli import main
from workbench.closed_loop import ClosedLoop
from workbench.lti.linear_loop import LinearLoop, linearize
from workbench.lti.margins import delay_margin
from workbench.lti.spectral_roots import (
    DelayEquation,
    axis_crossings,
    characteristic_roots,
    collocation_matrix,
    delay_equation,
    delay_margin_from_roots,
    spectral_abscissa,
)

#: The classic benchmark (e.g. Seuret & Gouaisbaut 2015): exact delay margin 6.17258.
BENCH_A = np.array([[-2.0, 0.0], [0.0, -0.9]])
BENCH_AD = np.array([[-1.0, 0.0], [-1.0, -1.0]])
CONTROLLERS = ("adaptive", "adaptive-nocomp", "skyhook", "lqr")


@pytest.fixture(scope="module")
def loops():
    return {name: linearize(ClosedLoop.build(name)) for name in CONTROLLERS}


def _complex(roots):
    return np.array([complex(re, im) for re, im in roots])


def test_scalar_equation_against_lambert_w():
    # ẋ = a x + b x(t − τ): s = a + W_k(bτ e^{−aτ})/τ, every branch k (closed form).
    a, b, tau = -1.0, -2.0, 0.7
    result = characteristic_roots(DelayEquation([[a]], [[b]]), tau, count=6)
    exact = np.array([a + lambertw(b * tau * np.exp(-a * tau), k) / tau for k in range(-6, 7)])
    exact = exact[np.argsort(-exact.real, kind="stable")][:6]
    found = _complex(result.roots)
    assert len(found) == 6
    for s in exact:
        assert np.min(np.abs(found - s)) < 1e-10 * (1 + abs(s))
    assert result.argument_principle["agrees"]
    assert result.argument_principle["counted"] == 6
    assert result.residual < 1e-14


def test_degree_grows_until_the_count_agrees():
    # Many roots of a long delay: degree 24 resolves too few, the argument principle says so.
    a, b, tau = -1.0, -2.0, 6.0
    result = characteristic_roots(DelayEquation([[a]], [[b]]), tau, count=30, degree=8)
    assert result.degree > 8
    assert result.argument_principle["agrees"]
    exact = np.array([a + lambertw(b * tau * np.exp(-a * tau), k) / tau
                      for k in range(-20, 21)])
    for s in _complex(result.roots):
        assert np.min(np.abs(exact - s)) < 1e-9 * (1 + abs(s))


def test_benchmark_margin_from_roots_and_crossings():
    exact = axis_crossings(BENCH_A, BENCH_AD)
    assert exact["delay_margin"] == pytest.approx(6.17258, abs=5e-6)  # published value
    assert exact["crossing_frequency"] == pytest.approx(0.43589, abs=1e-5)
    from_roots = delay_margin_from_roots(DelayEquation(BENCH_A, BENCH_AD), 10.0, points=40)
    assert from_roots["delay_margin"] == pytest.approx(exact["delay_margin"], rel=1e-9)
    equation = DelayEquation(BENCH_A, BENCH_AD)
    below = spectral_abscissa(equation, 0.99 * exact["delay_margin"])
    above = spectral_abscissa(equation, 1.01 * exact["delay_margin"])
    assert below < 0 < above


def test_crossings_of_loops_agree_with_the_rank_one_method(loops):
    for name in ("adaptive-nocomp", "skyhook", "lqr"):
        equation = delay_equation(loops[name])
        general = axis_crossings(equation.a, equation.ad)["delay_margin"]
        assert general == pytest.approx(delay_margin(loops[name]).delay_margin, rel=1e-9)


def test_abscissa_agrees_with_pade_poles(loops):
    # An independent method: the Padé (order 16) state space of linear_loop, whose
    # rightmost poles at τ = 10 ms are exact far below 1e-6.
    for name, loop in loops.items():
        result = characteristic_roots(loop, 0.01)
        pade = np.max(loop.poles(16).real)
        assert result.spectral_abscissa == pytest.approx(pade, abs=1e-6), name
        assert result.argument_principle["agrees"], name
        assert result.characteristic_residual < 1e-10, name
    # Along τ, where the rightmost root changes branch (a root Newton once dropped at
    # τ = 0.03 s made the compensated loop's abscissa jump to the next one).
    taus = np.linspace(0.002, 0.2, 34)
    for name in ("adaptive", "skyhook"):
        ours = [spectral_abscissa(loops[name], float(t)) for t in taus]
        pade = [np.max(replace(loops[name], tau=float(t)).poles(16).real) for t in taus]
        np.testing.assert_allclose(ours, pade, atol=1e-8, err_msg=name)


def test_independent_collocation_agrees(loops):
    # A second discretisation typed here: Legendre–Gauss–Lobatto points and a Lagrange
    # differentiation matrix (barycentric), no Newton — the raw rightmost eigenvalue.
    def lgl_abscissa(a, ad, tau, m):
        from numpy.polynomial import legendre
        inner = legendre.Legendre.basis(m).deriv().roots()
        x = np.concatenate([[1.0], np.sort(inner)[::-1], [-1.0]])
        w = np.array([1 / np.prod(x[j] - np.delete(x, j)) for j in range(m + 1)])
        d = (w[None, :] / w[:, None]) / (x[:, None] - x[None, :] + np.eye(m + 1))
        np.fill_diagonal(d, 0.0)
        np.fill_diagonal(d, -d.sum(axis=1))
        n = a.shape[0]
        big = np.kron(2 / tau * d, np.eye(n))
        big[:n, :] = 0
        big[:n, :n], big[:n, -n:] = a, ad
        values = np.linalg.eigvals(big)
        # Only the modes the degree resolves (|s|τ well below m; this scheme also has
        # spurious high-frequency eigenvalues near the axis), and not the s = 0 mode.
        resolved = (np.abs(values) > 1e-6) & (np.abs(values) * tau < m / 4)
        return np.max(values[resolved].real)
    for name in ("adaptive", "adaptive-nocomp"):
        equation = delay_equation(loops[name])
        ours = characteristic_roots(loops[name], 0.01).spectral_abscissa
        theirs = lgl_abscissa(equation.a, equation.ad, 0.01, 20)
        assert abs(ours - theirs) < 1e-3, name  # the acceptance criterion's 1e-3


def test_the_window_integral_brings_a_spurious_root_at_zero(loops):
    loop = loops["adaptive"]
    equation = delay_equation(loop)
    assert equation.n == loop.n + 1 and equation.invariant is not None
    for tau in (0.005, 0.01, 0.1):
        # det Δ(0) = 0 for every τ (the w row of A + A_d vanishes) …
        assert abs(np.linalg.det(equation.delta(0.0, tau)[0])) < 1e-9 * np.linalg.norm(
            equation.a + equation.ad) ** equation.n
        # … but F(0) = 1 − G(0) − k_I τ does not: no root of the loop.
        f0 = loop.characteristic(0.0, tau)[0]
        assert f0 == pytest.approx(1 - loop.open_loop(0.0)[0] - loop.k_i * tau)
        assert abs(f0) > 0.1
    # det Δ(s) = s·det(sI − A)·F(s) (the module docstring's identity).
    for s in (1 + 2j, -3 + 40j, 0.5):
        lhs = np.linalg.det(equation.delta(s, 0.05)[0])
        rhs = s * np.linalg.det(s * np.eye(loop.n) - loop.a) * loop.characteristic(s, 0.05)[0]
        assert lhs == pytest.approx(rhs, rel=1e-9)
    result = characteristic_roots(loop, 0.01)
    assert len(result.spurious) == 1 and "conserves" in result.spurious[0]["reason"]
    assert all(abs(complex(*r)) > 1e-3 for r in result.roots)
    # The argument principle counted the zero of det Δ at 0 and it was accounted for.
    assert result.argument_principle["agrees"]
    # Without the window there is nothing to exclude.
    assert characteristic_roots(loops["adaptive-nocomp"], 0.01).spurious == []


#: The record's keys, in their order (the JSON's of ``workbench roots``).
ROOTS_KEYS = ["roots", "spectral_abscissa", "stable", "verified", "reason", "tau", "degree",
              "spurious", "residual", "characteristic_residual", "argument_principle"]


def test_the_result_is_a_frozen_record_not_a_dict(loops):
    result = characteristic_roots(loops["adaptive"], 0.01, count=4)
    assert dataclasses.is_dataclass(result) and not isinstance(result, dict)
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.stable = False
    record = result.to_dict()
    assert list(record) == ROOTS_KEYS
    assert record == {key: getattr(result, key) for key in ROOTS_KEYS}
    assert json.loads(json.dumps(record, allow_nan=False)) == record
    record["roots"].clear()  # a copy: the result stays what it was
    assert len(result.roots) >= 4
    again = characteristic_roots(loops["adaptive"], 0.01, count=4)
    assert result == again and hash(result) == hash(again)  # equal by value, and hashable


def test_zero_is_kept_where_a_real_root_crosses_it():
    # A hand-made loop with F(0, τ₀) = 0 at τ₀ = (1 − G(0))/k_I = 0.5: ẋ = −x + u(t − τ),
    # u = −x + 4∫u, G(0) = −1. There s = 0 is a root of the loop as well as the spurious one.
    base = ClosedLoop.build("skyhook")
    loop = LinearLoop(base, 0.5, a=[[-1.0]], b=[1.0], e_q=[0.0], e_qd=[0.0], k=[-1.0],
                      k_i=4.0, c=[[1.0]], d_u=[0.0], d_q=[0.0], d_qd=[0.0], outputs=("x",))
    assert loop.characteristic(0.0, 0.5)[0] == 0
    result = characteristic_roots(loop, 0.5, count=3)
    assert any(r == [0.0, 0.0] for r in result.roots)
    assert result.spectral_abscissa >= 0 and not result.stable
    assert "also a (simple) root" in result.spurious[0]["reason"]
    assert result.argument_principle["agrees"]  # det Δ has a double zero there
    crossings = delay_margin(loop).crossings
    assert any(c["omega"] == 0 and c["tau"] == pytest.approx(0.5) for c in crossings)


def test_margins_from_roots_agree_with_the_crossing_method(loops):
    eps = np.finfo(float).eps
    for name, loop in loops.items():
        exact = delay_margin(loop).delay_margin
        found = delay_margin_from_roots(loop, 0.3, points=30)["delay_margin"]
        # Brent's guarantee (xtol 1e-13 s + rtol 4ε·τ of the computed abscissa's sign
        # change), twice: the bracket's width, not its midpoint. What the README claims.
        # The abscissa's own rounding near the axis (~ε·‖A‖ over dσ/dτ ~ 10 1/s², i.e.
        # ~1e-16 s) and the crossing method's (~3e-13 relative, test_lti_plugins) are
        # far below it. (rel=1e-12 was tighter than Brent on the 35 ms skyhook margin.)
        assert abs(found - exact) <= 2 * (1e-13 + 4 * eps * exact), name


def test_collocation_matrix_structure():
    m = collocation_matrix(BENCH_A, BENCH_AD, 2.0, 4)
    assert m.shape == (10, 10)
    np.testing.assert_array_equal(m[:2, :2], BENCH_A)
    np.testing.assert_array_equal(m[:2, -2:], BENCH_AD)
    # Rows of a derivative annihilate constants.
    np.testing.assert_allclose(m[2:] @ np.tile([1.0, 2.0], 5), 0, atol=1e-12)


def test_bad_input():
    with pytest.raises(ValueError, match="square"):
        DelayEquation([[1.0, 2.0]], [[1.0, 2.0]])
    with pytest.raises(ValueError, match="finite"):
        DelayEquation([[np.nan]], [[1.0]])
    with pytest.raises(ValueError, match="invariant"):
        DelayEquation([[1.0]], [[1.0]], invariant=([1.0], [2.0]))
    equation = DelayEquation(BENCH_A, BENCH_AD)
    for tau in (0.0, -1.0, np.inf, 1e4):
        with pytest.raises(ValueError, match="tau"):
            characteristic_roots(equation, tau)
    with pytest.raises(ValueError, match="count"):
        characteristic_roots(equation, 1.0, count=0)


def test_unstable_without_delay_crossings():
    result = axis_crossings([[1.0]], [[-0.5]])
    assert result["delay_margin"] is None and result["reason"] == "unstable without delay"
    # |A_d| < −A: stable for every delay, no crossing.
    assert axis_crossings([[-2.0]], [[1.0]])["reason"] == "no crossing"


def test_roots_command(capsys, loops):
    assert main(["roots", "--controller", "adaptive-nocomp", "--tau", "0.01", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {"roots", "spectral_abscissa", "tau", "spurious", "argument_principle"} <= doc.keys()
    assert doc["tau"] == 0.01 and doc["spurious"] == []
    pade = np.max(replace(loops["adaptive-nocomp"], tau=0.01).poles(16).real)
    assert doc["spectral_abscissa"] == pytest.approx(pade, abs=1e-6)
    assert doc["spectral_abscissa"] == pytest.approx(max(r[0] for r in doc["roots"]))
    assert main(["roots", "--controller", "adaptive", "--tau", "0.01", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["spurious"]) == 1 and doc["stable"]
    # The document begins with the engine's record, its keys in their order.
    record = characteristic_roots(loops["adaptive"], 0.01).to_dict()
    assert list(doc)[:len(record)] == list(record) == ROOTS_KEYS
    assert {key: doc[key] for key in record} == record
    assert main(["roots", "--controller", "adaptive"]) == 0
    out = capsys.readouterr().out
    assert "spectral abscissa" in out and "spurious" in out and "agrees" in out


def test_roots_command_bad_input(capsys):
    assert main(["roots", "--tau", "0"]) == 2
    assert "tau" in capsys.readouterr().err
    assert main(["roots", "--count", "0"]) == 2
    assert "count" in capsys.readouterr().err
    assert main(["roots", "--controller", "lqr-predictor"]) == 2
    assert "lqr-predictor" in capsys.readouterr().err


def _independent_count(loop, tau, sigma, top=200.0, right=200.0, step=0.004):
    """Zeros right of Re s = σ of s·det(sI − A)·F(s) (an entire function built from the
    loop's polynomials, not from det Δ), by a fine uniform argument-principle contour."""
    p = np.poly(loop.a)
    n = p - np.poly(loop.a + np.outer(loop.b, loop.k))
    corners = [complex(sigma, -top), complex(right, -top), complex(right, top),
               complex(sigma, top), complex(sigma, -top)]
    def phi(s):
        z = np.exp(-s * tau)
        return (s * np.polyval(p, s) - s * z * np.polyval(n, s)
                - loop.k_i * np.polyval(p, s) * (1 - z))
    turns = 0.0
    for a, b in itertools.pairwise(corners):
        s = a + (b - a) * np.linspace(0, 1, int(abs(b - a) / step) + 2)
        v = phi(s)
        for _ in range(30):  # halve the steps where the phase turns by more than 0.3
            bad = np.flatnonzero(np.abs(np.angle(v[1:] / v[:-1])) > 0.3)
            if not bad.size:
                break
            middle = (s[bad] + s[bad + 1]) / 2
            s, v = np.insert(s, bad + 1, middle), np.insert(v, bad + 1, phi(middle))
        turns += np.angle(v[1:] / v[:-1]).sum()
    return turns / (2 * np.pi)


def test_long_delay_count_on_the_adaptive_loop(loops):
    # τ = 15 s: many roots near the axis. The old count (512 samples an edge, a wrapped-
    # phase test blind to 2π) said "agrees" with 2nd-8th roots missing.
    loop = loops["adaptive"]
    result = characteristic_roots(loop, 15.0)
    assert result.verified and result.argument_principle["agrees"]
    found = _complex(result.roots)
    assert len(found) == 8
    sigma = result.argument_principle["sigma"]
    assert round(_independent_count(loop, 15.0, sigma)) == 8  # none missing
    for s in (0.09936 + 7.3796j, 0.09747 + 7.7772j, 0.09613 + 6.9821j, 0.09136 + 8.1772j):
        assert np.min(np.abs(found - s)) < 1e-4


def test_very_short_delays_are_counted(loops):
    # τ → 0: the contour is long and thin (σ ≈ −ln 64/τ); the old sampling aliased.
    for name, tau, roots in (("adaptive", 1e-9, 5), ("adaptive-nocomp", 1e-6, 4)):
        ap = characteristic_roots(loops[name], tau).argument_principle
        assert ap["counted"] == ap["found"] == roots, (name, ap)


@pytest.mark.parametrize("tau", [1e-11, 1e-12])
def test_the_contour_of_a_short_delay_is_sampled_by_its_density_not_by_1_over_tau(
        loops, tau):
    # The contour's long edges were graded on a 257-point grid, which misjudged the 1/|s|
    # peak near the origin: the samples grew as 1/τ and ran out (no count) below ~1e-10 s
    # for these loops. The exact step count along an edge keeps them at a few thousand.
    for name in ("adaptive", "skyhook", "lqr"):
        result = characteristic_roots(loops[name], tau)
        ap = result.argument_principle
        assert result.verified and ap["counted"] == ap["found"], (name, ap)
        assert ap["evaluations"] < 20_000, (name, ap["evaluations"])
        # τ → 0: the roots tend to the eigenvalues of A + bK (the window vanishes), moved
        # by |ds/dτ|·τ ≲ (‖A‖ + ‖A_d‖)²·τ ~ 1e5·τ ≤ 1e-6.
        loop = loops[name]
        undelayed = np.max(np.linalg.eigvals(loop.a + np.outer(loop.b, loop.k)).real)
        assert abs(result.spectral_abscissa - undelayed) < 1e-6, name


def test_unresolved_roots_are_unverified_and_get_no_verdict(loops, monkeypatch, capsys):
    from workbench.lti import spectral_roots
    # A degree cap too low for τ = 15 s (the real cap is reached near τ = 100 s, which
    # takes 15 s to find out): the count disagrees, and nothing is claimed.
    monkeypatch.setattr(spectral_roots, "MAX_DEGREE", 24)
    result = characteristic_roots(loops["adaptive"], 15.0)
    assert not result.verified and result.stable is None
    assert "missing" in result.reason
    assert main(["roots", "--controller", "adaptive", "--tau", "15"]) == 0
    out = capsys.readouterr().out
    assert "unverified" in out and "NOT stable" not in out and ": stable" not in out
    assert main(["roots", "--controller", "adaptive", "--tau", "15", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["stable"] is None and doc["verified"] is False


def test_far_left_points_do_not_overflow():
    import warnings

    from workbench.lti.spectral_roots import _newton, _relative_singularity
    a, ad = BENCH_A, BENCH_AD
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # e^{−sτ} = e^{5000}: no RuntimeWarning
        _, ok = _newton(a, ad, 100.0, np.array([-50.0 + 1j, -0.1 + 0.3j]))
        assert not ok[0]
        assert np.isinf(_relative_singularity(a, ad, 100.0, np.array([-50.0 + 1j]))[0])
    with pytest.raises(ValueError, match=r"tau must be in \[1e-290, 100\]"):
        characteristic_roots(DelayEquation(a, ad), 1000.0)


def test_residual_is_meaningful_where_roots_are_plant_poles(loops):
    # K = 0: F ≡ 1, so |F| = 1 at every root; the residual of det(sI − A)·F is ε there,
    # and of order one 1 % away from them.
    passive = linearize(ClosedLoop.build("passive"))
    result = characteristic_roots(passive, 0.01)
    assert result.characteristic_residual < 1e-13
    # The plant's rightmost pole by eig (LAPACK balances first): its rounding is ε·‖A_b‖
    # times the pole's condition number (left and right eigenvectors) per computation,
    # 8(n + 1)ε per entry allowed for either (as in test_lti_plugins), twice.
    balanced, _ = linalg.matrix_balance(passive.a)
    poles, left, right = linalg.eig(balanced, left=True, right=True)
    k = int(np.argmax(poles.real))
    condition = (np.linalg.norm(left[:, k]) * np.linalg.norm(right[:, k])
                 / abs(left[:, k].conj() @ right[:, k]))
    tolerance = 2 * 8 * (passive.n + 1) * np.finfo(float).eps * np.linalg.norm(
        balanced, 2) * condition
    assert abs(poles[k].real - result.spectral_abscissa) <= tolerance
    from workbench.lti.spectral_roots import _characteristic_residual
    off = _characteristic_residual(delay_equation(passive), 0.01, 1.01 * _complex(result.roots))
    assert off > 1e-4


def test_tolerances_are_relative_to_the_matrices():
    # A = −1e-14, A_d = 0.5e-14: |A_d| < −A, stable for every delay (no absolute 1 may
    # decide that the eigenvalue −5e-15 of A + A_d is "not negative").
    tiny = axis_crossings([[-1e-14]], [[0.5e-14]])
    assert tiny["stable_without_delay"] and tiny["reason"] == "no crossing"
    result = characteristic_roots(DelayEquation([[-1e-14]], [[0.5e-14]]), 1.0, count=1)
    assert result.roots[0][0] == pytest.approx(-0.5e-14, rel=1e-6)
    assert result.verified and result.stable

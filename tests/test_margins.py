"""Delay margins (workbench.lti.margins): every crossing at any frequency, JSON-safe results.

The margins are checked against methods that share nothing with the crossing search: a
direct 2-D solve of F(jω, τ) = 0 from the minima of |F| on a grid, closed forms for
hand-made loops, and the number of closed-loop roots in the right half plane by the
argument principle (valid at any crossing frequency, unlike a Padé approximation).
Hand-made loops have their natural number of states (1, 2, 4): the search is generic in n.
The helpers here are reused by ``tests/test_lti_plugins.py``.
"""

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy import optimize

from workbench.closed_loop import ClosedLoop
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.lti.linear_loop import LinearLoop, linearize
from workbench.lti.margins import DelayMargin, crossing_polynomial, delay_margin
from workbench.models.quarter_car_declaration import QuarterCarParameters

#: The record's keys, in their order (the JSON's).
KEYS = ["delay_margin", "crossing_frequency", "crossings", "stable_without_delay", "reason"]


# --- hand-made loops ------------------------------------------------------------------------

#: The loop a hand-made LinearLoop names (its matrices are the test's own).
HOLDER = ClosedLoop.build("adaptive")


def paper(controller, **kw):
    """The paper's loop ``controller`` on its quarter car, linearised at τ = 0.01 s."""
    return linearize(ClosedLoop.build(controller, **kw))


def make_loop(a, b, k, k_i=0.0, pad_to=None):
    """A :class:`LinearLoop` of its natural size from small matrices (no outputs), or padded
    with stable decoupled states −1, −2, … to ``pad_to`` states."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    n = pad_to or a.shape[0]
    full = np.zeros((n, n))
    full[:a.shape[0], :a.shape[1]] = a
    for i in range(a.shape[0], n):  # the unused states: stable, decoupled
        full[i, i] = -float(i)
    zeros = np.zeros(n)
    b = np.pad(np.asarray(b, dtype=float), (0, n - len(b)))
    k = np.pad(np.asarray(k, dtype=float), (0, n - len(k)))
    return LinearLoop(HOLDER, 0.01, full, b, zeros, zeros, k, float(k_i), np.zeros((0, n)),
                      np.zeros(0), np.zeros(0), np.zeros(0), outputs=())


def first_order(pole, gain, k_i=0.0):
    """G(s) = gain/(s + pole)."""
    return make_loop([[-pole]], [1.0], [gain], k_i)


def second_order(alpha, beta, gain, k_i=0.0):
    """G(s) = gain/(s² + α s + β)."""
    return make_loop([[0.0, 1.0], [-beta, -alpha]], [0.0, 1.0], [gain, 0.0], k_i)


# --- independent checks -------------------------------------------------------------------

def root_radius(loop) -> float:
    """ρ with |F(s) − 1| < 1/2 for Re s ≥ 0, |s| ≥ ρ: no closed-loop root there.

    |z| ≤ 1 and |1 − z| ≤ 2 in the right half plane, so |F − 1| ≤ |G| + 2|k_I|/|s|, and
    |G(s)| ≤ Σ_{i<4} |K Aⁱ b|/|s|^{i+1} + ‖K‖‖A‖⁴‖b‖/(|s|⁴(|s| − ‖A‖)) (the Neumann series
    cut after four terms: a bound for any number of states).
    """
    a, b, k = loop.a, loop.b, loop.k
    norm_a = np.linalg.norm(a, 2)
    markov = [abs(k @ np.linalg.matrix_power(a, i) @ b) for i in range(4)]
    tail = np.linalg.norm(k) * norm_a ** 4 * np.linalg.norm(b)

    def bound(r):
        return (sum(m / r ** (i + 1) for i, m in enumerate(markov))
                + tail / (r ** 4 * (r - norm_a)) + 2 * abs(loop.k_i) / r)

    rho = max(2 * norm_a, 1e-12)
    while bound(rho) > 0.5:
        rho *= 1.5
    return rho


def rhp_root_count(loop, tau, max_points=4_000_000) -> int:
    """Closed-loop roots with Re s > 0 at delay τ, by the argument principle.

    Winding of F(·, τ) around the half disc of radius :func:`root_radius` (counter-clockwise:
    down the imaginary axis, back along the arc), sampled until successive phases differ by
    less than π/8. Needs a Hurwitz A (then F has no poles in the right half plane).
    """
    assert np.max(np.linalg.eigvals(loop.a).real) < 0
    rho = root_radius(loop)
    omega = np.geomspace(rho * 1e-12, rho, 4001)
    loud = omega[np.abs(loop.open_loop(1j * omega)) + 2 * abs(loop.k_i) / omega >= 0.25]
    if loud.size:  # where F can wind: at most 0.2 rad of e^{−jωτ} per sample to start with
        top = min(2 * loud.max(), rho)
        omega = np.union1d(omega, np.arange(0.0, top, max(0.2 / tau, top / 2e5)))
    omega = np.union1d(omega, [0.0])
    s = np.concatenate([1j * omega[::-1], -1j * omega[1:],
                        rho * np.exp(1j * np.linspace(-np.pi / 2, np.pi / 2, 401))[1:]])
    f = loop.characteristic(s, tau)
    while True:
        steps = np.angle(f[1:] / f[:-1])
        coarse = np.flatnonzero(np.abs(steps) > np.pi / 8)
        if coarse.size == 0:
            break
        assert s.size < max_points, "argument principle did not resolve"
        middle = (s[coarse] + s[coarse + 1]) / 2
        s = np.insert(s, coarse + 1, middle)
        f = np.insert(f, coarse + 1, loop.characteristic(middle, tau))
    turns = np.sum(steps) / (2 * np.pi)
    assert abs(turns - round(turns)) < 1e-6, turns
    return round(turns)


def axis_roots_by_direct_search(loop, omega_range, tau_range, shape=(300, 400)):
    """Roots (τ, ω) of F(jω, τ) = 0: local minima of |F| on a grid, polished in 2-D."""
    taus = np.linspace(*tau_range, shape[0])
    omegas = np.geomspace(*omega_range, shape[1])
    grid = np.array([np.abs(loop.characteristic(1j * omegas, t)) for t in taus])
    inner = grid[1:-1, 1:-1]
    minimum = inner < 0.2
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                minimum &= inner <= grid[1 + di:grid.shape[0] - 1 + di,
                                         1 + dj:grid.shape[1] - 1 + dj]

    def equations(v):
        f = loop.characteristic(1j * np.exp(v[0]), v[1])[0]
        return [f.real, f.imag]

    roots = []
    for i, j in zip(*np.nonzero(minimum), strict=True):
        x = optimize.root(equations, [np.log(omegas[j + 1]), taus[i + 1]], tol=1e-13).x
        omega, tau = float(np.exp(x[0])), float(x[1])
        if tau > 0 and abs(loop.characteristic(1j * omega, tau)[0]) < 1e-12:
            roots.append((tau, omega))
    return sorted(roots)


def relative_residual(loop, omega, tau) -> float:
    """|F(jω, τ)| relative to the size of its terms."""
    s = 1j * omega if omega else 0.0
    g = abs(loop.open_loop(s)[0])
    window = abs(loop.k_i) * (2 / omega if omega else tau)
    return float(abs(loop.characteristic(s, tau)[0]) / (1 + g + window))


def assert_json_safe(margin):
    """``margin`` is a :class:`DelayMargin` whose ``to_dict()`` is standard JSON, with the
    attributes' values under their names."""
    assert isinstance(margin, DelayMargin) and not isinstance(margin, dict)
    result = margin.to_dict()
    assert list(result) == KEYS
    assert result == {key: getattr(margin, key) for key in KEYS}
    text = json.dumps(result, allow_nan=False)
    assert json.loads(text) == result
    numbers = [result["delay_margin"], result["crossing_frequency"]]
    numbers += [c[key] for c in result["crossings"] for key in ("omega", "tau", "abs_z")]
    for value in numbers:
        assert value is None or (isinstance(value, float) and math.isfinite(value))
    assert isinstance(result["stable_without_delay"], bool)
    if result["reason"] is None:
        assert result["delay_margin"] > 0 and result["crossing_frequency"] is not None
        assert result["delay_margin"] == min(c["tau"] for c in result["crossings"])
    else:
        assert result["delay_margin"] is None and result["crossing_frequency"] is None


# --- (a) the defaults ---------------------------------------------------------------------

@pytest.mark.parametrize("controller, tau, omega", [("adaptive", 0.13452, 14.82),
                                                    ("adaptive-nocomp", 0.0522467, 25.0)])
def test_default_margins_against_a_direct_solve(controller, tau, omega):
    loop = paper(controller)
    m = delay_margin(loop)
    assert_json_safe(m)
    assert m.reason is None and m.stable_without_delay
    assert m.delay_margin == pytest.approx(tau, rel=1e-4)
    assert m.crossing_frequency == pytest.approx(omega, rel=1e-3)
    first_tau, first_omega = axis_roots_by_direct_search(loop, (1.0, 1000.0), (1e-3, 0.3))[0]
    assert m.delay_margin == pytest.approx(first_tau, rel=1e-6)
    assert m.crossing_frequency == pytest.approx(first_omega, rel=1e-6)
    assert [c["direction"] for c in m.crossings] == ["destabilising"]
    assert [rhp_root_count(loop, f * m.delay_margin) for f in (0.5, 0.99, 1.01)] == [0, 0, 2]


# --- (b) extreme gains --------------------------------------------------------------------

EXTREME = [(1e4, 1e4), (1e5, 1e5), (1e6, 1e6), (1e6, 10.0), (10.0, 1e6)]


@pytest.mark.parametrize("controller", ["adaptive", "adaptive-nocomp"])
@pytest.mark.parametrize("k1, k2", EXTREME)
def test_extreme_gains_have_a_finite_margin_with_a_root_on_the_axis(controller, k1, k2):
    loop = paper(controller, controller_params=AdaptiveParameters(k1=k1, k2=k2))
    m = delay_margin(loop)
    assert_json_safe(m)
    assert m.reason is None and 0 < m.delay_margin < 1
    assert relative_residual(loop, m.crossing_frequency, m.delay_margin) < 1e-12
    counts = [rhp_root_count(loop, f * m.delay_margin) for f in (0.5, 0.99, 1.01)]
    assert counts == [0, 0, 2]


@pytest.mark.parametrize("controller", ["adaptive", "adaptive-nocomp"])
def test_the_reported_high_gain_case_is_found_outside_the_old_band(controller):
    # k1 = 1e6: the simulation diverges at τ = 0.01 s; the old 1e-2..1e5 rad/s scan said inf.
    m = delay_margin(paper(controller, controller_params=AdaptiveParameters(k1=1e6)))
    assert m.delay_margin < 0.01 and m.crossing_frequency > 1e5


# --- (c) crossings far outside any fixed band -----------------------------------------------

@pytest.mark.parametrize("omega_c, pole", [(1e-4, 1e-5), (1e7, 1.0)])
def test_first_order_loop_at_extreme_crossing_frequencies(omega_c, pole):
    # G = g/(s + p), g = −√(ω_c² + p²): |G(jω_c)| = 1, z = 1/G, τ = (π − atan(ω_c/p))/ω_c.
    loop = first_order(pole, -math.hypot(omega_c, pole))
    m = delay_margin(loop)
    assert_json_safe(m)
    assert m.crossing_frequency == pytest.approx(omega_c, rel=1e-12)
    assert m.delay_margin == pytest.approx((math.pi - math.atan(omega_c / pole)) / omega_c,
                                              rel=1e-12)
    assert [rhp_root_count(loop, f * m.delay_margin) for f in (0.99, 1.01)] == [0, 2]


def test_two_crossings_eleven_decades_apart_in_a_badly_scaled_loop():
    # G = −c s/((s + p1)(s + p2)), p1 = 1e-3, p2 = 1e6: |G(jω)|² = 1 at ω² = 1e-8 and 1e14.
    # In floating point, Q's coefficients cancel catastrophically here (Markov sums: Q(0)
    # came out −3.8e17 instead of +3.6e7 and the crossing at 1e-4 rad/s was lost).
    p1, p2 = 1e-3, 1e6
    c = math.sqrt(1e-8 + 1e14 + p1 ** 2 + p2 ** 2)
    loop = make_loop([[0.0, 1.0], [-p1 * p2, -(p1 + p2)]], [0.0, 1.0], [0.0, -c], pad_to=4)
    # Q(0) = |D(0)|² (N(0) = 0), D(0) = p1·p2·2·3 with the two padding states.
    assert crossing_polynomial(loop)[0] == pytest.approx(3.6e7, rel=1e-12)
    m = delay_margin(loop)
    assert_json_safe(m)
    low, high = m.crossings
    assert low["omega"] == pytest.approx(1e-4, rel=1e-9)
    assert high["omega"] == pytest.approx(1e7, rel=1e-9)
    for crossing in (low, high):
        w = crossing["omega"]
        g = -c * 1j * w / ((1j * w + p1) * (1j * w + p2))  # typed here: z = 1/G
        assert crossing["tau"] == pytest.approx(np.angle(g) % (2 * np.pi) / w, rel=1e-9)
    assert (low["direction"], high["direction"]) == ("stabilising", "destabilising")
    assert m.delay_margin == high["tau"] and m.crossing_frequency == high["omega"]
    assert [rhp_root_count(loop, f * m.delay_margin) for f in (0.99, 1.01)] == [0, 2]


# --- (d), (e) no margin ---------------------------------------------------------------------

def test_unstable_without_delay():
    m = delay_margin(first_order(1.0, 2.0))  # A + bK = 1 > 0
    assert_json_safe(m)
    assert m.reason == "unstable without delay" and not m.stable_without_delay
    assert m.crossings == []


@pytest.mark.parametrize("loop", [first_order(1.0, -0.5),  # |G| < 1: small gain
                                  first_order(1.0, 0.0, k_i=-2.0)],  # window only, k_I < 0
                         ids=["small-gain", "window-only"])
def test_no_crossing_means_stable_for_every_delay(loop):
    m = delay_margin(loop)
    assert_json_safe(m)
    assert m.reason == "no crossing" and m.stable_without_delay
    assert [rhp_root_count(loop, tau) for tau in (1e-3, 0.1, 1.0, 10.0)] == [0, 0, 0, 0]


def test_passive_has_no_feedback():
    m = delay_margin(paper("passive"))
    assert_json_safe(m)
    assert m.reason == "passive" and m.stable_without_delay


# --- (f) standard JSON, every case ----------------------------------------------------------

@pytest.mark.parametrize("make", [
    lambda: paper("passive"),
    lambda: paper("adaptive"),
    lambda: paper("adaptive-nocomp", controller_params=AdaptiveParameters(k1=1e6)),
    lambda: first_order(1.0, 2.0),
    lambda: first_order(1.0, -0.5),
    lambda: first_order(1.0, 0.0, k_i=2.0),
    lambda: second_order(1.0, 1.25, 1.0),
], ids=["passive", "adaptive", "high-gain", "unstable", "no-crossing", "origin", "tangent"])
def test_results_are_standard_json(make):
    assert_json_safe(delay_margin(make()))


def test_the_result_is_a_frozen_record_not_a_dict():
    m = delay_margin(paper("adaptive"))
    assert dataclasses.is_dataclass(m) and not isinstance(m, dict)
    assert [f.name for f in dataclasses.fields(m)] == KEYS
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.delay_margin = 1.0
    record = m.to_dict()
    assert json.loads(json.dumps(record, allow_nan=False)) == record
    record["crossings"][0]["tau"] = -1.0  # a copy: the result stays what it was
    assert m.crossings[0]["tau"] == m.delay_margin > 0
    again = delay_margin(paper("adaptive"))
    assert m == again and hash(m) == hash(again)  # equal by value, and hashable


# --- (g) the real root through s = 0 ------------------------------------------------------

def test_real_root_through_the_origin_is_the_first_crossing():
    # G = 0.8/(s² + 0.05 s + 1), k_I = 2.5: F(0, τ) = 1 − 0.8 − 2.5 τ vanishes at τ0 = 0.08.
    loop = second_order(0.05, 1.0, 0.8, k_i=2.5)
    m = delay_margin(loop)
    assert_json_safe(m)
    assert m.crossing_frequency == 0.0
    assert m.delay_margin == pytest.approx(0.08, rel=1e-12)
    assert abs(loop.characteristic(0.0, m.delay_margin)[0]) < 1e-14
    origin, *others = m.crossings
    assert origin["direction"] == "destabilising" and len(others) >= 1
    assert all(c["tau"] > 0.08 and c["omega"] > 0 for c in others)
    assert [rhp_root_count(loop, f * 0.08) for f in (0.5, 0.99, 1.01)] == [0, 0, 1]


def test_a_stabilising_real_crossing_is_listed_but_is_not_the_margin():
    # G = −1.5/(s + 1), k_I = 1: τ0 = 2.5 comes after the crossing at ω = √4.25.
    loop = first_order(1.0, -1.5, k_i=1.0)
    m = delay_margin(loop)
    origin, axis = m.crossings
    assert origin["omega"] == 0.0 and origin["tau"] == pytest.approx(2.5, rel=1e-12)
    assert origin["direction"] == "stabilising"
    assert axis["omega"] == pytest.approx(math.sqrt(4.25), rel=1e-12)
    assert m.delay_margin == axis["tau"] < 2.5
    # A real root leaves the right half plane through s = 0 as τ passes τ0.
    assert [rhp_root_count(loop, f * 2.5) for f in (0.99, 1.01)] == [2, 1]


# --- tangencies: what a scan cannot see -----------------------------------------------------

def test_exact_and_near_tangencies():
    # G = c/(s² + s + 1.25): Q = (x − 0.75)² for c = 1 (|G| ≤ 1, = 1 at
    # ω = √0.75): the roots touch the axis without crossing. No sign change anywhere.
    loop = second_order(1.0, 1.25, 1.0)
    m = delay_margin(loop)
    (crossing,) = m.crossings
    assert crossing["direction"] == "tangent"
    assert crossing["omega"] == pytest.approx(math.sqrt(0.75), rel=1e-12)
    assert relative_residual(loop, crossing["omega"], m.delay_margin) < 1e-12
    assert [rhp_root_count(loop, f * m.delay_margin) for f in (0.99, 1.01)] == [0, 0]
    # A hair above: two crossings 2e-6 apart (a 100-per-decade grid sees neither).
    pair = delay_margin(second_order(1.0, 1.25, 1.0 + 1e-12)).crossings
    assert [c["direction"] for c in pair] == ["stabilising", "destabilising"]
    assert 0 < pair[1]["omega"] / pair[0]["omega"] - 1 < 1e-5
    # A hair below: none.
    assert delay_margin(second_order(1.0, 1.25, 1.0 - 1e-12)).reason == "no crossing"


# --- the polynomial -----------------------------------------------------------------------

@pytest.mark.parametrize("controller, gains, plant", [
    ("adaptive", AdaptiveParameters(), "quarter-car"),
    ("adaptive-nocomp", AdaptiveParameters(), "quarter-car"),
    ("adaptive", AdaptiveParameters(k1=1e6, k2=1e6), "quarter-car"),
    ("adaptive", AdaptiveParameters(), "quarter-car-actuator"),
    ("skyhook", None, "quarter-car-actuator"), ("lqr", None, "quarter-car-actuator")])
def test_crossing_polynomial_is_the_state_space_crossing_function(controller, gains, plant):
    loop = linearize(ClosedLoop.build(controller, plant, controller_params=gains))
    q = crossing_polynomial(loop)
    assert q.size == loop.n + 1 and q[-1] == 1.0  # degree n, monic
    omega = np.geomspace(0.1, 1e7, 40)
    g = loop.open_loop(1j * omega)
    h = 1 - np.abs(g) ** 2 - 2 * loop.k_i * g.imag / omega
    d = np.abs(np.linalg.det(1j * omega[:, None, None] * np.eye(loop.n) - loop.a)) ** 2
    scale = d * (1 + np.abs(g) ** 2 + np.abs(2 * loop.k_i * g.imag / omega))
    np.testing.assert_allclose(np.polynomial.polynomial.polyval(omega ** 2, q) / scale,
                               d * h / scale, atol=1e-10)


# --- random loops ---------------------------------------------------------------------------

@pytest.mark.slow
def test_random_loops_agree_with_the_argument_principle():
    # 1 to 6 states, eigenvalues over eight decades, gains up to 1e6, with and without
    # the window.
    rng = np.random.default_rng(7)
    checked = {None: 0, "no crossing": 0}
    while sum(checked.values()) < 40:
        n = int(rng.integers(1, 7))
        v = rng.normal(size=(n, n)) + 2 * np.eye(n)
        a = v @ np.diag(-(10 ** rng.uniform(-3, 5, n))) @ np.linalg.inv(v)
        k = rng.normal(size=n) * 10 ** rng.uniform(-2, 6)
        k_i = 0.0 if rng.random() < 0.4 else rng.normal() * 10 ** rng.uniform(-2, 3)
        loop = make_loop(a, rng.normal(size=n), k, k_i)
        m = delay_margin(loop)
        assert_json_safe(m)
        if m.reason == "unstable without delay":
            continue
        checked[m.reason] += 1
        if m.reason is None:
            counts = [rhp_root_count(loop, f * m.delay_margin) for f in (0.5, 0.99, 1.01)]
            assert counts[:2] == [0, 0] and counts[2] > 0
        else:
            assert [rhp_root_count(loop, tau) for tau in (1e-3, 1.0, 100.0)] == [0, 0, 0]
    assert min(checked.values()) >= 5


def test_an_undamped_car_is_marginal_not_unstable():
    # Eigenvalues exactly ±63.2j with c_s = c_u = 0: rounding must not make them unstable.
    for name in ("adaptive", "adaptive-nocomp"):
        m = delay_margin(paper(name, plant_params=QuarterCarParameters(c_s=0.0, c_u=0.0)))
        assert m.delay_margin is None and m.reason.startswith("marginally stable")

import itertools
import math

import numpy as np
import pytest
from scipy import signal

from workbench.roads.profiles import ISO_CLASSES, Bump, IsoRoad, make_road


def test_bump_is_eq20():
    t = np.linspace(0, 3, 3001)
    q, qdot = Bump().evaluate(t)
    inside = (t > 1) & (t < 1.25)
    np.testing.assert_allclose(q[inside], 0.05 * np.sin(4 * np.pi * (t[inside] - 1)))
    assert np.all(q[~inside] == 0)
    assert q.max() == pytest.approx(0.05, abs=1e-6)
    # q̇ is the derivative of q.
    np.testing.assert_allclose(np.gradient(q, t)[inside][5:-5], qdot[inside][5:-5], rtol=1e-3,
                               atol=1e-3)


def test_bump_one_sided_edges():
    b = Bump()
    _, right = b.evaluate([1.0, 1.25], "right")
    _, left = b.evaluate([1.0, 1.25], "left")
    assert right[0] == pytest.approx(0.05 * 4 * np.pi) and right[1] == 0
    assert left[0] == 0 and left[1] == pytest.approx(-0.05 * 4 * np.pi)
    # A grid time within rounding of 1.25 s counts as the edge.
    _, left = b.evaluate([1250 * 0.001], "left")
    assert left[0] == pytest.approx(-0.05 * 4 * np.pi)
    with pytest.raises(ValueError, match="side must be"):
        b.evaluate([1.0], "middle")


def test_iso_classes_geometric_means():
    assert ISO_CLASSES["A"] == pytest.approx(16e-6)
    assert ISO_CLASSES["C"] == pytest.approx(256e-6)
    assert ISO_CLASSES["H"] == pytest.approx(262144e-6)


def test_iso_temporal_psd_formula():
    road = IsoRoad("C", speed=20.0)
    f = np.array([1.0, 5.0, 20.0])
    np.testing.assert_allclose(road.temporal_psd(f), 256e-6 * 0.1**2 * 20.0 / f**2)
    assert road.temporal_psd([0.01])[0] == 0.0  # below n_min·v


@pytest.mark.slow
@pytest.mark.parametrize("road_class, speed", [("C", 19.0), ("E", 10.0)])
def test_iso_welch_psd_within_20_percent(road_class, speed):
    road = IsoRoad(road_class, speed=speed, seed=7, period=400.0)
    fs = 200.0
    q, qdot = road.sample(1 / fs, int(400 * fs))
    f, pxx = signal.welch(q, fs=fs, nperseg=4096)
    _, pvv = signal.welch(qdot, fs=fs, nperseg=4096)
    lo, hi = 2 * road.n_min * speed, min(0.5 * road.n_max * speed, fs / 4)
    edges = np.geomspace(lo, hi, 9)
    for a, b in itertools.pairwise(edges):
        band = (f >= a) & (f < b)
        expected = np.mean(road.temporal_psd(f[band]))
        assert np.mean(pxx[band]) == pytest.approx(expected, rel=0.2), (a, b)
        expected_v = np.mean((2 * np.pi * f[band]) ** 2 * road.temporal_psd(f[band]))
        assert np.mean(pvv[band]) == pytest.approx(expected_v, rel=0.2), (a, b)


def test_iso_variance_equals_psd_integral():
    road = IsoRoad("C", speed=19.0, seed=3)
    q, _ = road.sample(1e-3, 100_000)  # one period
    # Σ A²/2 = Σ G(f_k)·Δf, close to ∫ G df = Gd(n0)·n0²·v·(1/f_lo − 1/f_hi).
    f_lo, f_hi = road.n_min * road.speed, road.n_max * road.speed
    integral = road.gd_n0 * road.n0**2 * road.speed * (1 / f_lo - 1 / f_hi)
    assert np.var(q) == pytest.approx(integral, rel=0.05)


def test_iso_fft_matches_direct_sum_and_qdot_is_derivative():
    road = IsoRoad("C", speed=19.0, seed=5, period=10.0)
    t = np.arange(2000) * 5e-4
    q_fft, qd_fft = road.sample(5e-4, 2000)
    q_dir, qd_dir = road.evaluate(t)
    np.testing.assert_allclose(q_fft, q_dir, atol=1e-12)
    np.testing.assert_allclose(qd_fft, qd_dir, atol=1e-10)
    q2, _ = road.evaluate(t + 1e-6)
    q1, _ = road.evaluate(t - 1e-6)
    np.testing.assert_allclose((q2 - q1) / 2e-6, qd_dir, atol=1e-5)
    # Periodic: a run longer than the period repeats it.
    q_long, _ = road.sample(5e-4, 50_000)
    np.testing.assert_allclose(q_long[20_000:22_000], q_fft, atol=1e-12)


def test_iso_seed_and_class():
    a = IsoRoad("C", seed=1).sample(1e-3, 1000)[0]
    b = IsoRoad("C", seed=2).sample(1e-3, 1000)[0]
    c = IsoRoad("D", seed=1).sample(1e-3, 1000)[0]
    assert not np.allclose(a, b)
    np.testing.assert_allclose(c, 2 * a)  # D has 4× the PSD of C: 2× the amplitude
    np.testing.assert_array_equal(a, IsoRoad("C", seed=1).sample(1e-3, 1000)[0])


@pytest.mark.parametrize("kwargs, message", [
    ({"road_class": "Z"}, "road_class must be one of A-H"),
    ({"speed": 0.0}, "speed must be in"),
    ({"speed": -3.0}, "speed must be in"),
    ({"seed": -1}, "seed must be an integer >= 0"),
    ({"seed": 1.5}, "seed must be an integer >= 0"),
    ({"period": 0.0}, "period must be > 0"),
    ({"n_min": 3.0}, "n_min and n_max"),
    ({"speed": True}, "speed must be a finite real"),
    ({"waviness": float("nan")}, "waviness must be a finite real"),
    ({"waviness": -2.0}, "waviness must be in"),
    ({"n_max": float("inf")}, "n_max must be a finite real"),
    ({"speed": 1000.0, "period": 1e4}, "harmonics"),
])
def test_iso_rejects(kwargs, message):
    with pytest.raises(ValueError, match=message):
        IsoRoad(**kwargs)


def test_make_road():
    assert make_road("iso-c").speed == 19.0 and make_road("iso-c").seed == 1
    assert make_road("iso-h", speed=5.0, seed=3).road_class == "H"
    with pytest.raises(ValueError, match="road must be one of bump, iso-a"):
        make_road("gravel")
    with pytest.raises(ValueError, match="apply only to the iso"):
        make_road("bump", speed=10.0)
    with pytest.raises(ValueError, match="height must be > 0"):
        Bump(height=0.0)
    with pytest.raises(ValueError, match="height must be a finite real"):
        Bump(height=True)
    assert math.isclose(Bump().onset, 1.0)


def test_iso_period_covers_the_run_and_keeps_short_runs_unchanged():
    from workbench.roads.profiles import DEFAULT_ISO_PERIOD, iso_period
    assert iso_period(None) == iso_period(20.0) == DEFAULT_ISO_PERIOD == 100.0
    assert iso_period(100.0) == 100.0 and iso_period(150.5) == 151.0
    assert make_road("iso-c", duration=20.0) == make_road("iso-c")  # Table 3 unchanged
    road = make_road("iso-c", duration=250.0)
    assert road.period == 250.0
    q, _ = road.sample(0.05, 4_001)  # 200 s: a 100 s period would repeat in it
    assert np.max(np.abs(q[:2_001] - q[2_000:4_001])) > 1e-3  # no 100 s repetition


def test_fft_and_direct_evaluation_agree_when_the_period_grid_is_too_big(monkeypatch):
    from workbench.core import memory
    road = IsoRoad("C", seed=2)
    fft = road.sample(1e-3, 2000)
    monkeypatch.setenv(memory.BUDGET_ENV, "1M")  # the 100 s grid no longer fits: direct sum
    direct = road.sample(1e-3, 2000)
    np.testing.assert_allclose(direct[0], fft[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(direct[1], fft[1], rtol=1e-9, atol=1e-10)


def test_bump_code_is_its_expressions():
    """Bump.evaluate runs generated code of bump_expressions with the numbers as symbols;
    it must equal the expressions with this bump's numbers substituted (Bump.symbolic),
    evaluated by sympy's own lambdify, on a grid through both ends and the jumps.

    To rounding of the phase: sympy distributes the Float ω over ``t − start`` in the
    substituted form (``ω·t − ω·start``, a cancellation near the start) where the code
    computes ``ω·(t − start)``; either errs by a few ulps of ``ω·t``, so the absolute
    tolerance is 8 ε·ω·max(t) times the height (and ω times that for q̇)."""
    import sympy as sp
    bump = Bump(height=0.03, start=0.5, length=0.4)
    t = np.concatenate([np.linspace(0.0, 1.5, 3001), [0.5, 0.9, 0.5 + 1e-12]])
    symbol = sp.Symbol("t", real=True)
    q, right, left = (sp.lambdify(symbol, e, modules="numpy") for e in bump.symbolic())
    omega = np.pi / bump.length
    atol = 8 * np.finfo(float).eps * omega * t.max() * bump.height
    for side, rate in (("right", right), ("left", left)):
        values, rates = bump.evaluate(t, side)
        np.testing.assert_allclose(values, q(t), rtol=0, atol=atol)
        np.testing.assert_allclose(rates, rate(t), rtol=0, atol=atol * omega)

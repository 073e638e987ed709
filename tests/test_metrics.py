import numpy as np
import pytest

from workbench.core.params import SimulationSettings
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.sim.metrics import rms, settling_time
from workbench.sim.simulation import simulate


def test_rms_of_sine():
    t = np.arange(100_000) / 100_000
    assert rms(np.sin(2 * np.pi * 5 * t)) == pytest.approx(1 / np.sqrt(2), rel=1e-9)


def test_settling_time_closed_form():
    t = np.arange(0, 10, 1e-3)
    a = np.where(t >= 1.0, np.exp(-(t - 1.0)) * np.cos(40 * (t - 1.0)), 0.0)
    # Envelope e^{-(t-1)} falls to 5 % at t − 1 = ln 20; the last peak outside is just before.
    got = settling_time(t, a, onset=1.0)
    assert np.log(20) - 2 * np.pi / 40 <= got <= np.log(20) + 1e-3
    assert settling_time(t, np.sin(t), onset=0.0) is None or settling_time(
        t, np.sin(t), onset=0.0) > 9.0
    assert settling_time(t, np.ones_like(t), onset=0.0) is None
    assert settling_time(t, np.zeros_like(t), onset=0.0) == 0.0


def test_metrics_of_a_run_are_consistent():
    result = simulate("adaptive", "bump", settings=SimulationSettings(duration=3.0))
    m = result.metrics()
    assert m["rms_sprung_acc"] == pytest.approx(np.sqrt(np.mean(result.sprung_acc**2)))
    assert m["peak_sprung_acc"] >= m["rms_sprung_acc"]
    assert m["max_suspension_travel"] == pytest.approx(
        np.max(np.abs(result.z_s - result.z_u)))
    v = result.plant_params
    assert m["max_dynamic_tire_load_ratio"] == pytest.approx(
        np.max(np.abs(result.tire_load)) / ((v.m_s + v.m_u) * v.g))
    assert m["rms_tracking_error"] == pytest.approx(rms(result.z_s))  # x1r = 0
    assert 0 < m["settling_time"] < 2.0


def test_constraints_report_violations():
    tight = QuarterCarParameters(z_max=0.01)
    result = simulate("passive", "bump", tight, settings=SimulationSettings(duration=2.0))
    assert result.constraints()["suspension_travel"] is False
    ok = simulate("passive", "bump", settings=SimulationSettings(duration=2.0))
    assert ok.constraints() == {"tire_load": True, "suspension_travel": True}
    # Eq. 4a: the dynamic tyre load within the static load (m_s + m_u)·g of the plant,
    # whatever the controller (a light car on the bump loses contact).
    light = simulate("passive", "bump", QuarterCarParameters(m_s=5.0, m_u=5.0),
                     settings=SimulationSettings(duration=2.0))
    peak = float(np.max(np.abs(light.tire_load)))
    assert peak > 10.0 * 9.81 and light.constraints()["tire_load"] is False
    assert ok.constraints()["tire_load"] and float(np.max(np.abs(ok.tire_load))) < 369 * 9.81


def test_delay_mismatch_decomposition():
    # z̈_s = θ[f(t) − f(t−τ)] + θ·W(t−τ)/θ̂(t−τ), W = ẋ2d − k2 e2 − e1 = −k1 ż_s − k2 e2 − e1
    # for x1r = 0 (Eqs. 2b, 9, 12), with W from the recorded errors, typed here by hand.
    from workbench.paper.delay_mismatch import delay_mismatch_acceleration

    for per in (1, 10):  # control period dt and 10·dt (held commands)
        settings = SimulationSettings(duration=2.0, control_period=per * 1e-4)
        result = simulate("adaptive", "bump", settings=settings)
        g, d = result.controller_params, 100 // per
        mismatch = delay_mismatch_acceleration(result)
        w = -g.k1 * result.zdot_s - g.k2 * result.e2 - result.e1
        source = (np.arange(result.t.size) // per - d) * per
        ok = source >= 0
        np.testing.assert_allclose((result.sprung_acc - mismatch)[ok],
                                   (result.plant_params.theta * w / result.theta_hat)[source[ok]],
                                   rtol=1e-9, atol=1e-9)
        assert np.abs(mismatch).max() > 0.1
    assert np.all(delay_mismatch_acceleration(
        simulate("passive", "bump", settings=SimulationSettings(duration=1.0))) == 0)


def test_comfort_metrics_come_from_reductions_alone():
    """The sweep's lanes keep no samples: the comfort metrics are those of the one-pass
    reductions, and a producer without them (None) leaves the other metrics unchanged."""
    from dataclasses import replace

    from workbench.explore.sweep import METRICS
    from workbench.sim.metrics import METRIC_KEYS, Reductions, metrics_from_reductions
    result = simulate("passive", "bump", settings=SimulationSettings(duration=1.5))
    reduced = Reductions.of(result)
    full = metrics_from_reductions(reduced, result.loop, result.road)
    assert full == result.metrics() and tuple(METRICS) == METRIC_KEYS
    assert {"wk_rms_sprung_acc", "vdv_sprung_acc", "mtvv_sprung_acc",
            "crest_factor_sprung_acc"} <= set(METRICS)
    bare = replace(reduced, weighted_sum_squares=None, weighted_sum_fourth=None,
                   weighted_max_abs=None, weighted_window_max=None)
    partial = metrics_from_reductions(bare, result.loop, result.road)
    for key, value in full.items():
        assert partial[key] == (None if "wk_" in key or key.startswith(("vdv", "mtvv",
                                                                           "crest"))
                                else value)
    dt, n = result.settings.dt, result.t.size
    assert full["vdv_sprung_acc"] == pytest.approx((dt * reduced.weighted_sum_fourth) ** 0.25,
                                                   rel=1e-15)
    assert full["crest_factor_sprung_acc"] == pytest.approx(
        reduced.weighted_max_abs / np.sqrt(reduced.weighted_sum_squares / n), rel=1e-15)
    # Bounds that follow from the definitions: VDV⁴ = dt·Σa⁴ ≥ dt·(Σa²)²/n = RMS⁴·T
    # (Cauchy–Schwarz); Σa² ≤ ⌈n/N⌉·max S (disjoint 1 s windows), i.e.
    # RMS² ≤ MTVV²·N·⌈n/N⌉/n; MTVV ≤ max|a_w|.
    window = round(1.0 / dt)
    assert full["vdv_sprung_acc"] >= full["wk_rms_sprung_acc"] * (n * dt) ** 0.25
    assert full["wk_rms_sprung_acc"] ** 2 <= full["mtvv_sprung_acc"] ** 2 * window * (
        -(-n // window)) / n * (1 + 1e-12)
    assert full["mtvv_sprung_acc"] <= reduced.weighted_max_abs


def test_the_delay_mismatch_refuses_what_it_does_not_describe():
    # Eq. 2b under the delay with the paper's law: for another law the split is meaningless.
    from workbench.core.params import SimulationSettings
    from workbench.paper.delay_mismatch import delay_mismatch_acceleration
    from workbench.sim.simulation import simulate
    short = SimulationSettings(duration=0.05)
    with pytest.raises(ValueError, match="defined for the paper's cases"):
        delay_mismatch_acceleration(simulate("lqr", "bump", settings=short))
    with pytest.raises(ValueError, match="on the quarter-car plant"):
        delay_mismatch_acceleration(simulate("adaptive", "bump", plant="quarter-car-actuator",
                                             settings=short))

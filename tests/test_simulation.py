"""The simulator against closed forms, limits and its own contract."""

import numpy as np
import pytest
from conftest import SineRoad, ZeroRoad, relative_error
from scipy.linalg import expm

from workbench.controllers.adaptive import AdaptiveParameters
from workbench.core.params import SimulationSettings, delay_steps
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.roads.profiles import Bump
from workbench.sim.simulation import Reference, simulate


def linear_passive_matrices(v: QuarterCarParameters):
    """Equations of motion of the linear (δ_s = 0) passive car, written out by hand."""
    a = np.array([
        [0, 1, 0, 0],
        [-v.k_s / v.m_s, -v.c_s / v.m_s, v.k_s / v.m_s, v.c_s / v.m_s],
        [0, 0, 0, 1],
        [v.k_s / v.m_u, v.c_s / v.m_u, -(v.k_s + v.k_u) / v.m_u, -(v.c_s + v.c_u) / v.m_u],
    ])
    b_q = np.array([0, 0, 0, v.k_u / v.m_u])
    b_qd = np.array([0, 0, 0, v.c_u / v.m_u])
    return a, b_q, b_qd


@pytest.mark.slow
def test_linear_passive_sinusoidal_steady_state():
    vehicle = QuarterCarParameters(delta_s=0.0)
    road = SineRoad(amplitude=0.01, omega=12.0)
    result = simulate("passive", road, vehicle,
                      settings=SimulationSettings(duration=14.0))
    a, b_q, b_qd = linear_passive_matrices(vehicle)
    s = 1j * road.omega
    h = np.linalg.solve(s * np.eye(4) - a, b_q + s * b_qd)  # x = Re(h·A·e^{jωt}/j)
    tail = result.t > 12.0
    t = result.t[tail]
    phasor = road.amplitude * np.exp(1j * road.omega * t) / 1j
    expected_zs = np.real(h[0] * phasor)
    expected_acc = np.real((a[1] @ h) * phasor)
    assert relative_error(result.z_s[tail], expected_zs) < 1e-5
    assert relative_error(result.sprung_acc[tail], expected_acc) < 1e-5


def _final_state(controller, dt, control_period=None, road=None):
    settings = SimulationSettings(dt=dt, control_period=control_period or dt, duration=2.0)
    result = simulate(controller, road or Bump(), QuarterCarParameters(delta_s=2e7),
                      settings=settings)
    return result.final_state


@pytest.mark.parametrize("controller, control_period", [("passive", None),
                                                         ("adaptive", 2e-3)])
def test_rk4_fourth_order(controller, control_period):
    # Same discrete controller (fixed control period), the plant integrated at dt, dt/2, dt/4.
    x = [_final_state(controller, dt, control_period) for dt in (2e-3, 1e-3, 5e-4)]
    ratio = np.linalg.norm(x[0] - x[1]) / np.linalg.norm(x[1] - x[2])
    assert 13.0 < ratio < 19.0, ratio


def test_one_sided_bump_values_keep_fourth_order():
    # Without the left limit at the end of the step crossing t = 1.25 s, RK4 drops to order 1.
    class RightOnlyBump(Bump):
        def evaluate(self, t, side="right"):
            return super().evaluate(t, "right")

    x = [_final_state("passive", dt, road=RightOnlyBump()) for dt in (2e-3, 1e-3, 5e-4)]
    ratio = np.linalg.norm(x[0] - x[1]) / np.linalg.norm(x[1] - x[2])
    assert ratio < 4.0  # the fix matters: the test above would fail without it


@pytest.mark.parametrize("control_period", [1e-4, 5e-4])
def test_delay_line_exact(control_period):
    settings = SimulationSettings(control_period=control_period, duration=2.0)
    result = simulate("adaptive", "bump", settings=settings)
    per = settings.steps_per_control
    d = delay_steps(settings)
    u = result.u[::per]
    applied = result.u_applied[::per]
    assert np.all(applied[:d] == 0.0)
    assert np.array_equal(applied[d:], u[:-d])
    assert np.abs(u).max() > 100.0  # the test saw real commands
    # Held between control instants.
    held = result.u.reshape(-1, per)
    assert np.all(held == held[:, :1])


def test_no_delay_applies_command_at_once():
    result = simulate("adaptive", "bump", settings=SimulationSettings(tau=0.0, duration=2.0))
    assert np.array_equal(result.u, result.u_applied)


@pytest.mark.parametrize("controller", ["passive", "adaptive", "adaptive-nocomp"])
def test_zero_road_zero_response(controller):
    result = simulate(controller, ZeroRoad(), settings=SimulationSettings(duration=0.5))
    for name in ("z_s", "zdot_s", "z_u", "zdot_u", "u", "sprung_acc", "tire_load", "e2"):
        assert np.all(getattr(result, name) == 0.0), name
    assert np.all(result.theta_hat == AdaptiveParameters().theta_hat0)


def test_error_dynamics_closed_form_without_delay():
    # τ = 0, θ̂ = θ, r = 0: Eqs. 7-12 give ė1 = −k1 e1 + e2, ė2 = −e1 − k2 e2 exactly,
    # whatever the road (u cancels the suspension forces). Reference x1r = A sin(ωt).
    vehicle = QuarterCarParameters()
    gains = AdaptiveParameters(k1=8.0, k2=5.0, r=0.0, theta_hat0=vehicle.theta)
    settings = SimulationSettings(tau=0.0, dt=1e-4, duration=2.0)
    result = simulate("adaptive", "bump", vehicle, gains, settings,
                      reference=Reference("0.01*sin(2*pi*t)"))
    m = np.array([[-gains.k1, 1.0], [-1.0, -gains.k2]])
    e0 = np.array([result.e1[0], result.e2[0]])
    assert e0[1] == pytest.approx(-0.01 * 2 * np.pi)  # e2(0) = −ẋ1r(0)
    expected = np.array([(expm(m * t) @ e0)[0] for t in result.t[::100]])
    # The zero-order hold of the command costs O(dt) against the continuous law.
    assert relative_error(result.e1[::100], expected) < 5e-3


def test_oracle_equals_estimate_when_estimate_is_exact():
    vehicle = QuarterCarParameters()
    gains = AdaptiveParameters(r=0.0, theta_hat0=vehicle.theta)
    settings = SimulationSettings(duration=2.0)
    a = simulate("adaptive", "bump", vehicle, gains, settings)
    b = simulate("adaptive", "bump", vehicle, gains.replace(e2_theta="true"), settings)
    np.testing.assert_allclose(a.sprung_acc, b.sprung_acc, rtol=1e-12, atol=1e-12)
    c = simulate("adaptive", "bump", vehicle, AdaptiveParameters(r=0.0, e2_theta="true"),
                 settings)
    assert not np.allclose(a.sprung_acc, c.sprung_acc)


def test_projection_keeps_estimate_in_bounds():
    gains = AdaptiveParameters(r=1.0)  # absurdly fast adaptation: it must hit the bounds
    result = simulate("adaptive-nocomp", "bump", controller_params=gains,
                      settings=SimulationSettings(duration=2.0))
    assert result.theta_hat.min() >= gains.theta_min
    assert result.theta_hat.max() <= gains.theta_max
    on_bound = np.isclose(result.theta_hat, gains.theta_min) | np.isclose(
        result.theta_hat, gains.theta_max)
    assert on_bound.any()


def test_divergence_is_a_result():
    # Without compensation, high gains and a long delay the loop is unstable.
    gains = AdaptiveParameters(k1=60.0, k2=60.0)
    settings = SimulationSettings(tau=0.05, duration=5.0)
    result = simulate("adaptive-nocomp", "bump", controller_params=gains, settings=settings)
    assert result.diverged and 1.0 < result.diverged_at < 5.0
    assert result.t.size == round(result.diverged_at / settings.dt)
    assert all(v is None for v in result.metrics().values())
    assert result.constraints() == {"tire_load": False, "suspension_travel": False}


def test_table3_passive_bump_within_one_percent():
    # Published value (Table 3): 0.7868 m/s².
    result = simulate("passive", "bump")
    assert result.metrics()["rms_sprung_acc"] == pytest.approx(0.7868, rel=0.01)


def test_bad_arguments():
    with pytest.raises(ValueError, match="backend must be one of"):
        simulate("passive", "bump", backend="fortran")
    with pytest.raises(ValueError, match="e2_theta must be one of 'estimate', 'true'"):
        simulate("adaptive", "bump", controller_params=AdaptiveParameters(e2_theta="maybe"))
    with pytest.raises(ValueError, match="reference: unknown name 'x'"):
        Reference("x + t")
    import sympy as sp
    with pytest.raises(ValueError, match="reference may depend on t only"):
        Reference(sp.Symbol("x") + 1)  # a sympy expression from trusted code
    with pytest.raises(ValueError, match="controller must be one of"):
        simulate("pid", "bump")
    with pytest.raises(ValueError, match="road must be one of"):
        simulate("passive", "cobbles")


def test_result_plot():
    result = simulate("adaptive", "bump", settings=SimulationSettings(duration=1.5))
    from workbench.paper.figures import plot_result
    fig = plot_result(result)
    assert len(fig.axes) == 4


def test_python_overflow_is_divergence_like_the_compiled_backends():
    # Python's float ** raises OverflowError where C gives inf: the same divergence.

    vehicle = QuarterCarParameters(k_u=1e10, m_u=1e-3, m_s=1e-3)
    gains = AdaptiveParameters(k1=1e6, k2=1e6, theta_min=1, theta_max=1e3, theta_hat0=1)
    settings = SimulationSettings(duration=1.5, dt=1e-2, tau=0.0)
    results = [simulate("adaptive", "bump", vehicle, gains, settings, backend=b)
               for b in ("python", "casadi", "c")]
    assert all(r.diverged for r in results)
    assert len({r.diverged_at for r in results}) == 1 and len({r.t.size for r in results}) == 1


def test_warnings_name_what_makes_a_run_doubtful():

    short = SimulationSettings(duration=0.01)
    assert simulate("adaptive", "bump", settings=short).warnings() == []
    warned = simulate("adaptive", "bump", QuarterCarParameters(m_s=600), settings=short).warnings()
    assert len(warned) == 1 and "outside [theta_min, theta_max]" in warned[0]
    assert simulate("passive", "bump", QuarterCarParameters(m_s=600),
                    settings=short).warnings() == []
    late = simulate("adaptive-nocomp", "bump", settings=SimulationSettings(tau=0.06,
                                                                           duration=0.1))
    assert any("beyond the delay margin 0.0522" in w for w in late.warnings())
    # A hard bump on a soft tyre lifts the wheel off the road.

    lifted = simulate("passive", Bump(height=0.3), QuarterCarParameters(k_u=3e5),
                      settings=SimulationSettings(duration=1.5))
    assert any(w.startswith("tyre lift-off from t = 1.") for w in lifted.warnings())


def test_road_shorter_than_the_run_is_reported():
    from workbench.roads.profiles import IsoRoad
    result = simulate("passive", IsoRoad("C", period=1.0),
                      settings=SimulationSettings(duration=2.0, dt=1e-3))
    assert any("repeats itself every 1 s" in w for w in result.warnings())


@pytest.mark.parametrize("text", ["min(t, 0.5)*0.01", "0.01*abs(t - 1)",
                                  "0.001*max(t, 0.2, 0.3)"])
def test_kinked_references_evaluate_elementwise(text):

    t = np.linspace(0, 2, 9)
    x, xd, xdd = Reference(text).evaluate(t)
    f = {"min(t, 0.5)*0.01": lambda t: 0.01 * np.minimum(t, 0.5),
         "0.01*abs(t - 1)": lambda t: 0.01 * np.abs(t - 1),
         "0.001*max(t, 0.2, 0.3)": lambda t: 0.001 * np.maximum(t, 0.3)}[text]
    np.testing.assert_allclose(x, f(t), rtol=1e-12, atol=1e-15)
    assert np.all(xdd == 0) and np.all(np.isfinite(xd))


def test_non_finite_references_are_refused():

    with pytest.raises(ValueError, match=r"^reference: x1r\(t\) is not a finite real number"
                                         r" at t = 0 s"):
        Reference("log(t)").evaluate(np.linspace(0, 1, 3))
    with pytest.raises(ValueError, match="its first derivative"):
        Reference("sqrt(t)").evaluate(np.linspace(0, 1, 3))


@pytest.mark.parametrize("signum, status", [("SIGINT", 130), ("SIGTERM", 143)])
def test_an_interrupt_during_a_long_python_run_is_one_line(signum, status, monkeypatch,
                                                           capsys):
    # Ctrl-C (or SIGTERM) in the middle of a 100 s run on the reference backend: the
    # step sends it to the process itself at its 1000th call, so nothing here depends on
    # the machine's speed.
    import signal

    from workbench.cli import main
    from workbench.codegen import lowering
    real = lowering.step_function
    calls = []

    def stepping(loop):
        step = real(loop)

        def counted(*args):
            calls.append(None)
            if len(calls) == 1000:
                signal.raise_signal(getattr(signal, signum))
            return step(*args)
        return counted

    monkeypatch.setattr(lowering, "step_function", stepping)
    assert main(["simulate", "--duration", "100", "--json"]) == status
    out, err = capsys.readouterr()
    assert out == "" and err == f"error: interrupted ({signum})\n"
    assert 1000 <= len(calls) < 1_000_000  # stopped at once, not at the end of the run


def test_the_former_keywords_still_work_and_warn():
    # One vocabulary: plant_params / controller_params (as ClosedLoop names them); the
    # former vehicle= / gains= warn and give the same run for a release.
    from workbench.controllers.adaptive import AdaptiveParameters
    from workbench.core.params import SimulationSettings
    from workbench.models.quarter_car_declaration import QuarterCarParameters
    settings = SimulationSettings(duration=0.05)
    v, g = QuarterCarParameters(m_s=300.0), AdaptiveParameters(k1=12.0)
    new = simulate("adaptive", "bump", plant_params=v, controller_params=g, settings=settings)
    with pytest.warns(DeprecationWarning, match="vehicle= is deprecated, use plant_params="):
        with pytest.warns(DeprecationWarning, match="gains= is deprecated"):
            old = simulate("adaptive", "bump", vehicle=v, gains=g, settings=settings)
    np.testing.assert_array_equal(new.sprung_acc, old.sprung_acc)
    assert new.plant_params == v and new.controller_params == g
    with pytest.raises(ValueError, match="give plant_params only"):
        simulate("adaptive", "bump", plant_params=v, vehicle=v, settings=settings)


def test_the_results_former_attributes_warn_and_it_is_frozen():
    import dataclasses

    from workbench.core.params import SimulationSettings
    result = simulate("adaptive", "bump", settings=SimulationSettings(duration=0.05))
    with pytest.warns(DeprecationWarning, match="vehicle is deprecated, use plant_params"):
        assert result.vehicle == result.plant_params
    with pytest.warns(DeprecationWarning, match="gains is deprecated, use controller_params"):
        assert result.gains == result.controller_params
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.t = None
    assert result == result and result != simulate("adaptive", "bump",
                                                   settings=result.settings)  # identity

import math
from dataclasses import fields

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from workbench.controllers.adaptive import ADAPTIVE_RANGES, AdaptiveParameters
from workbench.core.params import SETTINGS_RANGES, SimulationSettings, delay_steps
from workbench.models.quarter_car_declaration import QUARTER_CAR_RANGES, QuarterCarParameters


def test_defaults_are_table1():
    v = QuarterCarParameters()
    assert (v.m_s, v.m_u, v.k_s, v.delta_s, v.k_u, v.c_u) == (324, 45, 20000, 2000, 180000, 500)
    assert v.theta == pytest.approx(1 / 324)


@pytest.mark.parametrize("field", ["m_s", "m_u", "k_s", "k_u", "g", "z_max"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf"), 1e308])
def test_vehicle_rejects_nonpositive_and_huge(field, value):
    with pytest.raises(ValueError, match=rf"^{field} must be in [\[(]"):
        QuarterCarParameters(**{field: value})


@pytest.mark.parametrize("field", ["delta_s", "c_s", "c_u"])
def test_vehicle_rejects_negative_damping(field):
    with pytest.raises(ValueError, match=rf"^{field} must be in \[0, "):
        QuarterCarParameters(**{field: -1.0})


def test_gains_theta_bounds_order():
    with pytest.raises(ValueError, match="theta_min must be < theta_max"):
        AdaptiveParameters(theta_min=0.004, theta_max=0.004)
    with pytest.raises(ValueError, match="theta_hat0 must lie in"):
        AdaptiveParameters(theta_hat0=0.01)
    with pytest.raises(ValueError, match=r"^k1 must be in \(0, 1e\+06\] 1/s"):
        AdaptiveParameters(k1=0)
    with pytest.raises(ValueError, match=r"^r must be in \[0, 1000\]"):
        AdaptiveParameters(r=-1e-6)


def test_default_gains_bracket_true_theta():
    g, v = AdaptiveParameters(), QuarterCarParameters()
    assert g.theta_min < v.theta < g.theta_max
    assert g.theta_hat0 != v.theta  # the estimate has something to learn


def test_settings_delay_and_steps():
    s = SimulationSettings()
    assert s.control_period == s.dt
    assert delay_steps(s) == 100 and s.steps == 50_000
    s = SimulationSettings(dt=1e-4, control_period=5e-4, tau=0.01, duration=1.0)
    assert delay_steps(s) == 20 and s.steps_per_control == 5
    assert delay_steps(SimulationSettings(tau=0.0)) == 0


@pytest.mark.parametrize("kwargs, message", [
    ({"tau": -0.01}, "tau must be in \\[0, 1000\\] s"),
    ({"tau": 1e308}, "tau must be in"),
    ({"duration": 1e308}, "duration must be in"),
    ({"tau": 0.01005}, "tau must be >= 0 and a whole multiple of control_period"),
    ({"dt": 0.0}, "dt must be in"),
    ({"dt": -1e-4}, "dt must be in"),
    ({"control_period": 1.5e-4}, "control_period must be a whole multiple"),
    ({"duration": 0.0}, "duration must be in"),
    ({"duration": 1.00005}, "duration must be a whole multiple"),
])
def test_settings_reject(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SimulationSettings(**kwargs)


def test_frozen():
    with pytest.raises(AttributeError):
        QuarterCarParameters().m_s = 1.0  # type: ignore[misc]


def test_numpy_numbers_accepted_and_strings_rejected():
    assert QuarterCarParameters(m_s=np.int64(324)).m_s == 324.0
    assert isinstance(QuarterCarParameters(m_s=np.float32(300)).m_s, float)
    with pytest.raises(ValueError, match="theta_hat0 must be a real number"):
        AdaptiveParameters(theta_hat0="0.003")


def test_long_fine_runs_are_whole_multiples():
    # n·dt rounding grows with n: the test is on the ratio.
    assert SimulationSettings(dt=1e-5, duration=100.0).steps == 10_000_000
    assert SimulationSettings(dt=2e-5, control_period=2e-5, duration=1000.0,
                              tau=0.01).steps == 50_000_000


def test_size_caps():
    with pytest.raises(ValueError, match="tau/control_period must be <="):
        SimulationSettings(tau=1000.0, dt=1e-5)
    with pytest.raises(ValueError, match="duration/dt must be <="):
        SimulationSettings(duration=1e6, dt=1e-3)


# --- properties over the whole parameter space -------------------------------------------




#: Any float a user could type, the hostile ones included.
ANY_FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                      st.sampled_from([0.0, -0.0, 1e-300, 5e-324, 1e308, -1e308]))


def _inside(interval, value):
    return (value > interval.low if interval.open_low else value >= interval.low) \
        and value <= interval.high


@pytest.mark.parametrize("cls, ranges", [(QuarterCarParameters, QUARTER_CAR_RANGES),
                                         (AdaptiveParameters, ADAPTIVE_RANGES)])
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_any_value_is_accepted_inside_its_range_or_refused_naming_the_field(cls, ranges,
                                                                              data):
    name = data.draw(st.sampled_from([f.name for f in fields(cls)]))
    value = data.draw(ANY_FLOAT)
    try:
        obj = cls(**{name: value})
    except ValueError as exc:
        assert str(exc).startswith(name) or "theta" in str(exc), exc
        assert "\n" not in str(exc)
        return
    assert _inside(ranges[name], getattr(obj, name))


@settings(max_examples=60, deadline=None)
@given(dt=ANY_FLOAT, tau=ANY_FLOAT, duration=ANY_FLOAT)
def test_settings_accept_or_refuse_naming_a_field(dt, tau, duration):
    try:
        s = SimulationSettings(dt=dt, tau=tau, duration=duration)
    except ValueError as exc:
        assert str(exc).split()[0].split("/")[0] in SETTINGS_RANGES, exc
        return
    assert s.steps >= 1 and delay_steps(s) >= 0


def _log_uniform(interval):
    low = interval.low if interval.low > 0 else interval.high * 1e-12
    return st.floats(min_value=math.log10(low), max_value=math.log10(interval.high)) \
        .map(lambda e: 10.0 ** e)




@pytest.mark.slow
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_valid_parameters_run_or_report_divergence(data):
    """Anywhere in the allowed space a run ends normally: finite samples, or divergence
    with its time — never an exception, never a silent non-finite number."""
    from workbench.sim.simulation import simulate
    vehicle = QuarterCarParameters(**{n: data.draw(_log_uniform(r)) for n,
                                      r in QUARTER_CAR_RANGES.items()
                         if n in ("m_s", "m_u", "k_s", "k_u", "c_s", "delta_s")})
    low = data.draw(_log_uniform(ADAPTIVE_RANGES["theta_min"]))
    high = low * data.draw(st.floats(1.01, 100.0))
    if high > ADAPTIVE_RANGES["theta_max"].high:
        low, high = ADAPTIVE_RANGES["theta_max"].high / 10, ADAPTIVE_RANGES["theta_max"].high
    gains = AdaptiveParameters(k1=data.draw(_log_uniform(ADAPTIVE_RANGES["k1"])),
                            k2=data.draw(_log_uniform(ADAPTIVE_RANGES["k2"])),
                            r=data.draw(_log_uniform(ADAPTIVE_RANGES["r"])),
                            theta_min=low, theta_max=high, theta_hat0=low)
    run = SimulationSettings(dt=1e-3, tau=data.draw(st.sampled_from([0.0, 0.002, 0.01])),
                             duration=1.3)
    result = simulate(data.draw(st.sampled_from(["passive", "adaptive", "adaptive-nocomp"])),
                      "bump", vehicle, gains, run)
    if result.diverged:
        assert 0 < result.diverged_at <= run.duration
        assert result.metrics()["rms_sprung_acc"] is None or not result.diverged
    else:
        assert np.all(np.isfinite(result.sprung_acc)) and result.t.size == run.steps


def test_as_dict_is_the_former_name_of_to_dict():
    # One name for one conversion (to_dict, as the analysis results); the old one warns.
    from workbench.core.params import SimulationSettings
    settings = SimulationSettings(duration=2.0)
    with pytest.warns(DeprecationWarning, match=r"as_dict\(\) is deprecated, use to_dict\(\)"):
        assert settings.as_dict() == settings.to_dict()
    assert settings.to_dict()["duration"] == 2.0

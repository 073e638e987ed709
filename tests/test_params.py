import pytest

from workbench.params import ControllerGains, SimulationSettings, Vehicle, delay_steps


def test_defaults_are_table1():
    v = Vehicle()
    assert (v.m_s, v.m_u, v.k_s, v.delta_s, v.k_u, v.c_u) == (324, 45, 20000, 2000, 180000, 500)
    assert v.theta == pytest.approx(1 / 324)


@pytest.mark.parametrize("field", ["m_s", "m_u", "k_s", "k_u", "g", "z_max"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_vehicle_rejects_nonpositive(field, value):
    with pytest.raises(ValueError, match=rf"^{field} must be > 0"):
        Vehicle(**{field: value})


@pytest.mark.parametrize("field", ["delta_s", "c_s", "c_u"])
def test_vehicle_rejects_negative_damping(field):
    with pytest.raises(ValueError, match=rf"^{field} must be >= 0"):
        Vehicle(**{field: -1.0})


def test_gains_theta_bounds_order():
    with pytest.raises(ValueError, match="theta_min must be < theta_max"):
        ControllerGains(theta_min=0.004, theta_max=0.004)
    with pytest.raises(ValueError, match="theta_hat0 must lie in"):
        ControllerGains(theta_hat0=0.01)
    with pytest.raises(ValueError, match=r"^k1 must be > 0"):
        ControllerGains(k1=0)
    with pytest.raises(ValueError, match=r"^r must be >= 0"):
        ControllerGains(r=-1e-6)


def test_default_gains_bracket_true_theta():
    g, v = ControllerGains(), Vehicle()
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
    ({"tau": -0.01}, "tau must be >= 0"),
    ({"tau": 0.01005}, "tau must be >= 0 and a whole multiple of control_period"),
    ({"dt": 0.0}, "dt must be > 0"),
    ({"dt": -1e-4}, "dt must be > 0"),
    ({"control_period": 1.5e-4}, "control_period must be a whole multiple"),
    ({"duration": 0.0}, "duration must be > 0"),
    ({"duration": 1.00005}, "duration must be a whole multiple"),
])
def test_settings_reject(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SimulationSettings(**kwargs)


def test_frozen():
    with pytest.raises(AttributeError):
        Vehicle().m_s = 1.0  # type: ignore[misc]


def test_numpy_numbers_accepted_and_strings_rejected():
    import numpy as np
    assert Vehicle(m_s=np.int64(324)).m_s == 324.0
    assert isinstance(Vehicle(m_s=np.float32(300)).m_s, float)
    with pytest.raises(ValueError, match="theta_hat0 must be a real number"):
        ControllerGains(theta_hat0="0.003")


def test_long_fine_runs_are_whole_multiples():
    # n·dt rounding grows with n: the test is on the ratio.
    assert SimulationSettings(dt=1e-5, duration=100.0).steps == 10_000_000
    assert SimulationSettings(dt=2e-5, control_period=2e-5, duration=1000.0,
                              tau=0.01).steps == 50_000_000


def test_size_caps():
    with pytest.raises(ValueError, match="tau/control_period must be <="):
        SimulationSettings(tau=1e6)
    with pytest.raises(ValueError, match="duration/dt must be <="):
        SimulationSettings(duration=1e12)

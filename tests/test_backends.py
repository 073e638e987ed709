"""The three backends agree with each other (1e-9 relative) on every Table 3 scenario."""

import numpy as np
import pytest

from workbench.controllers.adaptive import AdaptiveParameters
from workbench.core.params import SimulationSettings
from workbench.explore.scenarios import scenarios
from workbench.sim.simulation import simulate

SIGNALS = ("z_s", "zdot_s", "z_u", "zdot_u", "u", "u_applied", "theta_hat", "e1", "e2",
           "sprung_acc", "tire_load")


def assert_agree(a, b, rtol=1e-9):
    assert a.t.size == b.t.size and a.diverged == b.diverged
    for name in SIGNALS:
        x, y = getattr(a, name), getattr(b, name)
        scale = max(np.max(np.abs(x)), 1e-300)
        assert np.max(np.abs(x - y)) <= rtol * scale, name
    # The final state may have decayed to ~1e-11: compare it on the run's own scale.
    scale = [np.max(np.abs(getattr(a, n))) for n in ("z_s", "zdot_s", "z_u", "zdot_u")]
    assert np.all(np.abs(a.final_state - b.final_state) <= rtol * np.array(scale))
    for key, value in a.metrics().items():
        if value is not None:
            assert b.metrics()[key] == pytest.approx(value, rel=rtol, abs=1e-15), key


@pytest.mark.slow
@pytest.mark.parametrize("road", ["bump", "iso-c"])
@pytest.mark.parametrize("controller", ["passive", "adaptive", "adaptive-nocomp"])
def test_backends_agree_on_table3(road, controller):
    road_obj, settings = scenarios()[road]  # the durations of Table 3
    reference = simulate(controller, road_obj, settings=settings, backend="python")
    for backend in ("casadi", "c"):
        assert_agree(reference, simulate(controller, road_obj, settings=settings,
                                         backend=backend))


@pytest.mark.parametrize("backend", ["casadi", "c"])
def test_backends_agree_with_held_commands_reference_and_oracle(backend):
    settings = SimulationSettings(control_period=5e-4, duration=2.0)
    kwargs = dict(controller_params=AdaptiveParameters(e2_theta="true"), settings=settings,
                  reference="0.01*sin(2*pi*t)")
    assert_agree(simulate("adaptive", "bump", **kwargs, backend="python"),
                 simulate("adaptive", "bump", **kwargs, backend=backend))


@pytest.mark.parametrize("backend", ["casadi", "c"])
def test_backends_agree_with_a_partial_last_period(backend):
    # 1.0003 s is 10003 steps: the last control period (5 steps) is cut after 3.
    settings = SimulationSettings(control_period=5e-4, duration=1.0003)
    assert_agree(simulate("adaptive", "bump", settings=settings),
                 simulate("adaptive", "bump", settings=settings, backend=backend))


@pytest.mark.parametrize("backend", ["casadi", "c"])
def test_backends_agree_on_divergence(backend):
    gains = AdaptiveParameters(k1=60.0, k2=60.0)
    settings = SimulationSettings(tau=0.05, duration=5.0)
    a = simulate("adaptive-nocomp", "bump", controller_params=gains, settings=settings)
    b = simulate("adaptive-nocomp", "bump", controller_params=gains, settings=settings,
                 backend=backend)
    assert a.diverged and b.diverged and a.diverged_at == b.diverged_at
    assert_agree(a, b, rtol=1e-6)  # diverging: relative agreement degrades as it grows


def test_no_delay_and_unknown_backend():
    settings = SimulationSettings(tau=0.0, duration=1.5)
    assert_agree(simulate("adaptive", "bump", settings=settings),
                 simulate("adaptive", "bump", settings=settings, backend="c"))
    with pytest.raises(ValueError, match="backend must be one of 'python', 'casadi', 'c'"):
        simulate("adaptive", "bump", backend="gpu")


def test_casadi_runs_in_chunks_that_join_exactly(monkeypatch):
    """Chunk boundaries (state carried between calls) do not change a sample, also with a
    partial last control period and a divergence inside a later chunk."""
    from workbench.sim import backends
    monkeypatch.setattr(backends, "CASADI_CHUNK_STEPS", 700)  # many chunks, odd size
    settings = SimulationSettings(dt=1e-4, control_period=3e-4, tau=0.0099, duration=1.5001)
    assert_agree(simulate("adaptive", "bump", settings=settings, backend="python"),
                 simulate("adaptive", "bump", settings=settings, backend="casadi"))
    gains = AdaptiveParameters(k1=60.0, k2=60.0)
    diverging = SimulationSettings(tau=0.05, duration=2.0)
    a = simulate("adaptive", "bump", controller_params=gains, settings=diverging, backend="python")
    b = simulate("adaptive", "bump", controller_params=gains, settings=diverging, backend="casadi")
    assert a.diverged and b.diverged and a.diverged_at == b.diverged_at
    assert_agree(a, b)

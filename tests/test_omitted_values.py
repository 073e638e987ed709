"""The choices the paper leaves open, recomputed."""

import pytest

from workbench.core.params import SimulationSettings
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.paper.omitted_values import (
    damping_digit_study,
    expected_passive_rms_acc,
    iso_speed_for_passive_rms,
)
from workbench.paper.published import TABLE3
from workbench.roads.profiles import DEFAULT_ISO_DURATION, DEFAULT_ISO_SPEED, IsoRoad
from workbench.sim.simulation import simulate


def test_c_s_digit_is_the_only_one_within_one_percent():
    study = damping_digit_study(digits=(1, 2))
    assert QuarterCarParameters().c_s == 1000.0
    assert study[1000.0] == pytest.approx(TABLE3["bump"]["passive"], rel=0.01)
    assert abs(study[2000.0] / TABLE3["bump"]["passive"] - 1) > 0.05


def test_default_speed_is_the_analysis_rounded():
    speed = iso_speed_for_passive_rms()
    assert round(speed) == DEFAULT_ISO_SPEED
    # The analysis is what it says: at that speed the expected passive RMS is Table 3's.
    assert expected_passive_rms_acc(IsoRoad("C", speed=speed)) == pytest.approx(
        TABLE3["iso-c"]["passive"], rel=1e-6)


def test_expected_rms_grows_like_root_speed():
    a = expected_passive_rms_acc(IsoRoad("C", speed=10.0))
    b = expected_passive_rms_acc(IsoRoad("C", speed=40.0))
    # Not exactly 2: the band [n_min·v, n_max·v] moves with v.
    assert b / a == pytest.approx(2.0, rel=0.05)


@pytest.mark.slow
def test_simulated_passive_c_road_agrees_with_the_linear_prediction():
    values = []
    for seed in (1, 2, 3, 4):
        result = simulate("passive", IsoRoad("C", seed=seed),
                          settings=SimulationSettings(duration=DEFAULT_ISO_DURATION))
        values.append(result.metrics()["rms_sprung_acc"])
    mean = sum(values) / len(values)
    assert mean == pytest.approx(expected_passive_rms_acc(IsoRoad("C")), rel=0.06)

"""All the margins of the loop broken at the actuator (MATLAB's allmargin): against
python-control on the Padé and the delay-free loop, against python-control's own
frequency-sweep search, and consistent with the exact delay margin."""

import json
import math

import control
import numpy as np
import pytest

from workbench.cli import main
from workbench.closed_loop import ClosedLoop
from workbench.lti.linear_loop import linearize, pade_delay, pade_window_integral
from workbench.lti.margins import delay_margin, loop_at_actuator, loop_margins

CONTROLLERS = ("adaptive", "adaptive-nocomp", "skyhook", "lqr")


@pytest.fixture(scope="module")
def loops():
    return {c: linearize(ClosedLoop.build(c)) for c in CONTROLLERS}


@pytest.fixture(scope="module")
def margins(loops):
    return {c: loop_margins(lin) for c, lin in loops.items()}


def _plant_tf(linear):
    """G = K (sI − A)⁻¹ b as a python-control transfer function."""
    return control.ss2tf(control.ss(linear.a, linear.b[:, None], linear.k[None, :], 0.0))


def _pade_loop(linear, order):
    """L = −P(s)·G(s)/(1 − k_I·W(s)), P and W the Padé delay and window (control.pade),
    assembled with python-control's algebra (not loop_at_actuator)."""
    num, den = pade_delay(linear.tau, order)
    wnum, wden = pade_window_integral(linear.tau, order)
    window = control.feedback(control.tf([1.0], [1.0]), linear.k_i * control.tf(wnum, wden),
                              sign=1)  # 1/(1 − k_I W)
    return -control.tf(num, den) * _plant_tf(linear) * window


def _matched(ours, theirs, rel):
    """Every one of ``theirs`` has one of ``ours`` within ``rel``."""
    for value in theirs:
        assert min(abs(v / value - 1) for v in ours) < rel, (value, ours)


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_against_python_control_on_the_pade_loop(loops, margins, controller):
    # Padé of order 6: its phase error is ~(6!)²/(12!·13!)·(ωτ)^13 < 3e-7 rad for
    # ωτ < 3 (ω < 300 rad/s), ~1e-16 at the gain crossovers (ωτ < 0.6).
    with np.errstate(over="ignore"):  # python-control's polynomials at large ω
        gm, pm, _, wpc, wgc, _ = control.stability_margins(_pade_loop(loops[controller], 6),
                                                           returnall=True)
    ours = margins[controller]
    keep = (wpc > 0) & (wpc < 300)
    assert keep.sum() >= 1
    _matched([g["omega"] for g in ours["gain_margins"]], wpc[keep], 1e-6)
    _matched([g["gain"] for g in ours["gain_margins"]], gm[keep], 1e-6)
    assert len(wgc) == len(ours["phase_margins"])  # every gain crossover, no more
    np.testing.assert_allclose([p["omega"] for p in ours["phase_margins"]], np.sort(wgc),
                               rtol=1e-7)
    np.testing.assert_allclose([p["phase_deg"] for p in ours["phase_margins"]],
                               pm[np.argsort(wgc)], rtol=0, atol=1e-6)
    low = [g for g in ours["gain_margins"] if g["omega"] < 300]
    assert len(low) == keep.sum()


def test_against_python_control_on_the_delay_free_loop():
    linear = linearize(ClosedLoop.build("skyhook"), 1e-9)  # τ → 0: L = −G
    ours = loop_margins(linear, band=(1e-2, 1e5))
    gm, pm, _, wpc, wgc, _ = control.stability_margins(-_plant_tf(linear), returnall=True)
    assert len(wgc) == len(ours["phase_margins"]) >= 1
    np.testing.assert_allclose([p["phase_deg"] for p in ours["phase_margins"]],
                               pm[np.argsort(wgc)], atol=1e-5)
    finite = np.isfinite(gm) & (wpc > 0) & (wpc < 1e5)
    _matched([g["gain"] for g in ours["gain_margins"]], gm[finite], 1e-6)


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_against_python_controls_frequency_sweep(loops, margins, controller):
    # The exact-delay loop evaluated on a grid by python-control (G from its own state
    # space, the delay and window typed here), crossings found by ITS interpolation.
    linear = loops[controller]
    omega = np.geomspace(0.5, 300.0, 3000)
    g = control.frequency_response(control.ss(linear.a, linear.b[:, None],
                                              linear.k[None, :], 0.0), omega).complex
    s = 1j * omega
    z = np.exp(-s * linear.tau)
    data = -z * np.ravel(g) / (1 - linear.k_i * (1 - z) / s)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(control.frd(data, omega),
                                                       returnall=True, method="frd")
    ours = margins[controller]
    in_range = [p for p in ours["phase_margins"] if 0.5 < p["omega"] < 300]
    assert len(in_range) == len(wgc)
    np.testing.assert_allclose([p["omega"] for p in in_range], np.sort(wgc), rtol=1e-5)
    np.testing.assert_allclose([p["phase_deg"] for p in in_range], pm[np.argsort(wgc)],
                               atol=1e-3)
    _matched([m["gain"] for m in ours["gain_margins"]], gm, 1e-5)
    _matched([m["omega"] for m in ours["gain_margins"]], wpc, 1e-5)


@pytest.mark.parametrize("controller", ["adaptive-nocomp", "skyhook", "lqr"])
def test_delay_margin_from_phase_margin_is_the_exact_one(loops, margins, controller):
    # Without a window (k_I = 0) a delay at the actuator is the loop's delay: τ + PM_i/ω_i
    # is the exact crossing delay at ω_i, for every crossing.
    linear = loops[controller]
    assert linear.k_i == 0
    exact = delay_margin(linear)
    crossings = {round(c["omega"], 6): c["tau"] for c in exact.crossings}
    phases = margins[controller]["phase_margins"]
    assert len(phases) == len(crossings)
    for p in phases:
        assert linear.tau + p["delay_margin"] == pytest.approx(
            crossings[round(p["omega"], 6)], rel=1e-9)
    assert linear.tau + margins[controller]["actuator_delay_margin"] == pytest.approx(
        exact.delay_margin, rel=1e-9)


def _rightmost_pade_pole(linear, extra: float = 0.0, gain: float = 1.0) -> float:
    loop = gain * _pade_loop(linear, 10)
    if extra:
        loop = loop * control.tf(*control.pade(extra, 10))
    return float(np.max(control.feedback(loop, 1).poles().real))


def test_compensated_loop_margins_by_closed_loop_poles(loops, margins):
    # With the window (k_I ≠ 0) the actuator delay margin is an extra delay the controller
    # does not know: the closed loop's rightmost root crosses the axis there (Padé poles
    # on either side), and at its frequency 1 + L·e^{−jωΔ} = 0.
    linear, ours = loops["adaptive"], margins["adaptive"]
    delta, w = ours["actuator_delay_margin"], ours["actuator_delay_margin_frequency"]
    assert linear.k_i != 0 and 0 < delta < delay_margin(linear).delay_margin
    assert abs(1 + complex(loop_at_actuator(linear, 1j * w, extra_delay=delta)[0])) < 1e-9
    assert _rightmost_pade_pole(linear, 0.98 * delta) < 0 < _rightmost_pade_pole(
        linear, 1.02 * delta)
    # The gain margin closest to 0 dB: the loop gain times GM(1 ± 1 %) straddles the axis.
    gm = ours["gain_margin"]
    assert _rightmost_pade_pole(linear, gain=0.99 * gm) < 0 < _rightmost_pade_pole(
        linear, gain=1.01 * gm)


def test_margin_command_json_and_text(capsys):
    assert main(["margin", "--controller", "adaptive,passive", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    adaptive = doc["margins"]["adaptive"]
    assert adaptive["delay_margin"] == pytest.approx(0.13452, rel=1e-4)  # the exact one
    loop = adaptive["loop_margins"]
    assert loop["stable"] is True and loop["band"] == [0.01, 10000.0]
    assert loop["phase_margin"] == pytest.approx(64.25, abs=0.01)
    assert doc["margins"]["passive"]["loop_margins"]["reason"] == "passive"
    assert main(["margin", "--controller", "adaptive-nocomp"]) == 0
    text = capsys.readouterr().out
    assert "phase margins    60.52° at 25 rad/s (delay margin 0.04225 s)" in text
    assert main(["margin", "--omega-min", "10", "--omega-max", "1"]) == 2
    assert "omega_min and omega_max" in capsys.readouterr().err


def test_band_and_unstable_loop():
    linear = linearize(ClosedLoop.build("adaptive-nocomp"), 0.06)  # beyond 0.0522 s
    out = loop_margins(linear)
    assert out["stable"] is False and out["phase_margin"] < 0
    with pytest.raises(ValueError, match="band"):
        loop_margins(linear, band=(0.0, 1.0))
    assert math.isfinite(out["stability_margin"])

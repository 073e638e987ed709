"""ISO 2631-1 comfort: the Wk weighting against the standard's table, the discrete filter
against the analog one, the comfort metrics against closed forms and an independent
frequency-domain weighting, the comfort bands."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import sosfreqz

from workbench.sim.comfort import (
    MTVV_RATIO_LIMIT,
    TRANSIENT_LABEL,
    VDV_RATIO_LIMIT,
    basic_method_check,
    comfort_label,
    comfort_labels,
    weighting_available,
    wk_filter,
    wk_response,
    wk_sections,
)
from workbench.sim.metrics import METRIC_KEYS, mtvv_window_samples, weighted_reductions

# ISO 2631-1:1997 Table 3, Wk (× 1000) at the nominal one-third-octave frequencies [Hz],
# 35 of its 37 bands; the other two, where the filter rounds one unit high, below.
WK_TABLE = {0.1: 31.2, 0.125: 48.6, 0.16: 79.0, 0.2: 121, 0.25: 182, 0.315: 263,
            0.4: 352, 0.5: 418, 0.63: 459, 0.8: 477, 1.0: 482, 1.6: 494, 2.0: 531,
            2.5: 631, 3.15: 804, 4.0: 967, 5.0: 1039, 6.3: 1054, 8.0: 1036, 10.0: 988,
            12.5: 902, 20.0: 636, 25.0: 513, 31.5: 405, 40.0: 314, 50.0: 246, 63.0: 186,
            80.0: 132, 100.0: 88.7, 125.0: 54.0, 160.0: 28.5, 200.0: 15.2, 250.0: 7.90,
            315.0: 3.98, 400.0: 1.95}


def _half_unit(value: float) -> float:
    """Half a unit of the last of the table's three significant digits."""
    return 0.5 * 10.0 ** (math.floor(math.log10(value)) - 2)


@pytest.mark.parametrize("f, tabulated", sorted(WK_TABLE.items()))
def test_analog_wk_reproduces_the_standards_table(f, tabulated):
    got = 1000 * abs(complex(wk_response(f)))
    assert abs(got - tabulated) <= _half_unit(tabulated) * (1 + 1e-9), (f, got)


# The two bands the analog Wk does not round to: 484.55 and 768.70 against the printed 484
# and 768 (one unit of the last digit high, ~0.1 %; the README says so).
WK_TABLE_ONE_UNIT_HIGH = {1.25: 484, 16.0: 768}


def test_two_bands_round_one_unit_high_as_the_readme_says():
    for f, tabulated in WK_TABLE_ONE_UNIT_HIGH.items():
        got = 1000 * abs(complex(wk_response(f)))
        assert round(got) == tabulated + 1 and abs(got / tabulated - 1) < 2e-3, (f, got)
    assert len(WK_TABLE) + len(WK_TABLE_ONE_UNIT_HIGH) == 37
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "reproduced to its printed digits" not in readme
    assert "35 of its 37 bands" in readme and "1.25 Hz and 16 Hz" in readme


@pytest.mark.parametrize("f, tabulated", [(0.5, 0.418), (1.0, 0.482), (4.0, 0.967),
                                          (6.3, 1.054), (80.0, 0.132)])
def test_discrete_wk_reproduces_the_table_at_default_dt(f, tabulated):
    _, h = sosfreqz(wk_sections(1e-4), worN=[f], fs=1e4)
    assert abs(abs(h[0]) - tabulated) <= 0.0005 * (1 + 1e-9)


def test_discrete_wk_against_analog_over_the_band():
    f = np.geomspace(0.1, 100.0, 300)
    analog = np.abs(wk_response(f))
    for dt, bound in ((1e-4, 5e-4), (1e-3, 0.035)):  # the docstring's measured accuracy
        _, h = sosfreqz(wk_sections(dt), worN=f, fs=1 / dt)
        assert np.max(np.abs(np.abs(h) / analog - 1)) < bound, dt
    # Corners are exact by the pre-warping: the high-pass's −3 dB at f1 (with the others).
    _, h = sosfreqz(wk_sections(1e-3), worN=[0.4, 12.5], fs=1e3)
    np.testing.assert_allclose(np.abs(h), np.abs(wk_response([0.4, 12.5])), rtol=1e-3)


def test_coarse_dt_has_no_weighting():
    assert weighting_available(1e-4) and weighting_available(4.9e-3)
    assert not weighting_available(5e-3) and not weighting_available(0.0)
    with pytest.raises(ValueError, match=r"dt must be in \(0, 0.005\) s"):
        wk_sections(0.01)
    assert all(v is None for v in weighted_reductions(np.ones(10), 0.01).values())


def test_recurrence_as_documented_is_sosfilt():
    # The docstring's direct form II transposed, typed here as the C will be.
    rng = np.random.default_rng(3)
    x = rng.normal(size=3000)
    sos = wk_sections(1e-4)
    state = [[0.0, 0.0] for _ in sos]
    out = []
    for v in x:
        for (b0, b1, b2, _, a1, a2), w in zip(sos, state, strict=True):
            y = b0 * v + w[0]
            w[0] = b1 * v - a1 * y + w[1]
            w[1] = b2 * v - a2 * y
            v = y
        out.append(v)
    np.testing.assert_allclose(out, wk_filter(x, 1e-4), rtol=0, atol=1e-15)


@pytest.mark.parametrize("f", [0.5, 1.0, 4.0, 6.3, 16.0, 80.0])
def test_weighted_sinusoid_closed_forms(f):
    # A = 2 m/s² for 20 s at dt = 1e-4; over the last 10 s (whole cycles, the start-up of
    # the 0.4 Hz high-pass gone) the weighted signal is |Wk(f)|·A·sin(…): RMS |Wk|·A/√2,
    # mean fourth power (3/8)(|Wk|·A)⁴, 1 s running RMS |Wk|·A/√2, peak |Wk|·A.
    dt, amplitude = 1e-4, 2.0
    t = np.arange(200_000) * dt
    weighted = wk_filter(amplitude * np.sin(2 * np.pi * f * t), dt)
    tail = weighted[100_000:]
    a_w = abs(complex(wk_response(f))) * amplitude
    assert math.sqrt(np.mean(tail**2)) == pytest.approx(a_w / math.sqrt(2), rel=1e-3)
    assert np.mean(tail**4) == pytest.approx(3 / 8 * a_w**4, rel=4e-3)
    assert np.max(np.abs(tail)) == pytest.approx(a_w, rel=1e-3)
    reduced = weighted_reductions(amplitude * np.sin(2 * np.pi * f * t[100_000:]), dt)
    # The reductions are those of the weighted samples (here a fresh start, transient in).
    fresh = wk_filter(amplitude * np.sin(2 * np.pi * f * t[100_000:]), dt)
    assert reduced["weighted_sum_squares"] == pytest.approx(np.sum(fresh**2), rel=1e-12)
    assert reduced["weighted_sum_fourth"] == pytest.approx(np.sum(fresh**4), rel=1e-12)
    assert reduced["weighted_max_abs"] == np.max(np.abs(fresh))
    # The 1 s running mean square of the steady part: (1/L)∫ a_w² sin² over a window of
    # L = 1 s is a_w²·(1/2 − δ), |δ| ≤ |sin ωL|/(2ωL) (0 for whole half-cycles).
    n = mtvv_window_samples(dt)
    window = np.convolve(tail**2, np.ones(n), mode="valid") / n
    omega = 2 * np.pi * f
    bound = abs(math.sin(omega * 1.0)) / omega + 4e-3
    assert np.max(np.abs(window / (a_w**2 / 2) - 1)) <= bound
    assert reduced["weighted_window_max"] / n >= a_w**2 / 2 * (1 - bound)


def test_mtvv_window_by_direct_convolution():
    dt = 1e-3
    rng = np.random.default_rng(0)
    x = np.zeros(6000)
    x[2000:2600] = rng.normal(size=600)  # a 0.6 s burst: the window holds all of it
    a = wk_filter(x, dt)
    n = mtvv_window_samples(dt)
    direct = np.convolve(a * a, np.ones(n))[:a.size]  # sum of the last n squares, 0 before
    reduced = weighted_reductions(x, dt)
    assert reduced["weighted_window_max"] == pytest.approx(direct.max(), rel=1e-12)
    assert reduced["weighted_sum_squares"] == pytest.approx(np.sum(a * a), rel=1e-12)
    assert n == 1000 and mtvv_window_samples(0.7) == 1 and mtvv_window_samples(3e-4) == 3333


def test_comfort_bands_of_annex_c():
    assert comfort_labels(0.0) == ["not uncomfortable"]
    assert comfort_labels(0.3149) == ["not uncomfortable"]
    assert comfort_labels(0.315) == ["a little uncomfortable"]
    assert comfort_labels(0.55) == ["a little uncomfortable", "fairly uncomfortable"]
    assert comfort_labels(0.7) == ["fairly uncomfortable"]
    assert comfort_labels(1.3) == ["uncomfortable", "very uncomfortable"]
    assert comfort_labels(2.0) == ["very uncomfortable"]
    assert comfort_labels(2.2) == ["very uncomfortable", "extremely uncomfortable"]
    assert comfort_labels(3.0) == ["extremely uncomfortable"]
    assert comfort_label(0.9) == "fairly uncomfortable / uncomfortable"
    with pytest.raises(ValueError, match="weighted_rms"):
        comfort_labels(float("nan"))


def test_simulate_out_csv_acceptance(tmp_path, capsys, monkeypatch):
    """Issue 11's acceptance: the CSV's RMS is the JSON's; Wk RMS and VDV agree with an
    independent frequency-domain weighting of the CSV's column (analog Wk on its FFT)."""
    from workbench.cli import main
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "--controller", "adaptive", "--road", "bump", "--json",
                 "--out", "run.csv"]) == 0
    doc = json.loads(capsys.readouterr().out)
    with open("run.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    header = [h.split(" [")[0] for h in rows[0]]
    data = np.array(rows[1:], dtype=float)
    acc = data[:, header.index("sprung_acc")]
    t = data[:, header.index("t")]
    metrics = doc["metrics"]
    assert math.sqrt(np.mean(acc**2)) == pytest.approx(metrics["rms_sprung_acc"],
                                                        rel=1e-9, abs=0)
    dt = t[1] - t[0]
    n = acc.size
    padded = 8 * n  # zero-padded: the linear, not circular, convolution
    f = np.fft.rfftfreq(padded, dt)
    weighted = np.fft.irfft(np.fft.rfft(acc, padded) * wk_response(f), padded)[:n]
    assert metrics["wk_rms_sprung_acc"] == pytest.approx(
        math.sqrt(np.mean(weighted**2)), rel=0.02)
    assert metrics["vdv_sprung_acc"] == pytest.approx(
        (dt * np.sum(weighted**4)) ** 0.25, rel=0.02)
    assert set(METRIC_KEYS) == set(metrics)
    # A bump: the basic method is not sufficient (6.3.3), the band is withheld.
    band = doc["comfort"]
    assert band["rms_bands"] == comfort_labels(metrics["wk_rms_sprung_acc"])
    assert band["basic_method_sufficient"] is False and band["labels"] == []
    assert band["label"] == TRANSIENT_LABEL
    assert band["mtvv_ratio"] == pytest.approx(metrics["mtvv_sprung_acc"]
                                               / metrics["wk_rms_sprung_acc"], rel=1e-12)


def test_comfort_metrics_none_for_coarse_dt():
    from workbench.core.params import SimulationSettings
    from workbench.sim.metrics import comfort
    from workbench.sim.simulation import simulate
    result = simulate("passive", "bump", settings=SimulationSettings(dt=5e-3, duration=1.0))
    metrics = result.metrics()
    assert metrics["rms_sprung_acc"] is not None
    assert all(metrics[k] is None for k in ("wk_rms_sprung_acc", "vdv_sprung_acc",
                                            "mtvv_sprung_acc", "crest_factor_sprung_acc"))
    assert comfort(metrics, 1.0) is None


def test_coarse_dt_warns_why_the_comfort_metrics_are_null(capsys):
    from workbench.cli import main
    assert main(["simulate", "--road", "bump", "--dt", "0.005", "--duration", "0.5",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["metrics"]["wk_rms_sprung_acc"] is None and doc["comfort"] is None
    assert any("Nyquist" in w and "dt < 0.005 s" in w and "comfort" in w
               for w in doc["warnings"]), doc["warnings"]
    assert main(["simulate", "--road", "bump", "--duration", "0.5", "--json"]) == 0
    assert not [w for w in json.loads(capsys.readouterr().out)["warnings"] if "Nyquist" in w]


def test_basic_method_check_of_iso_2631_section_6_3_3():
    # The ratios and their limits: MTVV/a_w > 1.5 or VDV/(a_w·T^¼) > 1.75 is not sufficient.
    assert (MTVV_RATIO_LIMIT, VDV_RATIO_LIMIT) == (1.5, 1.75)
    ok = basic_method_check(1.0, 1.5, 1.75 * 16**0.25, 16.0)  # both at their limits
    assert ok["basic_method_sufficient"] and ok["reason"] is None
    assert ok["mtvv_ratio"] == 1.5 and ok["vdv_ratio"] == pytest.approx(1.75, rel=1e-15)
    mtvv = basic_method_check(1.0, 1.51, 1.0, 16.0)
    assert not mtvv["basic_method_sufficient"] and "MTVV/a_w = 1.51 > 1.5" in mtvv["reason"]
    vdv = basic_method_check(1.0, 1.0, 1.76 * 2.0, 16.0)
    assert not vdv["basic_method_sufficient"] and "VDV/(a_w·T^¼) = 1.76 > 1.75" in vdv["reason"]
    assert basic_method_check(0.0, 0.0, 0.0, 5.0)["basic_method_sufficient"]
    # A steady sinusoid: MTVV/a_w = 1, VDV/(a_w·T^¼) = (3/2)^¼ (4th over 2nd moment).
    sine = basic_method_check(1.0, 1.0, (1.5 * 10) ** 0.25, 10.0)
    assert sine["vdv_ratio"] == pytest.approx(1.5**0.25) and sine["basic_method_sufficient"]
    with pytest.raises(ValueError, match="duration"):
        basic_method_check(1.0, 1.0, 1.0, 0.0)


def test_the_bumps_label_does_not_follow_the_run_length():
    """Review: the bump's label went "fairly" → "a little" → "not uncomfortable" over
    2/5/20 s while VDV and MTVV stayed. Where 6.3.3 says the RMS underestimates, the band
    is withheld: the label is the same whatever the horizon beyond the transient."""
    from workbench.core.params import SimulationSettings
    from workbench.sim.metrics import comfort
    from workbench.sim.simulation import simulate
    bands = {}
    for duration in (5.0, 10.0):
        result = simulate("passive", "bump", settings=SimulationSettings(duration=duration))
        metrics = result.metrics()
        bands[duration] = comfort(metrics, duration)
        assert metrics["vdv_sprung_acc"] == pytest.approx(1.47, abs=0.01)
        assert metrics["mtvv_sprung_acc"] == pytest.approx(1.045, abs=0.01)
    five, ten = bands[5.0], bands[10.0]
    assert five["wk_rms_sprung_acc"] > 1.3 * ten["wk_rms_sprung_acc"]  # the RMS moves
    for band in (five, ten):
        assert band["basic_method_sufficient"] is False and band["label"] == TRANSIENT_LABEL
        assert band["labels"] == [] and band["mtvv_ratio"] > 1.5 and band["vdv_ratio"] > 1.75
    assert five["mtvv_ratio"] == pytest.approx(2.18, abs=0.01)
    assert five["vdv_ratio"] == pytest.approx(2.05, abs=0.01)
    # A stationary random road passes the test and keeps its band.
    metrics = {"wk_rms_sprung_acc": 0.8059, "mtvv_sprung_acc": 1.09, "vdv_sprung_acc": 2.292}
    steady = comfort(metrics, 20.0)
    assert steady["basic_method_sufficient"] and steady["labels"] == steady["rms_bands"]
    assert steady["label"] == "fairly uncomfortable / uncomfortable"


def test_compiled_weighting_is_sosfilt(rng):
    """wk_filter runs the recurrence as compiled C when a compiler is there: it must be
    scipy's sosfilt. Both are the same double operations in the same order, so they agree
    to rounding: 1e-12 of the largest output (the filter's gain is O(1), its poles well
    inside the unit circle, so rounding errors do not grow along the signal)."""
    from scipy.signal import sosfilt

    from workbench.sim.comfort import _sos_library
    if _sos_library() is None:
        pytest.skip("no C compiler: wk_filter is sosfilt itself")
    x = rng.standard_normal(50_000)
    for dt in (1e-4, 1e-3):
        expected = sosfilt(np.array(wk_sections(dt)), x)
        np.testing.assert_allclose(wk_filter(x, dt), expected, rtol=0,
                                   atol=1e-12 * np.max(np.abs(expected)))

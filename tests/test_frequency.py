"""Linearised loops against an independent solution; Padé; margins; Fig. 5; the claims."""

import json
from dataclasses import replace

import numpy as np
import pytest

from workbench.cli import main
from workbench.frequency import all_loops, linearize, pade_window_integral
from workbench.frequency_study import (
    DEFAULT_OMEGA,
    PADE_TOLERANCE,
    default_pade_order,
    fig3_data,
    fig5_data,
    pade_study,
    section31_findings,
)
from workbench.margins import delay_margin, rightmost_roots
from workbench.params import ControllerGains, SimulationSettings, Vehicle
from workbench.simulation import simulate


def independent_response(controller, omega, tau=0.01):
    """The equations of motion in the Laplace domain, typed here, solved for (Z_s, Z_u, U)."""
    v, g = Vehicle(), ControllerGains()
    s = 1j * omega
    z = np.exp(-s * tau)
    window = (1 - z) / s
    th = g.theta_hat0
    out = {"sprung_acc": [], "suspension_travel": [], "tire_load": []}
    for si, zi, wi in zip(s, z, window, strict=True):
        # Newton (Eq. 1) with road Q = 1.
        m = np.zeros((3, 3), complex)
        rhs = np.zeros(3, complex)
        susp = v.c_s * si + v.k_s
        m[0] = [v.m_s * si**2 + susp, -susp, -zi]
        m[1] = [-susp, v.m_u * si**2 + susp + v.c_u * si + v.k_u, zi]
        rhs[1] = v.c_u * si + v.k_u
        # Control law (Eq. 12) linearised by hand: u = susp·(Zs − Zu) + (−k1 s Zs − k2 e2 − Zs)/θ̂,
        # e2 = s Zs + k1 Zs + θ̂·W·U (compensation) — or u = 0 (passive).
        if controller == "passive":
            m[2] = [0, 0, 1]
        else:
            comp = th * wi if controller == "adaptive" else 0.0
            e2_zs = si + g.k1
            m[2] = [susp - (g.k1 * si + g.k2 * e2_zs + 1) / th, -susp,
                    -1 - g.k2 * comp / th]
        zs, zu, _ = np.linalg.solve(m, rhs)
        out["sprung_acc"].append(si**2 * zs)
        out["suspension_travel"].append(zs - zu)
        out["tire_load"].append((v.c_u * si + v.k_u) * (zu - 1))
    return {k: np.array(val) for k, val in out.items()}


@pytest.mark.parametrize("controller", ["passive", "adaptive", "adaptive-nocomp"])
def test_exact_response_matches_independent_solution(controller):
    omega = np.geomspace(0.5, 2000, 300)
    ours = linearize(controller).response(omega)
    theirs = independent_response(controller, omega)
    for name in ours:
        np.testing.assert_allclose(ours[name], theirs[name], rtol=1e-6)


def test_default_pade_order_is_within_one_percent():
    study = pade_study()
    n = default_pade_order(study)
    worst = max(per[o][n - 1] for per in study["errors"].values() for o in per)
    assert worst <= PADE_TOLERANCE
    below = max(per[o][n - 2] for per in study["errors"].values() for o in per)
    assert below > PADE_TOLERANCE  # the lowest such order
    data = fig3_data(pade_order=n)
    for c, per in data["exact"].items():
        for o, exact in per.items():
            assert np.max(np.abs(data["responses"][c][o] / exact - 1)) <= PADE_TOLERANCE


def test_statespace_matches_the_direct_formula_and_names_signals():
    loop = linearize("adaptive")
    ss = loop.statespace(6)
    assert list(ss.input_labels) == ["q", "qdot"]
    assert list(ss.output_labels) == ["sprung_acc", "suspension_travel", "tire_load"]
    omega = np.array([3.0, 30.0, 300.0])
    values = ss(1j * omega)  # outputs × inputs × frequencies
    per_metre = values[:, 0, :] + 1j * omega * values[:, 1, :]
    direct = loop.response(omega, 6)
    for i, name in enumerate(direct):
        np.testing.assert_allclose(per_metre[i], direct[name], rtol=1e-7)


def test_window_integral_has_no_pole_at_zero_but_the_naive_realisation_does():
    import control
    loop = linearize("adaptive")
    num, den = pade_window_integral(loop.tau, 8)
    assert abs(np.polyval(den, 0)) > 0 and np.polyval(num, 0) == pytest.approx(
        loop.tau * np.polyval(den, 0), rel=1e-9)  # G_I(0) = τ
    assert np.max(loop.poles(8).real) < 0
    # Naive: İ = u − u_d as an integrator state. Its closed loop has a root at s = 0.
    pnum, pden = control.pade(loop.tau, 8)
    delay = control.tf2ss(control.tf(pnum, pden))
    n = delay.nstates
    a = np.zeros((4 + n + 1, 4 + n + 1))
    # states: x (4), delay (n), I (1); u = K x + k_I I, u_d = C_d xd + D_d u
    k_full = np.concatenate([loop.k, np.zeros(n), [loop.k_i]])
    cd = np.concatenate([np.zeros(4), delay.C[0], [0.0]])
    u_d = cd + delay.D[0, 0] * k_full
    a[:4] = np.outer(loop.b, u_d)
    a[:4, :4] += loop.a
    a[4:4 + n] = np.outer(delay.B[:, 0], k_full)
    a[4:4 + n, 4:4 + n] += delay.A
    a[-1] = k_full - u_d
    eig = np.linalg.eigvals(a)
    assert np.min(np.abs(eig)) < 1e-6  # the spurious root s = 0
    others = eig[np.abs(eig) > 1e-6]
    ours = loop.poles(8)
    assert ours.size == 4 + 8 and np.min(np.abs(ours)) > 1.0
    np.testing.assert_allclose(np.sort_complex(others), np.sort_complex(ours), rtol=1e-6)


@pytest.mark.parametrize("controller", ["adaptive", "adaptive-nocomp"])
def test_delay_margin_is_a_root_on_the_axis_and_padé_agrees(controller):
    loop = linearize(controller)
    m = delay_margin(loop)
    tau, omega = m["delay_margin"], m["crossing_frequency"]
    assert 0.01 < tau < 1.0
    assert abs(loop.characteristic(1j * omega, tau)[0]) < 1e-9
    below, above = rightmost_roots(loop, [0.98 * tau, 1.02 * tau], pade_order=12)
    assert below < 0 < above


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["adaptive", "adaptive-nocomp"])
def test_simulation_either_side_of_the_margin(controller):
    # Adaptation off (θ̂ frozen at θ̂0, as linearised); τ a whole number of steps.
    gains = ControllerGains(r=0.0)
    margin = delay_margin(linearize(controller, gains=gains))["delay_margin"]
    runs = {}
    for factor in (0.8, 1.25):
        tau = round(factor * margin / 1e-4) * 1e-4
        runs[factor] = simulate(controller, "bump", gains=gains, backend="c",
                                settings=SimulationSettings(tau=tau, duration=12.0))
    stable, unstable = runs[0.8], runs[1.25]
    t = stable.t
    early = np.max(np.abs(stable.z_s[(t > 2) & (t < 4)]))
    late = np.max(np.abs(stable.z_s[t > 10]))
    assert not stable.diverged and late < 1e-3 * early
    assert unstable.diverged or np.max(np.abs(unstable.z_s[unstable.t > 10])) > 10 * early


def test_passive_has_no_margin_and_bad_tau():
    m = delay_margin(linearize("passive"))
    assert m["delay_margin"] is None and m["crossing_frequency"] is None
    assert m["reason"] == "passive" and m["crossings"] == []
    json.dumps(m, allow_nan=False)  # standard JSON: no inf
    with pytest.raises(ValueError, match="tau must be > 0"):
        linearize("adaptive", tau=0.0)


def test_findings_can_say_true_and_false():
    data = fig3_data(pade_order=8)
    findings = section31_findings(data)
    assert {f["holds"] for f in findings} == {True, False}
    # A made-up controlled response ten times below passive satisfies the first claim.
    fake = {**data, "exact": {**data["exact"]}}
    fake["exact"]["adaptive"] = {k: v / 10 for k, v in data["exact"]["passive"].items()}
    first = section31_findings(fake)[0]
    assert first["controller"] == "adaptive" and first["holds"]


@pytest.mark.slow
def test_fig5_simulation_matches_linear_prediction():
    data = fig5_data()
    band = (data["omega"] > 5) & (data["omega"] < 300)
    for name in data["simulated"]:
        ratio = data["simulated"][name][band] / data["linear"][name][band]
        assert np.median(ratio) == pytest.approx(1.0, rel=0.2), name


def test_freq_and_margin_commands(capsys):
    assert main(["freq", "--json", "--points", "50"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data["omega"]) == 50 and data["pade_order"] >= 1
    for block in ("responses", "exact"):
        assert set(data[block]) == {"passive", "adaptive", "adaptive-nocomp"}
        for per in data[block].values():
            assert set(per) == {"sprung_acc", "suspension_travel", "tire_load"}
            assert all(len(v) == 50 for v in per.values())
    assert main(["margin", "--json"]) == 0
    margins = json.loads(capsys.readouterr().out)
    assert set(margins["margins"]) == {"adaptive", "adaptive-nocomp"}
    assert margins["margins"]["adaptive"]["delay_margin"] > 0 and margins["method"]


@pytest.mark.parametrize("argv, words", [
    (["freq", "--points", "1"], "points must be an integer >= 2"),
    (["freq", "--omega-min", "0"], "omega_min and omega_max"),
    (["freq", "--tau", "0"], "tau must be in [1e-06, 1000] s"),
    (["freq", "--pade-order", "90"], "pade_order must be an integer in [1, 20]"),
    (["freq", "--points", "100000000"], "points: a frequency response at 100000000"),
    (["freq", "--pade-order", "0"], "must be an integer >= 1"),
])
def test_freq_bad_input(capsys, argv, words):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and words in err[0]


def test_all_loops_and_replace():
    loops = all_loops()
    assert set(loops) == {"passive", "adaptive", "adaptive-nocomp"}
    assert replace(loops["adaptive"], tau=0.02).tau == 0.02
    assert DEFAULT_OMEGA.size == 1000


def test_frd_objects_hold_the_exact_response():
    loop = linearize("adaptive")
    omega = np.array([2.0, 20.0, 200.0])
    frds = loop.frd(omega)
    exact = loop.response(omega)
    for name, frd in frds.items():
        np.testing.assert_allclose(frd(1j * omega[1]), exact[name][1], rtol=1e-12)

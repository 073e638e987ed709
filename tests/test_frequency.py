"""The paper's linearised loops against an independent solution; Padé; margins; Fig. 5;
the claims. (Other plants and controllers: ``tests/test_lti_plugins.py``.)"""

import json
from dataclasses import replace

import numpy as np
import pytest

from workbench.cli import main
from workbench.closed_loop import ClosedLoop
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.core.params import SimulationSettings
from workbench.lti.linear_loop import linearize, pade_window_integral
from workbench.lti.margins import abscissa_over_delays, delay_margin
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.paper.frequency_study import (
    DEFAULT_OMEGA,
    FIG3_OUTPUTS,
    PADE_TOLERANCE,
    default_pade_order,
    fig3_data,
    fig5_data,
    pade_study,
    paper_loops,
    section31_findings,
)
from workbench.paper.published import PAPER_CONTROLLERS
from workbench.sim.simulation import simulate


def paper(controller, **kw):
    """The paper's loop ``controller`` on its quarter car, linearised at τ = 0.01 s."""
    return linearize(ClosedLoop.build(controller, **kw))


def independent_response(controller, omega, tau=0.01):
    """The equations of motion in the Laplace domain, typed here, solved for (Z_s, Z_u, U)."""
    v, g = QuarterCarParameters(), AdaptiveParameters()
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
    ours = paper(controller).response(omega)
    theirs = independent_response(controller, omega)
    for name in theirs:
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
    loop = paper("adaptive")
    ss = loop.statespace(6)
    assert list(ss.input_labels) == ["q"]
    # The tyre load has a direct q̇ term (c_u > 0): improper in q, left out.
    assert list(ss.output_labels) == ["sprung_acc", "suspension_travel", "tire_deflection"]
    assert ss.nstates == 4 + 6
    omega = np.array([3.0, 30.0, 300.0])
    values = ss(1j * omega)[:, 0, :]  # outputs × frequencies
    direct = loop.response(omega, 6)
    for i, name in enumerate(ss.output_labels):
        np.testing.assert_allclose(values[i], direct[name], rtol=1e-7)


def test_window_integral_has_no_pole_at_zero_but_the_naive_realisation_does():
    import control
    loop = paper("adaptive")
    n = loop.n
    num, den = pade_window_integral(loop.tau, 8)
    assert abs(np.polyval(den, 0)) > 0 and np.polyval(num, 0) == pytest.approx(
        loop.tau * np.polyval(den, 0), rel=1e-9)  # G_I(0) = τ
    assert np.max(loop.poles(8).real) < 0
    # Naive: İ = u − u_d as an integrator state. Its closed loop has a root at s = 0.
    pnum, pden = control.pade(loop.tau, 8)
    delay = control.tf2ss(control.tf(pnum, pden))
    p = delay.nstates
    a = np.zeros((n + p + 1, n + p + 1))
    # states: x (n), delay (p), I (1); u = K x + k_I I, u_d = C_d xd + D_d u
    k_full = np.concatenate([loop.k, np.zeros(p), [loop.k_i]])
    cd = np.concatenate([np.zeros(n), delay.C[0], [0.0]])
    u_d = cd + delay.D[0, 0] * k_full
    a[:n] = np.outer(loop.b, u_d)
    a[:n, :n] += loop.a
    a[n:n + p] = np.outer(delay.B[:, 0], k_full)
    a[n:n + p, n:n + p] += delay.A
    a[-1] = k_full - u_d
    eig = np.linalg.eigvals(a)
    assert np.min(np.abs(eig)) < 1e-6  # the spurious root s = 0
    others = eig[np.abs(eig) > 1e-6]
    ours = loop.poles(8)
    assert ours.size == n + 8 and np.min(np.abs(ours)) > 1.0
    np.testing.assert_allclose(np.sort_complex(others), np.sort_complex(ours), rtol=1e-6)


@pytest.mark.parametrize("controller", ["adaptive", "adaptive-nocomp"])
def test_delay_margin_is_a_root_on_the_axis_and_padé_agrees(controller):
    loop = paper(controller)
    m = delay_margin(loop)
    tau, omega = m.delay_margin, m.crossing_frequency
    assert 0.01 < tau < 1.0
    assert abs(loop.characteristic(1j * omega, tau)[0]) < 1e-9
    below, above = abscissa_over_delays(loop, [0.98 * tau, 1.02 * tau], pade_order=12)
    assert below < 0 < above


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["adaptive", "adaptive-nocomp"])
def test_simulation_either_side_of_the_margin(controller):
    # Adaptation off (θ̂ frozen at θ̂0, as linearised); τ a whole number of steps.
    gains = AdaptiveParameters(r=0.0)
    margin = delay_margin(paper(controller, controller_params=gains)).delay_margin
    runs = {}
    for factor in (0.8, 1.25):
        tau = round(factor * margin / 1e-4) * 1e-4
        loop = ClosedLoop.build(controller, controller_params=gains,
                                settings=SimulationSettings(tau=tau, duration=12.0))
        runs[factor] = simulate(loop, "bump", backend="c")
    stable, unstable = runs[0.8], runs[1.25]
    t = stable.t
    early = np.max(np.abs(stable.z_s[(t > 2) & (t < 4)]))
    late = np.max(np.abs(stable.z_s[t > 10]))
    assert not stable.diverged and late < 1e-3 * early
    assert unstable.diverged or np.max(np.abs(unstable.z_s[unstable.t > 10])) > 10 * early


def test_passive_has_no_margin_and_bad_tau():
    m = delay_margin(paper("passive"))
    assert m.delay_margin is None and m.crossing_frequency is None
    assert m.reason == "passive" and m.crossings == []
    json.dumps(m.to_dict(), allow_nan=False)  # standard JSON: no inf
    for tau in (0.0, -0.01, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="tau must be > 0"):
            linearize(ClosedLoop.build("adaptive"), tau=tau)
    # A loop simulated without delay has no default τ to linearise at.
    loop = ClosedLoop.build("adaptive", settings=SimulationSettings(tau=0.0))
    with pytest.raises(ValueError, match="tau must be > 0"):
        linearize(loop)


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


def test_paper_loops_and_replace():
    loops = paper_loops(tau=0.02)
    assert tuple(loops) == PAPER_CONTROLLERS
    assert [loop.name for loop in loops.values()] == list(PAPER_CONTROLLERS)
    assert all(loop.tau == 0.02 for loop in loops.values())
    assert loops["passive"].is_passive and not loops["adaptive"].is_passive
    assert replace(loops["adaptive"], tau=0.03).tau == 0.03
    assert DEFAULT_OMEGA.size == 1000
    # The plant's and the controller's parameters reach the loops.
    heavy = paper_loops(QuarterCarParameters(m_s=400.0), AdaptiveParameters(k1=5.0))["adaptive"]
    assert heavy.loop.plant_params.m_s == 400.0 and heavy.loop.controller_params.k1 == 5.0
    assert heavy.b[1] == pytest.approx(1 / 400.0)


def test_fig3_data_holds_the_three_outputs_of_fig3():
    data = fig3_data(np.geomspace(1, 100, 20), pade_order=8)
    assert tuple(data["exact"]) == PAPER_CONTROLLERS
    for block in ("exact", "responses"):
        assert all(tuple(per) == tuple(FIG3_OUTPUTS) for per in data[block].values())


def test_frd_holds_the_exact_response():
    loop = paper("adaptive")
    omega = np.array([2.0, 20.0, 200.0])
    frd = loop.frd(omega)
    exact = loop.response(omega)
    assert frd.output_labels == list(loop.outputs) and frd.input_labels == ["q"]
    for i, name in enumerate(loop.outputs):
        np.testing.assert_allclose(frd(1j * omega[1])[i, 0], exact[name][1], rtol=1e-12)


def test_figures_label_the_paper_cases_and_take_other_controllers():
    from types import SimpleNamespace

    import matplotlib.pyplot as plt

    from workbench.controllers.registry import CONTROLLERS
    from workbench.paper.figures import fig3, fig4_panel, fig5, pade_study_plot, roots_plot
    omega = np.geomspace(1, 1000, 30)
    data = fig3_data(omega, pade_order=6)
    labels = [CONTROLLERS[name].label for name in PAPER_CONTROLLERS]
    figures = [fig3(data)]
    assert [line.get_label() for line in figures[0].axes[0].get_lines()][:6:2] == labels
    study = pade_study(orders=range(1, 4), omega=omega)
    figures.append(pade_study_plot(study, 3))
    # Any loop, by name: a built-in outside the paper and a plug-in name.
    loops = {**paper_loops(), "skyhook": linearize(ClosedLoop.build("skyhook")),
             "my_law.py:LAW": linearize(ClosedLoop.build("lqr"))}
    margins = {name: delay_margin(lp) for name, lp in loops.items() if not lp.is_passive}
    taus = np.array([0.01, 0.05])
    figures.append(roots_plot(taus, {n: abscissa_over_delays(loops[n], taus, 6) for n in margins},
                              margins))
    assert [line.get_label() for line in figures[-1].axes[0].get_lines()][:-2:2] == [
        *labels[1:], CONTROLLERS["skyhook"].label, "my_law.py:LAW"]
    psd = {"omega": omega, "duration": 1.0, "backend": "python",
           "simulated": {n: np.ones_like(omega) for n in (*PAPER_CONTROLLERS, "lqr")},
           "linear": {n: np.ones_like(omega) for n in (*PAPER_CONTROLLERS, "lqr")}}
    figures.append(fig5(psd))
    run = SimpleNamespace(t=omega, sprung_acc=omega)
    figures.append(fig4_panel({("bump", name): run for name in PAPER_CONTROLLERS}, "a"))
    assert [line.get_label() for line in figures[-1].axes[0].get_lines()] == labels
    for figure in figures:
        plt.close(figure)


def test_the_papers_cases_on_the_actuator_plant():
    from workbench.models.actuator_lag import QuarterCarActuatorParameters
    loops = paper_loops(QuarterCarActuatorParameters(omega_a=80.0), tau=0.01,
                        plant="quarter-car-actuator")
    assert tuple(loops) == PAPER_CONTROLLERS
    assert all(lp.n == 5 and lp.loop.plant_params.omega_a == 80.0 for lp in loops.values())
    data = fig3_data(np.geomspace(1, 100, 10), pade_order=8, plant="quarter-car-actuator")
    direct = paper_loops(plant="quarter-car-actuator")["adaptive"].response(data["omega"])
    np.testing.assert_array_equal(data["exact"]["adaptive"]["sprung_acc"],
                                  np.abs(direct["sprung_acc"]))

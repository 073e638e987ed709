"""The frequency layer on any ClosedLoop: other controllers, the 5-state plant, the MIMO FRD,
the one-input StateSpace, refusals, and the paper's numbers recorded before the plug-ins.

Every check has its own derivation: the equations of motion typed here in the Laplace
domain (not the matrices of ``Plant.linearization``), the LQR gain as the law reports it
(not the Jacobian of its command), and for the margins the helpers of ``test_margins``
(a 2-D solve of F(jω, τ) = 0 and the argument principle), which share nothing with the
crossing polynomial.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from test_margins import assert_json_safe, axis_roots_by_direct_search, rhp_root_count

from workbench.closed_loop import ClosedLoop
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.controllers.controller import Controller, Law
from workbench.controllers.skyhook import SkyhookParameters
from workbench.core.params import SimulationSettings
from workbench.lti.linear_loop import LinearLoop, linearize
from workbench.lti.margins import abscissa_over_delays, delay_margin, margin_summary
from workbench.models.actuator_lag import QuarterCarActuatorParameters
from workbench.paper.published import PAPER_CONTROLLERS

BEFORE = json.loads((Path(__file__).parent / "data" / "before_plugins.json").read_text())
PLANTS = ("quarter-car", "quarter-car-actuator")


# --- the paper's numbers, recorded from the code before the plug-ins -----------------------
#
# Recorded digits are held to what their computation determines, not to 1e-12: the
# install is unpinned and another CPU (AMD EPYC: 1.15e-10 relative on a 6e-4 response)
# rounds the same formulas differently. Each tolerance is a first-order bound of the
# rounding of BOTH computations (the recorded one and ours), from the conditioning of
# the computation at hand:
#
# * every linear solve, inner product and rounding of the data is a relative
#   perturbation of the data of at most ETA = 8(n + 1)ε per entry (LU with partial
#   pivoting: |δM| ≤ γ_{3n}|L||U| ≈ 3nε|M|; an inner product: γ_n; a factor 2 for pivot
#   growth, and one more ε for the data themselves, which sympy evaluates);
# * a data perturbation moves the result by at most the componentwise condition sum
#   |∂result/∂data|·|data|·ETA, and the elementary functions (e^{−sτ}, the window
#   (1 − e^{−sτ})/s, which loses ε/|1 − e^{−sτ}| to cancellation) add their own;
# * the tolerance is 2 × that (the two computations), first order (the perturbations
#   are ~1e-13 relative: second-order terms are below 1e-26).

EPS = np.finfo(float).eps


def data_backward_error(n: int) -> float:
    """ETA: relative backward error per data entry of an n-state solve (see above)."""
    return 8 * (n + 1) * EPS


def _delay_terms(tau: float, k_i: float, s):
    """``z = e^{−sτ}``, the window ``(1 − z)/s``, the gain ``g = z/(1 − k_I·window)`` of
    ``u(t − τ) = g·K x``, and the relative rounding errors of the window and of g."""
    z = np.exp(-s * tau)
    window = (1 - z) / s
    gain = z / (1 - k_i * window)
    window_error = 2 * EPS * (1 + np.abs(z)) / np.abs(1 - z) + EPS  # 1 − z cancels
    gain_error = 3 * EPS + np.abs(k_i * window) / np.abs(1 - k_i * window) * window_error
    return z, window, gain, window_error, gain_error


def response_tolerance(linear, omega, output: str) -> np.ndarray:
    """Bound of ``|ours − recorded|`` for ``linear.response(omega)[output]``.

    The response is ``y = w·x + d_q + s·d_q̇`` with ``M x = e_q + s·e_q̇``,
    ``M = sI − A − g·b Kᵀ`` and ``w = C_i + d_u,i·g·K``. A perturbation of M's terms by
    ETA·(|s|I + |A| + |g||b||K|ᵀ), of the right-hand side by ETA·(|e_q| + |s||e_q̇|) and
    of g by its own error moves y by at most ``|w M⁻¹|·(…)·|x|`` (first order); the
    final sums round by ETA·(|C_i||x| + |d_u,i g||K||x| + |d_q,i| + |s||d_q̇,i|). Twice
    the sum: the recorded number carries the same bound.
    """
    i = linear.outputs.index(output)
    s = 1j * np.asarray(omega, dtype=float)
    n, eta = linear.n, data_backward_error(linear.n)
    _, _, gain, _, gain_error = _delay_terms(linear.tau, linear.k_i, s)
    bk = np.outer(linear.b, linear.k)
    m = s[:, None, None] * np.eye(n) - linear.a - gain[:, None, None] * bk
    m_size = (np.abs(s)[:, None, None] * np.eye(n) + np.abs(linear.a)
              + np.abs(gain)[:, None, None] * np.abs(bk))
    rhs = linear.e_q + s[:, None] * linear.e_qd
    rhs_size = np.abs(linear.e_q) + np.abs(s)[:, None] * np.abs(linear.e_qd)
    x = np.linalg.solve(m, rhs[..., None])[..., 0]
    w = linear.c[i] + linear.d_u[i] * gain[:, None] * linear.k
    w_r = np.einsum("fi,fij->fj", w, np.linalg.inv(m))
    kx = np.abs(x @ linear.k)
    solve = (np.einsum("fj,fjk,fk->f", np.abs(w_r), m_size, np.abs(x))
             + np.einsum("fj,fj->f", np.abs(w_r), rhs_size))
    sums = (np.abs(x) @ np.abs(linear.c[i]) + np.abs(linear.d_u[i] * gain)
            * (np.abs(x) @ np.abs(linear.k)) + abs(linear.d_q[i])
            + np.abs(s) * abs(linear.d_qd[i]))
    gain_term = gain_error * np.abs(gain) * (np.abs(w_r @ linear.b) + abs(linear.d_u[i])) * kx
    return 2 * (eta * (solve + sums) + gain_term)


def margin_tolerances(linear, ours: dict, recorded: dict) -> tuple[float, float]:
    """Bounds of ``|ours − recorded|`` for a delay margin and its crossing frequency.

    The margin (ω, τ) solves ``F(jω, τ) = 0``, ``F = 1 − z·G − k_I(1 − z)/s``; by the
    implicit function theorem a change δF of F moves the root by
    ``(δω, δτ) = −J⁻¹(Re δF, Im δF)``, J the Jacobian in (ω, τ). Each computed pair is
    the exact root of F changed by its residual there plus the rounding of evaluating F
    (``δF ≤ ETA·|z|·(|K R|(|s|I + |A|)|R b| + |K R||b| + |K||R b|)`` for
    ``G = K R b``, ``R = (sI − A)⁻¹``, plus e^{−sτ}'s, the window's and the sum's
    roundings), so the two pairs differ by at most ``‖J⁻¹ row‖·(|F(ours)| +
    |F(recorded)| + 2δF)``, doubled for the first order's neglect.
    """
    n, eta = linear.n, data_backward_error(linear.n)
    omega, tau = ours["crossing_frequency"], ours["delay_margin"]
    s = 1j * omega
    z, window, _, window_error, _ = _delay_terms(tau, linear.k_i, s)
    resolvent = np.linalg.inv(s * np.eye(n) - linear.a)
    k_r, r_b = linear.k @ resolvent, resolvent @ linear.b
    g = k_r @ linear.b
    g_prime = -(k_r @ r_b)  # G'(s) = −K R² b
    sensitivity = (np.abs(k_r) @ (abs(s) * np.eye(n) + np.abs(linear.a)) @ np.abs(r_b)
                   + np.abs(k_r) @ np.abs(linear.b) + np.abs(linear.k) @ np.abs(r_b))
    terms = 1 + abs(z * g) + abs(linear.k_i * window)
    rounding = (eta * abs(z) * sensitivity + 2 * EPS * abs(z * g)
                + abs(linear.k_i * window) * window_error + 2 * EPS * terms)
    f_tau = z * (s * g - linear.k_i)
    f_s = tau * z * g - z * g_prime - linear.k_i * (tau * z / s - (1 - z) / s**2)
    f_omega = 1j * f_s
    inverse = np.linalg.inv(np.array([[f_omega.real, f_tau.real],
                                      [f_omega.imag, f_tau.imag]]))

    def residual(pair):
        return abs(complex(linear.characteristic(1j * pair["crossing_frequency"],
                                                 pair["delay_margin"])[0]))
    moved = residual(ours) + residual(recorded) + 2 * rounding
    return (2 * float(np.linalg.norm(inverse[0])) * moved,
            2 * float(np.linalg.norm(inverse[1])) * moved)


@pytest.mark.parametrize("controller", PAPER_CONTROLLERS)
def test_responses_reproduce_the_recorded_ones(controller):
    """The responses at the recorded frequencies, each within
    :func:`response_tolerance` (the rounding both computations may carry, from the
    condition of the linear solve at that frequency: 4e-13 to 8e-9 relative here, the
    largest where the sprung acceleration is a cancellation at 0.5 rad/s; rtol 1e-12
    failed on an AMD EPYC by 1.15e-10)."""
    omega = np.array(BEFORE["omega"])
    linear = linearize(ClosedLoop.build(controller))
    ours = linear.response(omega)
    recorded = BEFORE["responses"][controller]
    assert set(recorded) == {"sprung_acc", "suspension_travel", "tire_load"}
    for output, values in recorded.items():
        values = np.array(values)
        expected = values[:, 0] + 1j * values[:, 1]
        tolerance = response_tolerance(linear, omega, output)
        assert np.all(tolerance < 1e-7 * np.abs(expected)), (output, tolerance)  # a test
        assert np.all(np.abs(ours[output] - expected) <= tolerance), (
            output, np.abs(ours[output] - expected) / tolerance)


@pytest.mark.parametrize("controller", ["adaptive", "adaptive-nocomp"])
def test_margins_reproduce_the_recorded_ones(controller):
    """The exact delay margin and its frequency within :func:`margin_tolerances` (the
    root's sensitivity to rounding in F: ~3e-13 relative here)."""
    linear = linearize(ClosedLoop.build(controller))
    m = delay_margin(linear)
    recorded = BEFORE["margins"][controller]
    omega_tolerance, tau_tolerance = margin_tolerances(linear, m.to_dict(), recorded)
    assert tau_tolerance < 1e-9 * recorded["delay_margin"]  # still a test of the digits
    assert abs(m.delay_margin - recorded["delay_margin"]) <= tau_tolerance
    assert abs(m.crossing_frequency - recorded["crossing_frequency"]) <= omega_tolerance


# --- responses of other controllers and of the 5-state plant, against a typed solve --------

def law_gain(loop) -> np.ndarray:
    """K of ``u = K·(z_s, ż_s, z_u, ż_u, f_a)`` from the controller's own numbers."""
    k = np.zeros(5)
    if loop.controller.name == "skyhook":
        k[1] = -loop.controller_params.c_sky
    else:  # lqr: u = −K x with the gain it reports
        gain = np.array(loop.law.reported["gain"])
        k[:gain.size] = -gain
    return k


def typed_response(loop, omega, tau=0.01):
    """Newton (Eq. 1) with road Q = 1, the force through the delay (and, on the actuator
    plant, the lag ω_a/(s + ω_a)), the law U = K X; solved for (Z_s, Z_u, F, U)."""
    v = loop.plant_params
    lag = isinstance(v, QuarterCarActuatorParameters)
    k = law_gain(loop)
    out = {"sprung_acc": [], "suspension_travel": [], "tire_load": [], "tire_deflection": []}
    for s in 1j * np.asarray(omega):
        z = np.exp(-s * tau)
        susp, tire = v.c_s * s + v.k_s, v.c_u * s + v.k_u
        m = np.array([
            [v.m_s * s**2 + susp, -susp, -1, 0],
            [-susp, v.m_u * s**2 + susp + tire, 1, 0],
            [0, 0, s + v.omega_a, -v.omega_a * z] if lag else [0, 0, 1, -z],
            [-(k[0] + k[1] * s), -(k[2] + k[3] * s), -k[4], 1]], dtype=complex)
        zs, zu, _, _ = np.linalg.solve(m, np.array([0, tire, 0, 0], dtype=complex))
        out["sprung_acc"].append(s**2 * zs)
        out["suspension_travel"].append(zs - zu)
        out["tire_load"].append(tire * (zu - 1))
        out["tire_deflection"].append(zu - 1)
    return {name: np.array(values) for name, values in out.items()}


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("controller", ["skyhook", "lqr"])
def test_exact_response_matches_a_typed_solve(controller, plant):
    loop = ClosedLoop.build(controller, plant)
    linear = linearize(loop)
    assert linear.n == len(loop.plant.states) and linear.outputs == loop.plant.output_names
    omega = np.geomspace(0.5, 2000, 200)
    ours, theirs = linear.response(omega), typed_response(loop, omega)
    assert tuple(ours) == loop.plant.output_names
    for name in theirs:
        np.testing.assert_allclose(ours[name], theirs[name], rtol=1e-9)


def test_the_lag_state_is_read_by_lqr_and_changes_the_response():
    linear = linearize(ClosedLoop.build("lqr", "quarter-car-actuator"))
    assert linear.n == 5 and linear.k[4] != 0  # u = −K x reads f_a
    ideal = linearize(ClosedLoop.build("skyhook", "quarter-car-actuator"))
    fast = linearize(ClosedLoop.build("skyhook", "quarter-car-actuator",
                                      plant_params=QuarterCarActuatorParameters(omega_a=1e5)))
    direct = linearize(ClosedLoop.build("skyhook"))
    omega = np.geomspace(1, 100, 30)
    # A fast actuator is no actuator: the 5-state loop tends to the 4-state one.
    np.testing.assert_allclose(fast.response(omega)["sprung_acc"],
                               direct.response(omega)["sprung_acc"], rtol=2e-3)
    slow_gap = np.abs(ideal.response(omega)["sprung_acc"] / direct.response(omega)["sprung_acc"]
                      - 1)
    assert np.max(slow_gap) > 0.05


# --- margins of other controllers, both plants, against independent methods ---------------

MARGIN_CASES = [
    # controller, plant, search box of the direct solve (ω [rad/s], τ [s]). The margins
    # at the defaults (0.0353 s at 39.1 rad/s, 0.104 s at 13.7, 0.0253 s at 35.3, 0.9 ms
    # at 1784 rad/s when written) are not pinned: the direct solve is the reference.
    ("skyhook", "quarter-car", (1.0, 1000.0), (1e-3, 1.0)),
    ("lqr", "quarter-car", (1.0, 1000.0), (1e-3, 1.0)),
    ("skyhook", "quarter-car-actuator", (1.0, 1000.0), (1e-3, 1.0)),
    ("lqr", "quarter-car-actuator", (10.0, 1e5), (1e-4, 5e-3)),
]


@pytest.mark.parametrize("controller, plant, omega_box, tau_box", MARGIN_CASES,
                         ids=[f"{c}-{p}" for c, p, *_ in MARGIN_CASES])
def test_margins_of_other_loops_against_a_direct_solve_and_the_argument_principle(
        controller, plant, omega_box, tau_box):
    loop = linearize(ClosedLoop.build(controller, plant))
    m = delay_margin(loop)
    assert_json_safe(m)
    assert m.reason is None and m.stable_without_delay
    direct = axis_roots_by_direct_search(loop, omega_box, tau_box)
    first_tau, first_omega = direct[0]
    assert m.delay_margin == pytest.approx(first_tau, rel=1e-6)
    assert m.crossing_frequency == pytest.approx(first_omega, rel=1e-6)
    # Every reported crossing inside the box is a root the direct solve finds too.
    for c in m.crossings:
        if tau_box[0] < c["tau"] < tau_box[1] and omega_box[0] < c["omega"] < omega_box[1]:
            assert any(math.isclose(c["tau"], t, rel_tol=1e-6)
                       and math.isclose(c["omega"], w, rel_tol=1e-6) for t, w in direct), c
    counts = [rhp_root_count(loop, f * m.delay_margin) for f in (0.5, 0.99, 1.01)]
    assert counts == [0, 0, 2]
    below, above = abscissa_over_delays(loop, [0.98 * m.delay_margin, 1.02 * m.delay_margin])
    assert below < 0 < above


def test_lqr_behind_the_actuator_is_unstable_at_the_papers_delay():
    # Its margin (< 1 ms) is far below τ = 10 ms: roots in the right half plane there.
    loop = linearize(ClosedLoop.build("lqr", "quarter-car-actuator"))
    assert rhp_root_count(loop, 0.01) > 0
    assert np.max(loop.poles(12).real) > 0


@pytest.mark.slow
def test_lqr_behind_the_actuator_in_simulation_either_side_of_its_margin():
    # Time domain, nonlinear plant (cubic spring): shares nothing with the margin search.
    margin = margin_summary(ClosedLoop.build("lqr", "quarter-car-actuator"))["delay_margin"]
    runs = {}
    for tau in (0.0005, 0.0012):  # 0.56 and 1.34 times the margin, whole control periods
        loop = ClosedLoop.build("lqr", "quarter-car-actuator",
                                settings=SimulationSettings(tau=tau, duration=3.0))
        from workbench.sim.simulation import simulate
        runs[tau / margin] = simulate(loop, "bump", backend="c")
    (low, stable), (high, unstable) = sorted(runs.items())
    assert low < 1 < high
    t = stable.t
    early = np.max(np.abs(stable.z_s[(t > 0.5) & (t < 1.5)]))
    assert not stable.diverged and np.max(np.abs(stable.z_s[t > 2.5])) < 1e-2 * early
    assert unstable.diverged


def test_passive_on_the_actuator_plant_and_margin_summary():
    passive = linearize(ClosedLoop.build("passive", "quarter-car-actuator"))
    assert passive.is_passive and delay_margin(passive).reason == "passive"
    summary = margin_summary(ClosedLoop.build("passive", "quarter-car-actuator"))
    assert summary == {"delay_margin": None, "crossing_frequency": None,
                       "stable_without_delay": True, "reason": "passive"}
    for plant in PLANTS:
        loop = ClosedLoop.build("lqr", plant)
        summary = margin_summary(loop)
        full = delay_margin(linearize(loop)).to_dict()
        assert summary == {k: full[k] for k in summary}
        assert json.loads(json.dumps(summary, allow_nan=False)) == summary
    # The margin does not depend on the loop's own delay: τ = 0 is answered too (held to
    # the recorded digits as in test_margins_reproduce_the_recorded_ones).
    no_delay = ClosedLoop.build("adaptive", settings=SimulationSettings(tau=0.0))
    summary = margin_summary(no_delay)
    recorded = BEFORE["margins"]["adaptive"]
    _, tau_tolerance = margin_tolerances(linearize(ClosedLoop.build("adaptive")), summary,
                                         recorded)
    assert abs(summary["delay_margin"] - recorded["delay_margin"]) <= tau_tolerance


# --- the MIMO FRD and the one-input StateSpace ---------------------------------------------

@pytest.mark.parametrize("plant", PLANTS)
def test_frd_is_one_mimo_system_with_named_signals(plant):
    loop = linearize(ClosedLoop.build("lqr", plant))
    omega = np.geomspace(1.0, 1000.0, 7)
    frd = loop.frd(omega)
    assert frd.ninputs == 1 and frd.noutputs == 4
    assert frd.input_labels == ["q"] and frd.output_labels == list(loop.loop.plant.outputs)
    assert frd.name == "lqr" and frd.frdata.shape == (4, 1, 7)
    exact = loop.response(omega)
    for i, name in enumerate(loop.outputs):
        np.testing.assert_array_equal(frd.frdata[i, 0], exact[name])
    np.testing.assert_allclose(frd(1j * omega[3])[:, 0],
                               [exact[name][3] for name in loop.outputs], rtol=1e-14)
    with pytest.raises(ValueError, match="strictly increasing"):
        loop.frd(omega[::-1])


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("controller", ["skyhook", "lqr", "adaptive"])
def test_statespace_with_the_single_input_q(controller, plant):
    loop = linearize(ClosedLoop.build(controller, plant))
    order = 16
    ss = loop.statespace(order)
    assert ss.input_labels == ["q"]
    # c_u > 0: the tyre load has a direct q̇ term (improper in q) and is left out.
    assert ss.output_labels == ["sprung_acc", "suspension_travel", "tire_deflection"]
    assert loop.proper_outputs == tuple(ss.output_labels)
    assert ss.nstates == loop.n + order and "zdot_u_shifted" in ss.state_labels
    assert ss.state_labels[-1] == f"pade_{order - 1}"
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(ss.A)),
                               np.sort_complex(loop.poles(order)))
    # Low frequency (ωτ ≤ 0.3): high-order Padé is the exact delay to rounding.
    omega = np.geomspace(0.1, 30.0, 25)
    values = ss(1j * omega)[:, 0, :]
    exact = loop.response(omega)
    for i, name in enumerate(ss.output_labels):
        np.testing.assert_allclose(values[i], exact[name], rtol=1e-9)
    # Everywhere: the same Padé delay in the direct formula.
    omega = np.geomspace(30.0, 3000.0, 25)
    values = ss(1j * omega)[:, 0, :]
    direct = loop.response(omega, order)
    for i, name in enumerate(ss.output_labels):
        np.testing.assert_allclose(values[i], direct[name], rtol=1e-7)


def test_statespace_keeps_the_tyre_load_without_tyre_damping():
    plant_params = QuarterCarActuatorParameters(c_u=0.0)
    loop = linearize(ClosedLoop.build("skyhook", "quarter-car-actuator",
                                      plant_params=plant_params))
    ss = loop.statespace(12)
    assert ss.output_labels == list(loop.outputs)  # every output proper: no q̇ anywhere
    assert not any(label.endswith("_shifted") for label in ss.state_labels)
    omega = np.geomspace(0.1, 20.0, 10)
    values = ss(1j * omega)[:, 0, :]
    load = loop.response(omega)["tire_load"]
    np.testing.assert_allclose(values[loop.outputs.index("tire_load")], load, rtol=1e-9)
    # Static tyre load per metre of road: k_u (z_u − q), z_u → q as ω → 0.
    assert abs(ss(1e-9j)[loop.outputs.index("tire_load"), 0]) < 1e-3 * plant_params.k_u


# --- refusals and the law's memory ---------------------------------------------------------

def custom_loop(build, plant="quarter-car"):
    controller = Controller("custom", "Custom", build)
    return ClosedLoop.build(controller, plant)


def velocity(plant):
    return next(s for s in plant.states if str(s) == "zdot_s")


@pytest.mark.parametrize("plant", PLANTS)
def test_the_predictor_is_refused_in_one_line(plant):
    loop = ClosedLoop.build("lqr-predictor", plant)
    for call in (lambda: linearize(loop), lambda: margin_summary(loop)):
        with pytest.raises(ValueError, match=r"lqr-predictor.*dynamic state") as info:
            call()
        assert "\n" not in str(info.value)


def test_a_law_reading_the_arriving_command_is_refused():
    def reads(plant, *_):
        return Law(command=-1000 * velocity(plant) + 0.5 * plant.actuator)
    with pytest.raises(ValueError, match=r"custom: .*u_\{k-d\}.*u_delayed") as info:
        linearize(custom_loop(reads))
    assert "\n" not in str(info.value)

    def second_order(plant, *_):  # u_d only in a product: no first-order term
        return Law(command=-1000 * velocity(plant) + velocity(plant) * plant.actuator)
    assert list(linearize(custom_loop(second_order)).k) == [0, -1000, 0, 0]


def test_a_law_not_at_rest_is_refused():
    def offset(plant, *_):
        return Law(command=sp.Float(5.0) - 1000 * velocity(plant))
    with pytest.raises(ValueError, match="custom: its command at rest is 5"):
        linearize(custom_loop(offset))


@pytest.mark.parametrize("plant", PLANTS)
def test_frozen_memory_is_its_initial_value(plant):
    c_sky = sp.Symbol("c_sky_memory", real=True)

    def remembered(plant, *_):  # u = −m·ż_s, m kept in memory (constant)
        return Law(command=-c_sky * velocity(plant), memory=(c_sky,), initial=(1500.0,),
                   update=(c_sky,))
    ours = linearize(custom_loop(remembered, plant))
    skyhook = linearize(ClosedLoop.build("skyhook", plant,
                                         controller_params=SkyhookParameters(c_sky=1500.0)))
    omega = np.geomspace(1, 1000, 9)
    for name, values in skyhook.response(omega).items():
        np.testing.assert_allclose(ours.response(omega)[name], values, rtol=1e-14)


def test_true_theta_in_e2_changes_only_the_window_gain():
    # Eq. 6 with θ instead of θ̂: k_I = −k2·θ/θ̂ instead of −k2 (K unchanged).
    gains = AdaptiveParameters(e2_theta="true")
    loop = ClosedLoop.build("adaptive", controller_params=gains)
    true, estimate = linearize(loop), linearize(ClosedLoop.build("adaptive"))
    np.testing.assert_array_equal(true.k, estimate.k)
    theta = 1 / loop.plant_params.m_s
    assert true.k_i == pytest.approx(-gains.k2 * theta / gains.theta_hat0, rel=1e-14)
    assert estimate.k_i == pytest.approx(-gains.k2, rel=1e-14)


def test_a_hand_made_loop_checks_its_shapes():
    holder = ClosedLoop.build("skyhook")
    z = np.zeros(3)
    with pytest.raises(ValueError, match=r"c must have shape \(4, 3\)"):
        LinearLoop(holder, 0.01, np.eye(3), z, z, z, z, 0.0, np.zeros((2, 3)), np.zeros(4),
                   np.zeros(4), np.zeros(4))


def test_a_plugin_name_is_a_valid_python_control_name():
    def build(plant, *_):
        return Law(command=-1000 * velocity(plant))
    loop = ClosedLoop.build(Controller("my_law.py:LAW", "Mine", build))
    linear = linearize(loop)
    assert linear.name == "my_law.py:LAW" and linear.label == "Mine"
    assert linear.statespace(4).name == "my_law_py:LAW"
    assert linear.frd([1.0, 2.0]).name == "my_law_py:LAW"

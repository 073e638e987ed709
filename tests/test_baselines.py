"""The baseline controllers (skyhook, LQR, LQR with a predictor), their defaults and their
delay margins.

The references are built here, independently of :mod:`workbench.controllers.lqr`: the
quarter car is typed in from Newton's law (not taken from the plant's linearisation), the
Riccati equation is solved by Kleinman–Newton iteration (a sequence of Lyapunov equations,
no Riccati solver), optimality is checked by perturbing the gain, the predictor's memory by
the sum it stands for and its prediction by the discretised plant run ahead (and by a real
simulation). The defaults are re-checked against their criterion
(:mod:`workbench.explore.baselines`) at the defaults only, and the exact delay margins
(:mod:`workbench.lti.margins`) by simulations on either side of them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from scipy import integrate, linalg, signal

from workbench.controllers.controller import u as command_symbol
from workbench.controllers.lqr import LQR, LQR_PREDICTOR, LqrParameters, lqr_gain, zoh
from workbench.controllers.skyhook import SKYHOOK, SkyhookParameters
from workbench.core.params import SimulationSettings
from workbench.models.actuator_lag import QuarterCarActuatorParameters
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.models.registry import get_plant


def quarter_car():
    return get_plant("quarter-car")


def quarter_car_actuator():
    return get_plant("quarter-car-actuator")

# --- the quarter car typed in (not from the plant's sympy) -------------------------------


def typed_quarter_car(v: QuarterCarParameters):
    """``(A, B, C, D)`` of the quarter car at rest, road zero, the cubic term gone.

    m_s z̈_s = −c_s(ż_s − ż_u) − k_s(z_s − z_u) + u,
    m_u z̈_u = c_s(ż_s − ż_u) + k_s(z_s − z_u) − c_u ż_u − k_u z_u − u;
    outputs z̈_s, z_s − z_u, z_u (the LQR cost's rows).
    """
    ms, mu, ks, cs, ku, cu = v.m_s, v.m_u, v.k_s, v.c_s, v.k_u, v.c_u
    a = np.array([[0.0, 1.0, 0.0, 0.0],
                  [-ks / ms, -cs / ms, ks / ms, cs / ms],
                  [0.0, 0.0, 0.0, 1.0],
                  [ks / mu, cs / mu, -(ks + ku) / mu, -(cs + cu) / mu]])
    b = np.array([0.0, 1.0 / ms, 0.0, -1.0 / mu])
    c = np.array([[-ks / ms, -cs / ms, ks / ms, cs / ms],
                  [1.0, 0.0, -1.0, 0.0],
                  [0.0, 0.0, 1.0, 0.0]])
    d = np.array([1.0 / ms, 0.0, 0.0])
    return a, b, c, d


def typed_actuator_car(v: QuarterCarActuatorParameters):
    """The same car with the force a fifth state, ḟ_a = ω_a(u − f_a)."""
    a4, b4, c4, d4 = typed_quarter_car(v)
    a = np.zeros((5, 5))
    a[:4, :4], a[:4, 4], a[4, 4] = a4, b4, -v.omega_a
    b = np.array([0.0, 0.0, 0.0, 0.0, v.omega_a])
    return a, b, np.hstack([c4, d4[:, None]]), np.zeros(3)


PLANTS = {"quarter-car": (quarter_car, QuarterCarParameters, typed_quarter_car),
          "quarter-car-actuator": (quarter_car_actuator, QuarterCarActuatorParameters,
                                   typed_actuator_car)}

WEIGHTS = [LqrParameters(),
           LqrParameters(w_acc=1.0, w_travel=1e6, w_tire=1e5, w_u=1e-6),
           LqrParameters(w_acc=2.0, w_travel=10.0, w_tire=0.0, w_u=1e-7)]


def cost_matrices(a, b, c, d, p: LqrParameters):
    """``Q, N, R`` of ∫ xᵀQx + 2xᵀN u + R u² for y = Cx + Du weighted by the w's."""
    w = np.diag([p.w_acc, p.w_travel, p.w_tire])
    return c.T @ w @ c, c.T @ w @ d, p.w_u + d @ w @ d


def closed_loop_cost(a, b, q, n, r, k):
    """``(A − BK, P_K)``: the cost-to-go matrix of u = −Kx (a Lyapunov equation)."""
    ac = a - np.outer(b, k)
    m = q - np.outer(n, k) - np.outer(k, n) + r * np.outer(k, k)
    return ac, linalg.solve_continuous_lyapunov(ac.T, -m)


def kleinman_gain(a, b, q, n, r):
    """The LQR gain by Kleinman–Newton iteration from K = 0 (A is Hurwitz: the passive car
    is damped), each step a Lyapunov equation; converges quadratically down to a rounding
    floor of ≈ 1e-12 relative (two more steps once below 1e-10, then the last)."""
    assert np.max(np.linalg.eigvals(a).real) < 0
    k, converged = np.zeros(a.shape[0]), 0
    for _ in range(200):
        _, p = closed_loop_cost(a, b, q, n, r, k)
        new = (b @ p + n) / r
        change = relative(new, k) if np.any(k) else 1.0
        k = new
        converged = converged + 1 if change <= 1e-10 else 0
        if converged == 3:
            return k
    raise AssertionError("Kleinman iteration did not converge")


def relative(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


# --- LQR ---------------------------------------------------------------------------------


@pytest.mark.parametrize("plant_name", PLANTS)
def test_typed_model_is_the_plant_linearisation(plant_name):
    """The test's own model is the plant's (else the gain comparison below compares two
    different problems)."""
    make, vehicle, typed = PLANTS[plant_name]
    plant = make()
    lin = plant.linearization(vehicle())
    rows = [plant.output_names.index(o) for o in ("sprung_acc", "suspension_travel",
                                                  "tire_deflection")]
    a, b, c, d = typed(vehicle())
    np.testing.assert_allclose(lin["a"], a, rtol=1e-14, atol=0)
    np.testing.assert_allclose(lin["b"], b, rtol=1e-14, atol=0)
    np.testing.assert_allclose(lin["c"][rows], c, rtol=1e-14, atol=0)
    np.testing.assert_allclose(lin["d_u"][rows], d, rtol=1e-14, atol=0)


@pytest.mark.parametrize("params", WEIGHTS, ids=["default", "stiff", "soft"])
@pytest.mark.parametrize("plant_name", PLANTS)
def test_lqr_gain_is_the_riccati_solution(plant_name, params):
    make, vehicle, typed = PLANTS[plant_name]
    a, b, c, d = typed(vehicle())
    q, n, r = cost_matrices(a, b, c, d, params)
    reference = kleinman_gain(a, b, q, n, r)
    k = lqr_gain(make(), vehicle(), params)
    assert relative(k, reference) <= 1e-8
    # Element by element too: the small entries (the f_a gain) are not hidden by the large.
    np.testing.assert_allclose(k, reference, rtol=1e-8, atol=0)

    ac, p = closed_loop_cost(a, b, q, n, r, k)
    assert np.max(np.linalg.eigvals(ac).real) < 0  # A − BK Hurwitz
    # P_K, the cost-to-go of the module's K, solves the Riccati equation and K is its gain.
    g = p @ b + n
    residual = a.T @ p + p @ a - np.outer(g, g) / r + q
    scale = 2 * np.linalg.norm(a.T @ p) + np.linalg.norm(q) + np.linalg.norm(np.outer(g, g) / r)
    assert np.linalg.norm(residual) <= 1e-9 * scale
    assert relative(k, g / r) <= 1e-9


@pytest.mark.parametrize("plant_name", PLANTS)
def test_lqr_gain_minimises_the_cost(plant_name, rng):
    """x₀ᵀP_K x₀ is the integrated cost of the closed loop, and every perturbed gain costs
    more (to second order: the gradient vanishes at K)."""
    make, vehicle, typed = PLANTS[plant_name]
    params = LqrParameters()
    a, b, c, d = typed(vehicle())
    q, n, r = cost_matrices(a, b, c, d, params)
    k = lqr_gain(make(), vehicle(), params)
    ac, p = closed_loop_cost(a, b, q, n, r, k)
    x0 = np.zeros(a.shape[0])
    x0[0] = 0.01  # a 1 cm body displacement

    def rhs(_, z):
        x = z[:-1]
        force = -k @ x
        y = c @ x + d * force
        running = (params.w_acc * y[0]**2 + params.w_travel * y[1]**2
                   + params.w_tire * y[2]**2 + params.w_u * force**2)
        return [*(ac @ x), running]

    run = integrate.solve_ivp(rhs, (0.0, 20.0), [*x0, 0.0], method="DOP853", rtol=1e-11,
                              atol=1e-16)
    assert run.success
    assert np.max(np.abs(run.y[:-1, -1])) < 1e-9 * np.max(np.abs(x0))  # decayed
    np.testing.assert_allclose(run.y[-1, -1], x0 @ p @ x0, rtol=1e-6)

    cost = np.trace(p)  # the cost averaged over unit initial states
    for _ in range(5):
        delta = rng.standard_normal(k.shape) * np.abs(k)
        for eps in (1e-2, -1e-2):
            ac_eps, p_eps = closed_loop_cost(a, b, q, n, r, k + eps * delta)
            assert np.max(np.linalg.eigvals(ac_eps).real) < 0
            assert np.trace(p_eps) > cost


@pytest.mark.parametrize("plant_name", PLANTS)
def test_lqr_law_is_minus_k_x(plant_name, rng):
    make, vehicle, _ = PLANTS[plant_name]
    plant = make()
    law = LQR.law(plant)
    k = lqr_gain(plant, vehicle(), LqrParameters())
    np.testing.assert_array_equal(law.reported["gain"], k)
    # The gain is a symbol per entry whose number is the law's value.
    command = sp.lambdify(plant.states, law.command.xreplace(law.values))
    for _ in range(3):
        x = rng.standard_normal(len(plant.states)) * 0.01
        scale = np.abs(k) @ np.abs(x)  # the terms cancel: an absolute tolerance
        np.testing.assert_allclose(command(*x), -k @ x, rtol=0, atol=1e-13 * scale)
    assert law.memory == ()


def test_lqr_without_state_weights_commands_nothing():
    """The passive car is stable, so with no weight on the outputs the optimum is P = 0,
    K = 0: no force."""
    k = lqr_gain(quarter_car(), QuarterCarParameters(), LqrParameters(w_acc=0.0, w_travel=0.0,
                                                          w_tire=0.0, w_u=1.0))
    np.testing.assert_allclose(k, 0.0, atol=1e-12)


def test_lqr_gain_refuses_a_riccati_solution_that_does_not_stabilise(monkeypatch):
    """A solver's answer is only used if the loop it closes is stable."""
    solve = linalg.solve_continuous_are
    monkeypatch.setattr(linalg, "solve_continuous_are",
                        lambda *args, **kwargs: -solve(*args, **kwargs))
    with pytest.raises(ValueError, match="does not stabilise"):
        lqr_gain(quarter_car(), QuarterCarParameters(), LqrParameters())


# --- zero-order hold ---------------------------------------------------------------------


def test_zoh_first_order_closed_form():
    alpha, beta, period = 3.0, 2.0, 0.05
    a_d, b_d = zoh(np.array([[-alpha]]), np.array([beta]), period)
    np.testing.assert_allclose(a_d, [[np.exp(-alpha * period)]], rtol=1e-15)
    np.testing.assert_allclose(b_d, [beta * (1 - np.exp(-alpha * period)) / alpha],
                               rtol=1e-14)


def test_zoh_double_integrator_closed_form():
    period = 0.01
    a_d, b_d = zoh(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([0.0, 1.0]), period)
    np.testing.assert_allclose(a_d, [[1.0, period], [0.0, 1.0]], rtol=1e-15, atol=0)
    np.testing.assert_allclose(b_d, [period**2 / 2, period], rtol=1e-14, atol=0)


@pytest.mark.parametrize("period", [1e-4, 1e-3, 0.02])
@pytest.mark.parametrize("plant_name", PLANTS)
def test_zoh_matches_scipy(plant_name, period):
    _, vehicle, typed = PLANTS[plant_name]
    a, b, _, _ = typed(vehicle())
    n = a.shape[0]
    ref = signal.cont2discrete((a, b[:, None], np.eye(n), np.zeros((n, 1))), period,
                               method="zoh")
    a_d, b_d = zoh(a, b, period)
    np.testing.assert_allclose(a_d, ref[0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(b_d, ref[1][:, 0], rtol=1e-11, atol=1e-16)


# --- the predictor -----------------------------------------------------------------------


def law_functions(law, plant):
    """``command(x, u_d, m)`` and ``update(x, u_d, m, u)`` of a law, lambdified."""
    inputs = (*plant.states, plant.actuator, *law.memory)
    values = {**plant.values(plant.parameters()), **law.values}
    command = sp.lambdify(inputs, law.command.xreplace(values))
    update = sp.lambdify((*inputs, command_symbol),
                         [e.xreplace(values) for e in law.update])
    return (lambda x, ud, m: float(command(*x, ud, *m)),
            lambda x, ud, m, uk: np.array(update(*x, ud, *m, uk), dtype=float))


@pytest.mark.parametrize(("control_period", "tau"), [(1e-3, 0.01), (1e-4, 0.01), (2e-3, 0.004)])
@pytest.mark.parametrize("plant_name", PLANTS)
def test_predictor_memory_is_the_sum_and_the_prediction_is_exact(plant_name, control_period,
                                                                 tau, rng):
    """On the discretised linear plant (no road) the law's memory is the sum
    Σ A_d^{d−1−i} B_d u_{k−d+i} and its command is −K x_{k+d}, x_{k+d} the state the
    plant reaches d periods later, at every k."""
    make, vehicle, typed = PLANTS[plant_name]
    plant = make()
    settings = SimulationSettings(dt=control_period, tau=tau)
    d = round(tau / control_period)
    law = LQR_PREDICTOR.law(plant, settings=settings)
    command, update = law_functions(law, plant)
    a, b, _, _ = typed(vehicle())
    a_d, b_d = zoh(a, b, control_period)
    k = lqr_gain(plant, vehicle(), LqrParameters())
    np.testing.assert_array_equal(law.reported["gain"], k)

    periods = 3 * d + 400
    # Commands of a size that moves the car by centimetres, and a starting state.
    scale = 1000.0 * np.ones(periods)
    applied = np.concatenate([np.zeros(d), scale * rng.standard_normal(periods)])  # u_{k−d}
    x = np.zeros((periods + 1, a.shape[0]))
    x[0] = 0.01 * rng.standard_normal(a.shape[0])
    memory = np.array(law.initial)
    commands, memories = [], []
    for step in range(periods):
        commands.append(command(x[step], applied[step], memory))
        memories.append(memory)
        memory = update(x[step], applied[step], memory, applied[step + d])
        x[step + 1] = a_d @ x[step] + b_d * applied[step]

    state_scale = np.max(np.abs(x))
    for step in range(periods - d):
        direct = sum((np.linalg.matrix_power(a_d, d - 1 - i) @ b_d * applied[step + i]
                      for i in range(d)), np.zeros(a.shape[0]))
        assert np.max(np.abs(memories[step] - direct)) <= 1e-9 * state_scale
        future = x[step + d]
        assert abs(commands[step] + k @ future) <= 1e-9 * (np.abs(k) @ np.abs(future)
                                                           + np.abs(k) @ np.full(a.shape[0],
                                                                                 state_scale))


def test_predictor_predicts_the_simulated_state():
    """In a real simulation (the car made linear, δ_s = 0; the bump road), the logged
    command is −K x(t_{k+d}) with x the simulated state d periods later, wherever the road
    is flat over the horizon (to the RK4 error); where the bump passes within the horizon
    it is not (the road is not predicted: the finding of the module docstring)."""
    from workbench.closed_loop import ClosedLoop
    from workbench.roads.profiles import Bump
    from workbench.sim.simulation import simulate

    bump = Bump()
    loop = ClosedLoop.build("lqr-predictor", plant_params=QuarterCarParameters(delta_s=0.0),
                            settings=SimulationSettings(duration=3.0))
    result = simulate(loop, bump, backend="python")
    assert not result.diverged
    d, k = loop.delay_steps, np.array(loop.law.reported["gain"])
    x = np.vstack([result.series[name] for name in loop.plant.state_names]).T
    index = np.arange(len(result.t) - d)
    future = -(x[index + d] @ k)
    scale = np.max(np.abs(future))
    t = result.t[index]
    flat = t > bump.start + bump.length  # (before the bump nothing moves)
    assert scale > 100.0  # a real motion: hundreds of newtons
    assert np.max(np.abs(result.u[index][flat] - future[flat])) <= 1e-10 * scale
    # While the bump passes the error is of the order of the command itself (≈ 80 %).
    crossing = (t > bump.start) & (t < bump.start + bump.length - loop.settings.tau)
    assert np.max(np.abs(result.u[index][crossing] - future[crossing])) > 0.3 * scale


def test_predictor_without_delay_is_lqr():
    settings = SimulationSettings(tau=0.0)
    law = LQR_PREDICTOR.law(quarter_car(), settings=settings)
    assert law.memory == ()
    assert law.command == LQR.law(quarter_car(), settings=settings).command


# --- skyhook -----------------------------------------------------------------------------


@pytest.mark.parametrize("plant_name", PLANTS)
def test_skyhook_command(plant_name, rng):
    plant = PLANTS[plant_name][0]()
    law = SKYHOOK.law(plant, params=SkyhookParameters(c_sky=1234.5))
    command = sp.lambdify(plant.states, law.command.xreplace(law.values))
    x = rng.standard_normal(len(plant.states))
    assert command(*x) == pytest.approx(-1234.5 * x[1], rel=1e-15)
    # Only the body velocity (and the damping's own symbol) is read; the force opposes it.
    assert law.command.free_symbols - set(law.values) == {plant.states[1]}
    assert command(*np.eye(len(plant.states))[1]) < 0
    assert law.memory == ()


def test_skyhook_zero_is_passive():
    """c_sky = 0 commands no force: the command is 0 at every state, and the loop's
    linearisation has no feedback (the delay margin then has the reason "passive")."""
    from workbench.closed_loop import ClosedLoop
    from workbench.lti.linear_loop import linearize
    from workbench.lti.margins import delay_margin
    law = SKYHOOK.law(quarter_car(), params=SkyhookParameters(c_sky=0.0))
    assert law.command.xreplace(law.values) == 0
    linear = linearize(ClosedLoop.build("skyhook", controller_params=SkyhookParameters(c_sky=0.0)))
    assert linear.is_passive and delay_margin(linear).reason == "passive"


# --- delay margins, confirmed by simulation on either side -------------------------------


def _envelopes(result, early=(3.0, 6.0), late_length=3.0):
    """max |z_s| after the bump (early window) and over the last seconds of the run."""
    t, z = result.t, np.abs(result.z_s)
    first = z[(t >= early[0]) & (t < early[1])]
    last = z[t >= t[-1] - late_length]
    return float(np.max(first)), float(np.max(last))


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["skyhook", "lqr"])
def test_delay_margin_is_confirmed_by_simulation(controller):
    """τ* from the exact margin computation; the simulated loop (bump, the nonlinear car,
    sampled law with T_c = 0.1 ms) decays with τ 2 % below it and grows with τ 2 % above
    (τ a whole number of control periods on both sides)."""
    from workbench.closed_loop import ClosedLoop
    from workbench.lti.margins import margin_summary
    from workbench.roads.profiles import Bump
    from workbench.sim.simulation import simulate

    # 30 s: ≈ 24 s between the two windows; at ±2 % the rightmost roots move by
    # ≈ ±0.28 /s (skyhook) and ±0.1 /s (lqr) at the defaults: e^2.4 at the least.
    base = SimulationSettings(dt=1e-4, duration=30.0)
    margin = margin_summary(ClosedLoop.build(controller, settings=base))
    tau_star = margin["delay_margin"]
    assert margin["stable_without_delay"] and tau_star is not None
    assert tau_star > 0.01  # the paper's delay is inside the margin
    period = base.control_period
    below = math.floor(0.98 * tau_star / period) * period
    above = math.ceil(1.02 * tau_star / period) * period

    runs = {}
    for name, tau in (("below", below), ("above", above)):
        loop = ClosedLoop.build(controller, settings=base.replace(tau=tau))
        runs[name] = simulate(loop, Bump(), backend="c")
    stable = runs["below"]
    assert not stable.diverged
    early, late = _envelopes(stable)
    assert late < early / 2.0  # decaying
    unstable = runs["above"]
    if not unstable.diverged:
        early, late = _envelopes(unstable)
        assert late > 2.0 * early  # growing


# --- the defaults: the criterion re-checked at them --------------------------------------


def test_defaults_are_the_studys_numbers():
    """3 significant digits, and the LQR weights held fixed in the study are the defaults."""
    from workbench.explore.baselines import LQR_FIXED_WEIGHTS, significant_neighbours, tire_weight
    defaults = LqrParameters()
    for name, value in LQR_FIXED_WEIGHTS.items():
        assert getattr(defaults, name) == value
    for value in (SkyhookParameters().c_sky, defaults.w_travel, defaults.w_tire):
        assert significant_neighbours(value) == (value, value)
    assert defaults.w_tire == pytest.approx(tire_weight(), rel=5e-3)
    # The force weight is small against the one it carries through z̈_s = (… + u)/m_s.
    assert defaults.w_u < 1e-2 * defaults.w_acc / QuarterCarParameters().m_s**2


@pytest.fixture(scope="module")
def criterion():
    """``run(controller, params) -> Evaluation`` on the criterion's road, and the passive
    car's travel (the limit)."""
    from workbench.explore.baselines import evaluate

    def run(controller, params=None):
        return evaluate(controller, params)
    return run, run("passive").rms_suspension_travel


@pytest.mark.slow
def test_skyhook_default_meets_the_criterion(criterion):
    """The default keeps the travel within the passive car's, 20 % more damping does not,
    and 20 % less is worse for comfort (the travel limit is what stops c_sky)."""
    run, limit = criterion
    c_sky = SkyhookParameters().c_sky
    chosen = run("skyhook")
    assert chosen.admissible(limit)
    assert not run("skyhook", SkyhookParameters(c_sky=1.2 * c_sky)).admissible(limit)
    softer = run("skyhook", SkyhookParameters(c_sky=c_sky / 1.2))
    assert softer.rms_sprung_acc > chosen.rms_sprung_acc
    # Against the passive car: better comfort by a margin.
    assert chosen.rms_sprung_acc < 0.8 * run("passive").rms_sprung_acc


@pytest.mark.slow
def test_lqr_default_meets_the_criterion(criterion):
    """The default weights keep the travel within the passive car's, 20 % less travel weight
    does not, and 20 % more is worse for comfort."""
    run, limit = criterion
    params = LqrParameters()
    chosen = run("lqr")
    assert chosen.admissible(limit)
    assert not run("lqr", params.replace(w_travel=params.w_travel / 1.2)).admissible(limit)
    stiffer = run("lqr", params.replace(w_travel=1.2 * params.w_travel))
    assert stiffer.admissible(limit)
    assert stiffer.rms_sprung_acc > chosen.rms_sprung_acc
    # The predictor shares the weights: it meets the travel limit there too.
    assert run("lqr-predictor").admissible(limit)


# --- the study's search, on synthetic problems -------------------------------------------


def _synthetic(acc, travel, diverges_above=math.inf):
    from workbench.explore.baselines import Evaluation

    def run(x):
        if x > diverges_above:
            return Evaluation(x, math.inf, math.inf, diverged=True)
        return Evaluation(x, acc(x), travel(x))
    return run


def test_search_stops_at_the_travel_limit():
    """Comfort improving with x, travel growing: the optimum is where the travel reaches
    the limit (x = 1000 here), to the search's resolution."""
    from workbench.explore.baselines import best_admissible
    run = _synthetic(lambda x: 1.0 / (1.0 + x / 100.0), lambda x: 1e-5 * x,
                     diverges_above=3e4)
    grid = 10.0 * np.sqrt(2.0) ** np.arange(14)
    best, points = best_admissible(run, grid, 0.01, rtol=1e-4)
    assert best <= 1000.0 < best * (1 + 1e-4)
    assert len(points) < 60


def test_search_finds_an_interior_minimum_and_extends_the_grid():
    """A minimum of the comfort at x = 5000 with the travel limit far away, beyond the
    grid's upper end: the grid is extended and the minimum refined."""
    from workbench.explore.baselines import best_admissible
    run = _synthetic(lambda x: 1.0 + math.log(x / 5000.0) ** 2, lambda x: 0.0)
    best, _ = best_admissible(run, [10.0, 100.0, 1000.0], 1.0, rtol=1e-4)
    assert best == pytest.approx(5000.0, rel=1e-3)


def test_search_refuses_when_nothing_is_admissible():
    from workbench.explore.baselines import best_admissible
    run = _synthetic(lambda x: 1.0, lambda x: 1.0)
    with pytest.raises(ValueError, match="no admissible design"):
        best_admissible(run, [1.0, 10.0], 0.5)

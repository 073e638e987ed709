"""The lowered model against equations typed independently here from the paper."""

import math

import numpy as np
import pytest
import sympy as sp

from workbench.closed_loop import ClosedLoop
from workbench.codegen.lowering import control_function, output_function, plant_function
from workbench.controllers import backstepping as bs
from workbench.controllers import controller as law_inputs
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.core.params import SimulationSettings
from workbench.models import quarter_car as model
from workbench.models.quarter_car_declaration import QuarterCarParameters


def loop(controller="passive", vehicle=None, gains=None, settings=None):
    return ClosedLoop.build(controller, plant_params=vehicle, controller_params=gains,
                            settings=settings)


def random_vehicle(rng):
    return QuarterCarParameters(m_s=rng.uniform(200, 500), m_u=rng.uniform(20, 80),
                   k_s=rng.uniform(1e4, 5e4), delta_s=rng.uniform(0, 1e6),
                   k_u=rng.uniform(1e5, 3e5), c_s=rng.uniform(0, 5e3), c_u=rng.uniform(0, 2e3))


def hand_plant(v, x, u_tau, q, qd):
    zs, vs, zu, vu = x
    fs = v.c_s * (vs - vu) + v.k_s * (zs - zu) + v.delta_s * (zs - zu) ** 3
    ft = v.c_u * (vu - qd) + v.k_u * (zu - q)
    return [vs, (-fs + u_tau) / v.m_s, vu, (fs - ft - u_tau) / v.m_u], ft


@pytest.mark.parametrize("trial", range(10))
def test_plant_matches_newton(trial, rng):
    v = random_vehicle(rng)
    for _ in range(100):
        x = rng.normal(0, [0.05, 0.5, 0.02, 1.0])
        u_tau, q, qd = rng.normal(0, [500, 0.05, 1.0])
        expected, tire = hand_plant(v, x, u_tau, q, qd)
        np.testing.assert_allclose(plant_function(loop(vehicle=v))(*x, u_tau, q, qd),
                                   expected, rtol=1e-12, atol=1e-12)
        # Outputs: z̈_s, travel, dynamic tyre load, tyre deflection.
        np.testing.assert_allclose(output_function(loop(vehicle=v))(*x, u_tau, q, qd),
                                   [expected[1], x[0] - x[2], tire, x[2] - q],
                                   rtol=1e-12, atol=1e-9)


def hand_control(v, g, x, integral, th, ref, compensation, theta_e2):
    zs, vs, zu, vu = x
    r0, r1, r2 = ref
    e1 = zs - r0
    x2d = r1 - g.k1 * e1
    x2d_dot = r2 - g.k1 * (vs - r1)
    e2 = vs - x2d + (theta_e2 * integral if compensation else 0.0)
    fs = v.c_s * (vs - vu) + v.k_s * (zs - zu) + v.delta_s * (zs - zu) ** 3
    u = fs + (x2d_dot - g.k2 * e2 - e1) / th
    rate = g.r * e2 * (-fs + u)
    if (th >= g.theta_max and rate > 0) or (th <= g.theta_min and rate < 0):
        rate = 0.0
    return [u, rate, e1, e2]


@pytest.mark.parametrize("name", ["adaptive", "adaptive-nocomp"])
@pytest.mark.parametrize("e2_theta", ["estimate", "true"])
def test_control_law_matches_eqs_5_to_12(name, e2_theta, rng):
    period = 1e-3
    settings = SimulationSettings(dt=period, tau=0.01, duration=period)
    for trial in range(500):
        if trial % 50 == 0:
            v = random_vehicle(rng)
            g = AdaptiveParameters(k1=rng.uniform(1, 50), k2=rng.uniform(1, 50),
                                r=rng.uniform(0, 1e-3), e2_theta=e2_theta)
            f = control_function(loop(name, v, g, settings))
        th = rng.choice([g.theta_min, g.theta_max, rng.uniform(g.theta_min, g.theta_max)])
        x = rng.normal(0, [0.05, 0.5, 0.02, 1.0])
        integral, arriving = rng.normal(0, [5.0, 500.0])
        ref = rng.normal(0, [0.01, 0.1, 1.0])
        # (x, ref, I, u_{k-d}, θ̂) -> [u, θ̂_next, θ̂, e1, e2]: the law ignores u_{k-d}.
        got = f(*x, *ref, integral, arriving, th)
        theta_e2 = th if e2_theta == "estimate" else 1 / v.m_s
        u, rate, e1, e2 = hand_control(v, g, x, integral, th, ref,
                                       name == "adaptive", theta_e2)
        # Eq. 11 over one period: Euler, then the clip to [θ_min, θ_max].
        th_next = min(max(th + period * rate, g.theta_min), g.theta_max)
        np.testing.assert_allclose(got, [u, th_next, th, e1, e2], rtol=1e-10, atol=1e-14)


def test_passive_commands_nothing():
    f = control_function(loop("passive"))
    u, th_next, th, e1, _ = f(0.01, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0, 500.0, 0.003)
    assert u == 0.0 and th_next == th == 0.003 and e1 == 0.01


def test_eq1a_with_the_typo_fixed_gives_eq2():
    zdd_s, zdd_u = sp.symbols("zdd_s zdd_u")
    eq1a, eq1b = model.newton_residuals(zdd_s, zdd_u)
    sol = sp.solve([eq1a, eq1b], [zdd_s, zdd_u], dict=True)[0]
    rhs = model.plant_rhs().subs(model.theta, 1 / model.m_s)
    assert sp.simplify(sol[zdd_s] - rhs[1]) == 0
    assert sp.simplify(sol[zdd_u] - rhs[3]) == 0


def test_adaptive_law_cancels_theta_tilde_term():
    # With theta_hat in place of theta: θ(f + u) = θ̂(f + u) − θ̃(f + u) (Eqs. 8, 10, 12).
    exprs = bs.control_expressions(True, True, "true")
    f_plus_u = model.suspension_force_f() + exprs.u
    w = bs.virtual_control_rate() - bs.k2 * exprs.e2 - bs.error_e1()
    assert sp.simplify(bs.theta_hat * f_plus_u - w) == 0


def test_time_derivative_refuses_unmeasured():
    with pytest.raises(ValueError, match="cannot differentiate"):
        bs._time_derivative(model.zdot_s * bs.k1)


def test_e2_theta_validated():
    with pytest.raises(ValueError, match="e2_theta must be"):
        bs.control_expressions(True, True, "guess")


def test_lyapunov_candidate_nonnegative(rng):
    v = bs.lyapunov_candidate(bs.e1, bs.e2, law_inputs.I, bs.theta_hat - model.theta)
    fn = sp.lambdify((bs.e1, bs.e2, law_inputs.I, bs.theta_hat, model.theta, bs.r), v)
    for _ in range(100):
        assert fn(*rng.normal(size=3), rng.uniform(1e-3, 5e-3), 1 / 324, 1e-5) >= 0
    assert math.isclose(fn(0, 0, 0, 1 / 324, 1 / 324, 1e-5), 0.0)

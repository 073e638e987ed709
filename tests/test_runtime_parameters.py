"""Runtime parameters: one compiled library per structure of loop, the numbers at run time.

* the runtime-parameter form against the constant form (the one the embedded package
  keeps): the compiled C functions at random points and whole runs, 1e-12, every
  (plant, controller) pair and the example plug-in (literal numbers, lifted);
* ``library_source`` byte-identical for parameter sets of one structure, and not for
  another structure;
* one compilation for many parameter sets (a spy on the compiler), their numbers used;
* the lifting of literal numbers and the order of ``p``.
"""

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from conftest import needs_compiler

from workbench.closed_loop import ClosedLoop
from workbench.codegen import casadi_loop
from workbench.codegen.casadi_loop import (
    casadi_functions,
    casadi_simulator,
    lifted_law,
    parameter_symbols,
    parameter_vector,
    structure,
)
from workbench.codegen.compiler import build_library, compile_shared, generate_c, library_source
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.controllers.controller import Controller, Law
from workbench.controllers.lqr import LqrParameters
from workbench.controllers.registry import CONTROLLERS
from workbench.controllers.skyhook import SkyhookParameters
from workbench.core.params import Interval, Parameters, SimulationSettings
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.models.registry import PLANTS
from workbench.roads.profiles import Bump
from workbench.sim import backends
from workbench.sim.simulation import simulate

pytestmark = needs_compiler

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "groundhook.py"
PAIRS = [(p, c) for p in PLANTS for c in (*CONTROLLERS, f"{EXAMPLE}:groundhook")]
SHORT = SimulationSettings(duration=0.5)
ROAD = Bump(start=0.05)  # within the short horizon


def pair_id(pair):
    plant, controller = pair
    return f"{plant}/{Path(controller.split(':')[0]).stem if ':' in controller else controller}"


def assert_close(a, b, rtol=1e-12):
    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    assert a.shape == b.shape
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * max(1.0, np.max(np.abs(b),
                                                                              initial=0.0)))


def compiled(functions, names, stem):
    """The Functions ``names`` generated as C, compiled and loaded (ca.external)."""
    with tempfile.TemporaryDirectory() as tmp:
        source = generate_c([functions[n] for n in names], stem, Path(tmp)).read_text()
    library = str(compile_shared(source, stem, flags=("-O2", "-std=c99", "-fPIC", "-shared")))
    return {n: ca.external(n, library) for n in names}


@pytest.mark.parametrize("pair", PAIRS, ids=pair_id)
def test_runtime_c_equals_constant_c_at_random_points(pair, rng):
    plant, controller = pair
    loop = ClosedLoop.build(controller, plant)
    constant = compiled(casadi_functions(loop), ("wb_control", "wb_step"), "wb_constant")
    runtime = compiled(casadi_functions(loop, runtime_parameters=True),
                       ("wb_parameters", "wb_control", "wb_step"), "wb_runtime")
    full = runtime["wb_parameters"](parameter_vector(loop))
    assert full.numel() >= len(parameter_symbols(loop))
    scales = {"z_s": 0.05, "zdot_s": 0.5, "z_u": 0.02, "zdot_u": 1.0, "f_a": 500.0}
    for _ in range(20):
        x = [rng.normal(0, scales.get(n, 1.0)) for n in loop.plant.state_names]
        u_d = rng.normal(0, 500.0)
        road = rng.normal(0, [0.05, 1.0] * 3)
        ref = rng.normal(0, [0.01, 0.1, 1.0])
        integral = rng.normal(0, 5.0)
        memory = [v * (1 + 0.1 * rng.normal()) + 0.01 * rng.normal() for v in loop.law.initial]
        for a, b in zip(runtime["wb_step"](x, u_d, road, full),
                        constant["wb_step"](x, u_d, road), strict=True):
            assert_close(a, b)
        for a, b in zip(runtime["wb_control"](x, ref, integral, u_d, memory, full),
                        constant["wb_control"](x, ref, integral, u_d, memory), strict=True):
            assert_close(a, b)


@pytest.mark.parametrize("pair", PAIRS, ids=pair_id)
def test_runtime_runs_equal_the_constant_form(pair, monkeypatch):
    """The c backend (runtime parameters, one library per structure) and the casadi backend
    (runtime parameters too) against the casadi backend driven by the constant form."""
    plant, controller = pair
    loop = ClosedLoop.build(controller, plant, settings=SHORT)
    runs = [simulate(loop, ROAD, backend=backend) for backend in ("c", "casadi")]

    def constant(key, periods):  # the constant form, p ignored
        simulator = casadi_simulator(casadi_functions(key.loop), periods)
        return lambda *args: simulator(*args[:4])

    monkeypatch.setattr(backends, "_simulator", constant)
    reference = simulate(loop, ROAD, backend="casadi")
    assert np.max(np.abs(reference.z_s)) > 1e-4  # the bump is in
    for run in runs:
        assert run.t.size == reference.t.size
        for name in loop.rows:
            x, y = run.series[name], reference.series[name]
            assert np.max(np.abs(x - y)) <= 1e-12 * max(np.max(np.abs(y)), 1e-300), name


def _source(*args, **kwargs) -> str:
    """``library_source`` of a fresh loop, its Functions built anew (not the cached ones of
    another loop of the structure)."""
    casadi_loop._runtime_functions.cache_clear()
    return library_source(ClosedLoop.build(*args, **kwargs))


@pytest.mark.parametrize(("controller", "one", "other"), [
    ("adaptive", {}, {"plant_params": QuarterCarParameters(m_s=400.0),
                      "controller_params": AdaptiveParameters(k1=11.0)}),
    ("lqr", {}, {"controller_params": LqrParameters(w_travel=100.0, w_u=1e-6)}),
    ("lqr-predictor", {}, {"plant_params": QuarterCarParameters(m_s=280.0),
                           "controller_params": LqrParameters(w_tire=10.0)}),
    ("skyhook", {}, {"controller_params": SkyhookParameters(c_sky=2000.0)}),
])
def test_library_source_does_not_depend_on_the_numbers(controller, one, other):
    a, b = ClosedLoop.build(controller, **one), ClosedLoop.build(controller, **other)
    assert not np.array_equal(parameter_vector(a), parameter_vector(b))
    assert structure(a) == structure(b)
    assert _source(controller, **one) == _source(controller, **other)


def test_another_structure_has_another_source():
    plain = _source("adaptive")
    # θ in e2:
    assert _source("adaptive", controller_params=AdaptiveParameters(e2_theta="true")) != plain
    assert _source("adaptive", settings=SimulationSettings(dt=5e-5)) != plain  # dt in RK4
    # The delay and the control period are wb_simulate's arguments: the same library.
    assert _source("adaptive", settings=SimulationSettings(tau=0.02)) == plain
    loops = [ClosedLoop.build("adaptive", settings=SimulationSettings(tau=t))
             for t in (0.01, 0.02)]
    assert structure(loops[0], period=False) == structure(loops[1], period=False)
    assert structure(loops[0]) != structure(loops[1])  # wb_period holds the delay


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path / "cache"))
    build_library.cache_clear()
    yield tmp_path / "cache"
    build_library.cache_clear()


def compile_calls(monkeypatch) -> list:
    """Spy on the compiler's runs (``workbench.codegen.compiler._run``): the compilations
    (``-shared``) it was asked for."""
    from workbench.codegen import compiler
    calls, real_run = [], compiler._run

    def spy(cmd, *a, **k):
        if "-shared" in cmd:
            calls.append(cmd)
        return real_run(cmd, *a, **k)

    monkeypatch.setattr(compiler, "_run", spy)
    return calls


@pytest.mark.parametrize(("controller", "sets"), [
    ("adaptive", [{}, {"plant_params": QuarterCarParameters(m_s=380.0)},
                  {"controller_params": AdaptiveParameters(k1=11.0)},
                  {"settings": SimulationSettings(tau=0.02, duration=0.5)}]),
    ("skyhook", [{}, {"controller_params": SkyhookParameters(c_sky=3000.0)}]),
    ("lqr", [{}, {"controller_params": LqrParameters(w_travel=1000.0)},
             {"plant_params": QuarterCarParameters(m_s=300.0)}]),
    ("lqr-predictor", [{}, {"plant_params": QuarterCarParameters(m_s=300.0)}]),
])
def test_one_compilation_for_many_parameter_sets(controller, sets, cache, monkeypatch):
    calls = compile_calls(monkeypatch)
    runs = []
    for numbers in sets:
        kwargs = {"settings": SHORT, **numbers}
        run = simulate(controller, ROAD, backend="c", **kwargs)
        reference = simulate(controller, ROAD, **kwargs)  # python: the numbers reached C
        for name in ("z_s", "u", "sprung_acc"):
            x, y = getattr(run, name), getattr(reference, name)
            assert np.max(np.abs(x - y)) <= 1e-9 * np.max(np.abs(y)), name
        runs.append(run)
    assert len(calls) == 1, "one library for the structure"
    for run in runs[1:]:  # each set its own numbers, not the first one's
        assert np.max(np.abs(run.sprung_acc - runs[0].sprung_acc)) > 1e-6


def test_casadi_backend_builds_its_simulators_once_per_structure():
    backends._simulator.cache_clear()
    for m_s in (300.0, 320.0, 340.0):
        simulate("adaptive", ROAD, QuarterCarParameters(m_s=m_s), settings=SHORT, backend="casadi")
    info = backends._simulator.cache_info()
    assert info.misses <= 2 and info.hits >= 2  # the chunks of one run, then shared


# --- literal numbers and the order of p -----------------------------------------------------

@dataclass(frozen=True)
class LiteralParameters(Parameters):
    a: float = 2.0
    b: float = -1.0
    ranges: ClassVar[dict[str, Interval]] = {"a": Interval(-1e6, 1e6, "N/m"),
                                             "b": Interval(-1e6, 1e6, "N·s/m")}


def _literal_law(plant, plant_params, params, settings) -> Law:
    states = {str(s): s for s in plant.states}
    z, v = states["z_s"], states["zdot_s"]
    # Literal Floats, one in an exponent (structure), one inside a function.
    return Law(command=sp.Float(params.a) * z + sp.Float(params.b) * v
               + sp.Float(0.5) * sp.Abs(v) ** sp.Float(1.5) * sp.tanh(sp.Float(params.a) * z))


LITERAL = Controller("literal", "Literal numbers", _literal_law, LiteralParameters)


def test_literals_are_lifted_in_an_order_that_does_not_see_them(rng):
    # The signs swap sympy's stored order of the sum: the lifted expressions do not.
    one = ClosedLoop.build(LITERAL, controller_params=LiteralParameters(a=2.0, b=-1.0))
    other = ClosedLoop.build(LITERAL, controller_params=LiteralParameters(a=-3.0, b=7.0))
    assert one.law.command.args != other.law.command.args  # the test bites: stored order
    lifted, lifted_other = lifted_law(one.law), lifted_law(other.law)
    assert lifted.command == lifted_other.command
    assert not lifted.command.atoms(sp.Float) - {sp.Float(1.5)}  # the exponent stays
    assert sorted(lifted.numbers) == sorted([2.0, -1.0, 0.5, 2.0])  # each occurrence
    assert structure(one) == structure(other)
    for loop, law in ((one, lifted), (other, lifted_other)):
        numbers = dict(zip(law.literals, law.numbers, strict=True))
        back = sp.lambdify(loop.plant.states, law.command.xreplace(numbers))
        direct = sp.lambdify(loop.plant.states, loop.law.command)
        for _ in range(5):
            x = rng.normal(0, 0.1, len(loop.plant.states))
            assert back(*x) == pytest.approx(direct(*x), rel=1e-15)
    assert parameter_symbols(one)[-len(lifted.literals):] == lifted.literals


def test_literal_law_compiles_once_and_agrees(cache, monkeypatch):
    calls = compile_calls(monkeypatch)
    for params in (LiteralParameters(), LiteralParameters(a=-3.0, b=7.0)):
        loop = ClosedLoop.build(LITERAL, controller_params=params, settings=SHORT)
        c, python = simulate(loop, ROAD, backend="c"), simulate(loop, ROAD)
        assert np.max(np.abs(c.u - python.u)) <= 1e-9 * np.max(np.abs(python.u))
    assert len(calls) == 1


def _ordered(reverse: bool):
    def build(plant, plant_params, params, settings) -> Law:
        alpha, beta = sp.symbols("alpha beta", real=True)
        z = plant.states[0]
        pairs = [(alpha, params.a), (beta, params.b)]
        return Law(command=alpha * z + beta * z**2,
                   values=dict(reversed(pairs) if reverse else pairs))
    return Controller("ordered", "Ordered", build, LiteralParameters)


def test_parameter_order_does_not_depend_on_how_values_were_filled():
    one = ClosedLoop.build(_ordered(False))
    other = ClosedLoop.build(_ordered(True), controller_params=LiteralParameters(a=5.0))
    assert list(one.law.values) != list(other.law.values)
    assert parameter_symbols(one) == parameter_symbols(other)
    assert structure(one) == structure(other)
    names = [str(s) for s in parameter_symbols(one)]
    assert names == sorted(names, key=lambda n: sp.default_sort_key(sp.Symbol(n)))
    values = one.values
    np.testing.assert_array_equal(parameter_vector(one),
                                  [values[s] for s in parameter_symbols(one)])


def _product_law(plant, plant_params, params, settings) -> Law:
    alpha, beta = sp.symbols("alpha beta", real=True)
    z, v = plant.states[0], plant.states[1]
    return Law(command=alpha * beta * z * v - beta * v, values={alpha: params.a, beta: params.b})


def test_numbers_of_the_parameters_alone_are_computed_once_per_set(rng):
    """1/m_u (a whole subexpression) and α·β (part of a longer product) are entries of P,
    not operations of every step, with the values the constant form folds."""
    loop = ClosedLoop.build(Controller("product", "Product", _product_law, LiteralParameters),
                            controller_params=LiteralParameters(a=3.0, b=-0.7))
    runtime, constant = (casadi_functions(loop, runtime_parameters=True),
                         casadi_functions(loop))
    p = parameter_vector(loop)
    full = np.asarray(runtime["wb_parameters"](p)).ravel()
    np.testing.assert_array_equal(full[:p.size], p)
    assert 1.0 / loop.plant_params.m_u in full[p.size:]
    assert 3.0 * -0.7 in full[p.size:]
    x = rng.normal(0, 0.1, len(loop.plant.states))
    args = (x, [0.0, 0.0, 0.0], 0.0, 0.0, [])
    assert float(runtime["wb_control"](*args, full)[0]) == float(constant["wb_control"](*args)[0])
    road = rng.normal(0, 0.01, 6)
    for a, b in zip(runtime["wb_step"](x, 100.0, road, full),
                    constant["wb_step"](x, 100.0, road), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))

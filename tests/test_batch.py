"""The batched C loop (lanes = runs) against single compiled runs, and its lane code.

* every (plant, controller) pair and the example plug-in: each lane's final state is the
  single run's bit for bit, its metrics and constraints equal to 1e-12, with lanes of
  different masses, gains and delays in one call, a reference, and lanes that diverge at
  different times beside ones that do not;
* the lane form of a casadi Function against casadi's own evaluation, exactly, for every
  operation the lane code writes as a select (fmin/fmax with C99's NaN rule, logic,
  comparisons, if_else) and for the math.h calls;
* the batch splits into calls of ``LANES`` lanes and refuses mixed structures;
* its memory (the road and the reference, shared; each call's rings) is estimated — the
  estimate holds the measured peak — and a batch beyond the budget is refused before it
  allocates anything.
"""

import ctypes
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from conftest import needs_compiler

from workbench.closed_loop import ClosedLoop
from workbench.codegen.compiler import load_shared
from workbench.codegen.lane_code import lane_function
from workbench.controllers.registry import CONTROLLERS
from workbench.core.memory import BUDGET_ENV
from workbench.core.params import SimulationSettings
from workbench.models.registry import PLANTS, get_plant
from workbench.roads.profiles import Bump, make_road
from workbench.sim import batch
from workbench.sim.batch import simulate_batch
from workbench.sim.simulation import Reference, simulate

pytestmark = needs_compiler

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "groundhook.py"
PAIRS = [(p, c) for p in PLANTS for c in (*CONTROLLERS, f"{EXAMPLE}:groundhook")]


def _loops(plant: str, controller: str, taus=(0.0, 0.003, 0.01)) -> list[ClosedLoop]:
    """Lanes that differ in the sprung mass and the delay (and keep one structure)."""
    base = ClosedLoop.build(controller, plant)
    out = []
    for m_s in (250.0, 450.0):
        for tau in taus:
            out.append(base.replace(plant_params=base.plant_params.replace(m_s=m_s),
                                    settings=SimulationSettings(duration=0.4, tau=tau)))
    return out


def _assert_lane_equals_single(loop, road, lane, reference=None):
    single = simulate(loop, road, backend="c", reference=reference)
    assert lane.steps == single.t.size
    assert lane.diverged_at == single.diverged_at
    # The same operations in the same order: the same bits.
    np.testing.assert_array_equal(lane.final_state, single.final_state)
    assert lane.constraints() == single.constraints()
    for key, value in single.metrics().items():
        got = lane.metrics()[key]
        if value is None:
            assert got is None, key
        else:  # sums in time order here, pairwise in numpy
            assert got == pytest.approx(value, rel=1e-12, abs=1e-300), key


def _id(pair):
    plant, controller = pair
    return f"{plant}/{Path(controller.split(':')[0]).stem}"


@pytest.mark.parametrize("pair", PAIRS, ids=_id)
def test_lanes_equal_single_runs(pair):
    plant, controller = pair
    road = Bump(start=0.05)
    loops = _loops(plant, controller)
    groups: dict = {}
    for loop in loops:  # a law whose memory grows with the delay is another structure
        groups.setdefault(len(loop.law.memory), []).append(loop)
    for members in groups.values():
        for loop, lane in zip(members, simulate_batch(members, road), strict=True):
            _assert_lane_equals_single(loop, road, lane)


def test_lanes_with_a_reference_and_a_random_road():
    loops = _loops("quarter-car", "adaptive", taus=(0.0, 0.01))
    reference = Reference("0.01*sin(2*pi*t)")
    road = make_road("iso-c", 19.0, 3, duration=0.4)
    for loop, lane in zip(loops, simulate_batch(loops, road, reference), strict=True):
        _assert_lane_equals_single(loop, road, lane, reference)
        assert lane.metrics()["rms_tracking_error"] > 0


def test_diverging_lanes_stop_where_single_runs_do():
    # τ far beyond the margins: lanes diverge at different times, the others run on.
    base = ClosedLoop.build("adaptive")
    loops = [base.replace(settings=SimulationSettings(duration=5.0, tau=tau))
             for tau in (0.01, 0.3, 0.2, 0.0)]
    lanes = simulate_batch(loops, "bump")
    assert [lane.diverged for lane in lanes] == [False, True, True, False]
    assert lanes[1].diverged_at != lanes[2].diverged_at
    for loop, lane in zip(loops, lanes, strict=True):
        _assert_lane_equals_single(loop, "bump", lane)
        assert (lane.metrics()["rms_sprung_acc"] is None) == lane.diverged


def test_batches_longer_than_one_call(monkeypatch):
    monkeypatch.setattr(batch, "LANES", 3)
    loops = _loops("quarter-car", "skyhook")[:5]
    many, one = simulate_batch(loops, "bump"), []
    monkeypatch.setattr(batch, "LANES", 128)
    one = simulate_batch(loops, "bump")
    for a, b in zip(many, one, strict=True):
        np.testing.assert_array_equal(a.final_state, b.final_state)
        assert a.metrics() == b.metrics()


def test_mixed_structures_are_refused():
    loops = [ClosedLoop.build("adaptive"), ClosedLoop.build("skyhook")]
    with pytest.raises(ValueError, match="same structure"):
        simulate_batch(loops, "bump")
    short = ClosedLoop.build("adaptive", settings=SimulationSettings(duration=1.0))
    with pytest.raises(ValueError, match="same duration"):
        simulate_batch([ClosedLoop.build("adaptive"), short], "bump")
    assert simulate_batch([], "bump") == []
    assert get_plant("quarter-car").output_names  # the outputs the reductions follow


def test_a_batch_is_refused_before_it_allocates(monkeypatch):
    # The batch sampled the road and the reference at every step without asking the
    # budget (a sweep of 1e8-step runs died allocating 1.49 GiB; simulate refused them).
    monkeypatch.setenv(BUDGET_ENV, "10M")
    loop = ClosedLoop.build("skyhook", settings=SimulationSettings(duration=100.0))
    with pytest.raises(ValueError, match=r"^duration/dt: a batch of 1 runs of 1000000 RK4 "
                                         r"steps with delays of up to 100 control periods "
                                         r"needs about 0\.242 GiB"):
        simulate_batch([loop], "bump")


def test_long_delay_lines_split_the_calls_and_are_counted(monkeypatch):
    # A call's delay lines are max d rows of its lanes: 128 lanes of τ = 1000 s at a
    # 0.1 ms period were 10 GB in one call, uncounted.
    assert batch.lanes_per_call(10_000, 10_000_000) == 1
    assert batch.lanes_per_call(10_000, 100) == batch.LANES
    assert batch.lanes_per_call(10_000, 100_000) == batch.RING_BYTES // 800_000
    needed, parameters = batch.batch_bytes(100, 100, 100, 10_000_000, 128)
    assert parameters == "tau/control_period" and 8e7 <= needed < 8.2e7 + 128 * 8192
    base = ClosedLoop.build("skyhook")
    loops = [base.replace(settings=SimulationSettings(duration=0.01, tau=1000.0))] * 2
    monkeypatch.setenv(BUDGET_ENV, "50M")  # one lane per call: 80 MB
    with pytest.raises(ValueError, match=r"^tau/control_period: a batch of 2 runs of 100 RK4 "
                                         r"steps with delays of up to 10000000 control"):
        simulate_batch(loops, "bump")


@pytest.mark.slow
@pytest.mark.parametrize("road, reference, lanes, tau", [
    ("bump", None, 1, 0.01), ("iso-c", "0.01*sin(2*pi*t)", 1, 0.01), ("bump", None, 40, 0.5)])
def test_the_estimate_holds_a_batchs_peak(road, reference, lanes, tau):
    import tracemalloc
    base = ClosedLoop.build("adaptive")
    # Beyond the road-sample cache (1e6 steps): the batch samples its own road.
    loops = [base.replace(plant_params=base.plant_params.replace(m_s=250.0 + i),
                          settings=SimulationSettings(duration=101.0, tau=tau))
             for i in range(lanes)]
    road = make_road(road, duration=101.0)
    simulate_batch([loops[0].replace(settings=SimulationSettings(duration=0.1, tau=tau))],
                   road, reference)  # compiled and imported before the measurement
    tracemalloc.start()
    try:
        simulate_batch(loops, road, reference)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    s = loops[0].settings
    needed, parameters = batch.batch_bytes(s.steps, s.steps, min(10_000, s.steps),
                                           loops[0].delay_steps, lanes)
    assert parameters == "duration/dt"
    assert peak <= needed <= 3 * peak, (peak / s.steps, needed / s.steps)


# --- the lane code of one Function ---------------------------------------------------------

def _lane_library(function, shared=()):
    """The lane form of ``function`` compiled with an exported wrapper ``call``."""
    n_in, n_out = function.n_in(), function.n_out()
    source = ("#include <math.h>\n" + lane_function(function, "f_lanes", shared)
              + "void call(int lanes, const double* const* in, double* const* out) "
              "{ f_lanes(lanes, in, out); }\n")
    library = load_shared(source, "lane_test")
    library.call.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_void_p),
                             ctypes.POINTER(ctypes.c_void_p)]
    return library, n_in, n_out


def _run_lanes(library, function, inputs, lanes):
    in_arrays = [np.ascontiguousarray(a, dtype=float) for a in inputs]
    out_arrays = [np.zeros((function.numel_out(i), lanes)) for i in range(function.n_out())]
    ins = (ctypes.c_void_p * len(in_arrays))(*[a.ctypes.data for a in in_arrays])
    outs = (ctypes.c_void_p * len(out_arrays))(*[a.ctypes.data for a in out_arrays])
    library.call(lanes, ins, outs)
    return out_arrays


def test_lane_code_equals_casadi_for_every_select_and_call():
    x = ca.SX.sym("x", 3)
    c = ca.SX.sym("c", 2)  # shared by the lanes
    a, b, z = x[0], x[1], x[2]
    exprs = [ca.fmin(a, b), ca.fmax(a, b), ca.if_else(a < b, z, c[0]), ca.logic_and(a > 0, b > 0),
             ca.logic_or(a > 0, b < 0), ca.logic_not(a > b), a <= b, a == b, a != b,
             ca.fabs(a) * c[1], ca.sqrt(ca.fabs(z)), ca.exp(-a * a), ca.sin(a) + ca.cos(b),
             ca.tanh(z), ca.atan2(a, b), a**3, ca.power(ca.fabs(a) + 1, b), 1 / (b + 3),
             ca.sign(a), ca.floor(z), ca.fmod(a, 0.7), -z, 2 * a]
    function = ca.Function("f", [x, c], [ca.vertcat(*exprs)])
    library, *_ = _lane_library(function, shared=(1,))
    rng = np.random.default_rng(4)
    lanes = 64
    values = rng.normal(size=(3, lanes))
    values[:, :4] = [[0.0, -0.0, 1.0, np.nan], [0.0, 0.0, 1.0, 2.0], [1.0, 2.0, 3.0, 4.0]]
    values[1, 5] = np.nan  # fmin/fmax: a NaN argument yields the other
    shared = np.array([0.25, -1.5])
    got = _run_lanes(library, function, [values, shared], lanes)[0]
    expected = np.column_stack([np.asarray(function(values[:, j], shared)).ravel()
                                for j in range(lanes)])
    np.testing.assert_array_equal(got, expected)  # NaNs equal where both are NaN


def test_an_operation_without_a_lane_form_is_named():
    x = ca.SX.sym("x")
    function = ca.Function("g", [x], [ca.erfinv(x)])
    with pytest.raises(ValueError, match="ERFINV"):
        lane_function(function, "g_lanes")

"""A law whose outputs are not finite real numbers: one rule for every backend.

The contract (:mod:`workbench.sim.simulation`): at every control instant the command,
the memory updates and the logged signals must be finite real numbers; the first that is
not ends the run with ``ValueError: controller NAME: its command is not a finite real
number at t = T s (got inf)`` — on the python backend (where ``math`` raises instead of
giving inf or nan), on casadi and c, and in the batched lanes (which stop the lane and
say which). A divergence before that instant ends the run first. The plug-ins are written
into ``tmp_path`` (as in ``tests/test_plugins.py``).
"""

import textwrap

import numpy as np
import pytest
from conftest import needs_compiler

from workbench.cli import main
from workbench.closed_loop import ClosedLoop
from workbench.codegen.compiler import build_library
from workbench.controllers.registry import get_controller
from workbench.core.params import SimulationSettings
from workbench.sim.batch import simulate_batch
from workbench.sim.simulation import simulate

pytestmark = needs_compiler

BACKENDS = ("python", "casadi", "c")

PLUGIN = textwrap.dedent('''
    """Laws that fail: at rest (t = 0) or at the control period `when`, counted by the
    memory n (n_k = k exactly)."""
    from dataclasses import dataclass
    from typing import ClassVar

    import sympy as sp

    from workbench.controllers.controller import Controller, Law, u
    from workbench.core.params import Interval, Parameters

    W = sp.Symbol("when", positive=True)
    n = sp.Symbol("n", real=True)
    m = sp.Symbol("m", real=True)


    @dataclass(frozen=True)
    class When(Parameters):
        when: float = 250.0
        ranges: ClassVar[dict] = {"when": Interval(1.0, 1e12, "")}


    def law(kind):
        def build(plant, plant_params, p, settings):
            z = {str(s): s for s in plant.states}
            damping = -1500 * z["zdot_s"]
            command, update, signals = damping, (n + 1, 0 * m), {"n_seen": n}
            if kind == "division at rest":
                command = 1 / z["z_s"]
            elif kind == "square root at rest":
                command = sp.sqrt(z["z_s"] - 1)
            elif kind == "overflow at rest":
                command = sp.exp(1000 + z["z_s"])
            elif kind == "command later":
                command = damping + 1 / (n - W)
            elif kind == "update later":
                update = (n + 1, 1 / (n - W))
            elif kind == "signal later":
                signals = {"n_seen": n, "log": sp.log(W - n) + u}
            elif kind == "runaway":  # diverges long before it would fail at `when`
                command = 1e6 * n + 1 / (n - W)
            elif kind == "imaginary command":
                command = damping + sp.I * z["z_s"]
            elif kind == "imaginary signal":
                signals = {"n_seen": n, "c": sp.I * u}
            return Law(command=command, memory=(n, m), initial=(0.0, 0.0), update=update,
                       signals=signals, values={W: p.when})
        return Controller(kind.replace(" ", "-"), kind, build, When)


    division_at_rest = law("division at rest")
    square_root_at_rest = law("square root at rest")
    overflow_at_rest = law("overflow at rest")
    command_later = law("command later")
    update_later = law("update later")
    signal_later = law("signal later")
    runaway = law("runaway")
    imaginary_command = law("imaginary command")
    imaginary_signal = law("imaginary signal")
    ''')

#: (attribute, what fails, its value, the control period it fails in: 0 or `when`)
FAILURES = [
    ("division_at_rest", "its command", "inf", 0),
    ("square_root_at_rest", "its command", "nan", 0),
    ("overflow_at_rest", "its command", "inf", 0),
    ("command_later", "its command", "inf", 250),
    ("update_later", "its update of m", "inf", 250),
    ("signal_later", "its signal log", "-inf", 250),
]


@pytest.fixture
def plugin(tmp_path):
    path = tmp_path / "failing_laws.py"
    path.write_text(PLUGIN)
    return path


def message(name, what, value, period, settings):
    t = period * settings.steps_per_control * settings.dt
    return (f"controller {name}: {what} is not a finite real number at t = {t:.12g} s "
            f"(got {value})")


@pytest.mark.parametrize("tau", [0.01, 0.0], ids=["delay", "no delay"])
@pytest.mark.parametrize("attribute, what, value, period", FAILURES,
                         ids=[f[0] for f in FAILURES])
def test_every_backend_reports_the_same_failure(attribute, what, value, period, tau, plugin):
    # 250 periods: beyond the casadi backend's first chunks (of d = 100 periods).
    settings = SimulationSettings(tau=tau, duration=0.05)
    loop = ClosedLoop.build(f"{plugin}:{attribute}", settings=settings)
    expected = message(loop.controller.name, what, value, period, settings)
    for backend in BACKENDS:
        with pytest.raises(ValueError) as info:
            simulate(loop, "bump", backend=backend)
        assert str(info.value) == expected, backend


def test_a_control_period_of_several_steps(plugin):
    # T_c = 5 dt: the instant is the period's first sample.
    settings = SimulationSettings(control_period=5e-4, tau=0.01, duration=0.2)
    loop = ClosedLoop.build(f"{plugin}:command_later", settings=settings)
    expected = message(loop.controller.name, "its command", "inf", 250, settings)
    assert expected.endswith("at t = 0.125 s (got inf)")
    for backend in BACKENDS:
        with pytest.raises(ValueError, match="^" + expected.replace("(", r"\(")
                           .replace(")", r"\)") + "$"):
            simulate(loop, "bump", backend=backend)


@pytest.mark.parametrize("tau", [0.01, 0.0], ids=["delay", "no delay"])
def test_a_divergence_before_the_failure_ends_the_run_first(tau, plugin):
    settings = SimulationSettings(tau=tau, duration=0.5)
    params = get_controller(f"{plugin}:runaway").parameters(when=2000.0)
    loop = ClosedLoop.build(f"{plugin}:runaway", controller_params=params, settings=settings)
    runs = [simulate(loop, "bump", backend=b) for b in BACKENDS]
    assert all(r.diverged for r in runs)
    assert len({r.diverged_at for r in runs}) == 1 and runs[0].diverged_at < 0.2


@pytest.mark.parametrize("attribute, what", [("imaginary_command", "its command"),
                                             ("imaginary_signal", "its signal c")])
def test_a_non_real_constant_is_refused_by_every_backend(attribute, what, plugin):
    loop = ClosedLoop.build(f"{plugin}:{attribute}", settings=SimulationSettings(
        duration=0.01))
    for backend in BACKENDS:
        with pytest.raises(ValueError, match=f"^controller {loop.controller.name}: {what} "
                           r"has a non-real constant \(I\)"):
            simulate(loop, "bump", backend=backend)


def test_the_failing_lane_stops_and_the_batch_says_which(plugin, monkeypatch):
    # A batch of three lanes of one structure; the middle one fails at period 7: the C
    # loop stops it there and says so (-(1 + lane)), and the batch raises the error the
    # single run of that lane raises (the backends agree on a failing law); the other
    # lanes, batched without it, are their single runs.
    settings = SimulationSettings(duration=0.05)
    spec = f"{plugin}:command_later"
    loops = [ClosedLoop.build(spec, controller_params=get_controller(spec).parameters(when=w),
                              settings=settings) for w in (1e9, 7.0, 1e9)]
    library = build_library(loops[0])
    returned = []
    real = library.wb_simulate_lanes

    def spy(*args):
        returned.append(real(*args))
        return returned[-1]

    monkeypatch.setattr(library, "wb_simulate_lanes", spy)
    with pytest.raises(ValueError, match="its command is not a finite real number at "
                       r"t = 0.0007 s \(got inf\)"):
        simulate_batch(loops, "bump")
    assert returned == [-2]
    runs = simulate_batch([loops[0], loops[2]], "bump")
    for run, loop in zip(runs, (loops[0], loops[2]), strict=True):
        single = simulate(loop, "bump", backend="c")
        np.testing.assert_array_equal(run.final_state, single.final_state)
        assert run.metrics()["rms_sprung_acc"] == pytest.approx(
            single.metrics()["rms_sprung_acc"], rel=1e-13)


@pytest.mark.parametrize("payload, words", [
    ("sp.I * z_s", "its command has a non-real constant (I)"),
    ("1 / z_s", "its command is not a finite real number at t = 0 s (got inf)"),
    ("sp.sqrt(z_s - 1)", "its command is not a finite real number at t = 0 s (got nan)"),
])
@pytest.mark.parametrize("backend", BACKENDS)
def test_the_reviews_payloads_are_one_error_line(payload, words, backend, tmp_path, capsys):
    path = tmp_path / "payload.py"
    path.write_text(textwrap.dedent(f'''
        import sympy as sp
        from workbench.controllers.controller import Controller, Law

        def build(plant, plant_params, p, settings):
            z_s = plant.states[0]
            return Law(command={payload})

        bad = Controller("bad", "Bad", build)
        '''))
    status = main(["simulate", "--controller", f"{path}:bad", "--backend", backend,
                   "--duration", "0.01"])
    err = capsys.readouterr().err.strip()
    assert status == 2 and err.startswith(f"error: controller bad: {words}"), err
    assert "\n" not in err


def test_the_python_message_stays_one_line_if_numpy_cannot_evaluate_the_law(plugin,
                                                                             monkeypatch):
    # The IEEE values are for the message only: if numpy cannot give them, the message
    # names the exception Python raised (still a ValueError naming the controller).
    from workbench.codegen import lowering

    def broken(*args):
        raise NameError("no numpy form")
    monkeypatch.setattr(lowering, "ieee_law_values", broken)
    loop = ClosedLoop.build(f"{plugin}:division_at_rest", settings=SimulationSettings(
        duration=0.01))
    with pytest.raises(ValueError) as info:
        simulate(loop, "bump")
    assert str(info.value) == (f"controller {loop.controller.name}: its law cannot be "
                               "evaluated at t = 0 s (ZeroDivisionError: float division by "
                               "zero)")

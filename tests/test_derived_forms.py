"""Derived once per structure: the cache of derived artefacts, the generated numeric code
and what it stands for (the sympy expressions it was printed from)."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
import sympy as sp

from workbench.closed_loop import ClosedLoop
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.controllers.law import REFERENCE, I, u
from workbench.core import brent
from workbench.core.cache import Store
from workbench.core.numeric_code import Function, load_source, python_source
from workbench.core.source_digest import derivation_key
from workbench.loop_structure import loop_structure
from workbench.models.quarter_car_declaration import QuarterCarParameters
from workbench.models.registry import PLANTS


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path / "cache"))
    return Store("test")


# --- the store -------------------------------------------------------------------------------

def test_an_entry_is_found_only_with_its_record(store):
    assert store.load("a") is None
    path = store.save("a", b"payload")
    assert store.load("a") == b"payload"
    record = json.loads(path.with_name("a.record").read_bytes())
    assert record["size"] == 7 and record["name"] == "a"


@pytest.mark.parametrize("damage", ["bytes changed", "record garbage", "record missing",
                                    "a directory", "a FIFO", "a symlink"])
def test_a_bad_entry_is_missing_and_healed(store, damage, tmp_path):
    path = store.save("a", b"payload")
    record = path.with_name("a.record")
    if damage == "bytes changed":
        path.write_bytes(b"PAYLOAD")
    elif damage == "record garbage":
        record.write_text("{")
    elif damage == "record missing":
        record.unlink()
    elif damage == "a directory":
        path.unlink()
        path.mkdir()
        (path / "inside").write_text("x")
    elif damage == "a FIFO":  # never opened for a blocking read
        path.unlink()
        os.mkfifo(path)
    else:
        path.unlink()
        (tmp_path / "elsewhere").write_bytes(b"payload")
        path.symlink_to(tmp_path / "elsewhere")
    assert store.load("a") is None  # refused, removed
    assert not os.path.lexists(path)
    store.save("a", b"again")
    assert store.load("a") == b"again"


def test_no_usable_directory_is_only_slower(tmp_path, monkeypatch):
    import tempfile

    from workbench.core import cache as core_cache
    (tmp_path / "file").write_text("")
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path / "file"))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "missing"))
    monkeypatch.setattr(core_cache, "_fallback_root", None)
    store = Store("test")
    assert store.save("a", b"x") is None and store.load("a") is None


# --- the keys ----------------------------------------------------------------------------------

def test_keys_follow_the_parts_and_the_sources(monkeypatch):
    from workbench.core import source_digest
    key = derivation_key("loop", ("adaptive",))
    assert key == derivation_key("loop", ("adaptive",)) != derivation_key("loop", ("lqr",))
    monkeypatch.setattr(source_digest, "package_digest", lambda: "another source tree")
    assert derivation_key("loop", ("adaptive",)) != key


# --- generated code ------------------------------------------------------------------------

def test_generated_code_keeps_every_branch_as_sympy_evaluates_it():
    x, a, b = sp.symbols("x a b", real=True)
    exprs = [sp.Heaviside(x - a), sp.Min(sp.Max(x, a), b).diff(x), sp.Abs(x).diff(x),
             sp.Piecewise((x, x > a), (a, True)), x**3 - 1 / b]
    f = load_source(python_source([Function("f", exprs)]))["f"]
    for values in ({"x": 1.0, "a": 1.0, "b": 2.0}, {"x": 2.0, "a": 1.0, "b": 2.0},
                   {"x": 0.0, "a": 1.0, "b": 2.0}, {"x": -0.5, "a": -1.0, "b": 3.0}):
        substituted = {sp.Symbol(k, real=True): sp.Float(v) for k, v in values.items()}
        expected = [float(e.subs(substituted)) for e in exprs]
        assert f(values) == pytest.approx(tuple(expected), rel=1e-15, abs=0)


def test_symbols_that_are_not_identifiers_and_vectors():
    odd, m = sp.Symbol("a.b c", real=True), sp.Symbol("m", real=True)
    f = load_source(python_source([Function("g", [[odd * m, m]], {"mem": (m,)})]))["g"]
    assert f({"a.b c": 3.0}, (2.0,)) == ((6.0, 2.0),)


# --- a loop's structure -------------------------------------------------------------------

def _sympy_at_rest(loop):
    """The law's Jacobians at rest straight from sympy (the old linearisation's way)."""
    law, plant = loop.law, loop.plant
    inputs = (*plant.states, *REFERENCE, I, plant.actuator)
    rest = {**dict.fromkeys(inputs, 0), **dict(zip(law.memory, law.initial, strict=True))}
    updates = [e.xreplace({u: law.command}) for e in law.update]

    def numbers(exprs, symbols):
        jacobian = sp.Matrix(exprs).jacobian(sp.Matrix(list(symbols)))
        return np.array(jacobian.xreplace(loop.values).subs(rest).evalf(), dtype=float)

    row = numbers([law.command], (*plant.states, I, plant.actuator))[0]
    kept = numbers(updates, law.memory) if law.memory else np.zeros((0, 0))
    moved = numbers(updates, inputs) if law.memory else np.zeros((0, len(inputs)))
    return row, kept, moved


@pytest.mark.parametrize("controller", ["adaptive", "adaptive-nocomp", "skyhook", "lqr",
                                        "passive"])
@pytest.mark.parametrize("plant", list(PLANTS))
def test_the_generated_law_at_rest_is_the_sympy_one(controller, plant):
    loop = ClosedLoop.build(controller, plant, plant_params=PLANTS[plant].parameters(m_s=333.0),
                            controller_params=AdaptiveParameters(k1=7.0) if "adaptive" in controller
                            or controller == "passive" else None)
    structure = loop.structure
    values = dict(zip(structure.parameters, loop.parameter_vector.tolist(), strict=True))
    at_rest = structure.law_at_rest(values, loop.numbers.initial)
    row, kept, moved = _sympy_at_rest(loop)
    scale = max(1.0, float(np.max(np.abs(row))))
    np.testing.assert_allclose(at_rest["command_row"], row, rtol=1e-14, atol=1e-15 * scale)
    if structure.memory:
        np.testing.assert_allclose(at_rest["kept"], kept, rtol=1e-14, atol=0)
        np.testing.assert_allclose(at_rest["moved"], moved, rtol=1e-14, atol=1e-18)


def test_a_memory_on_its_clip_is_treated_as_sympy_treats_it():
    """θ̂(0) on θ_max: the clip's derivative is sympy's Heaviside(0) = 1/2, so the memory
    is not constant to first order and the linearisation refuses it, as before."""
    from workbench.lti.linear_loop import linearize
    gains = AdaptiveParameters(theta_hat0=AdaptiveParameters().theta_max)
    loop = ClosedLoop.build("adaptive", controller_params=gains)
    _, kept, _ = _sympy_at_rest(loop)
    assert kept[0, 0] == 0.5
    with pytest.raises(ValueError, match="is a dynamic state of the loop"):
        linearize(loop)


def test_the_structure_is_read_back_without_deriving(monkeypatch):
    loop = ClosedLoop.build("lqr", plant_params=QuarterCarParameters(m_s=301.0))
    first = loop.structure
    from workbench import loop_structure as module
    monkeypatch.setattr(module, "_MEMO", {})  # a new process: only the disk cache
    monkeypatch.setattr(module, "_symbolic_parts", lambda loop: pytest.fail("derived again"))
    again = loop_structure(ClosedLoop.build("lqr", plant_params=QuarterCarParameters(m_s=302.0)))
    assert again.key == first.key and again.parameters == first.parameters
    assert again.rows == first.rows


def test_a_plant_of_its_own_is_keyed_by_its_expressions():
    from workbench.models.quarter_car import quarter_car
    linear = quarter_car(spring=lambda deflection: 5000.0 * deflection, name="linear-car")
    builtin = ClosedLoop.build("skyhook")
    own = ClosedLoop.build("skyhook", linear)
    assert own.structure.key != builtin.structure.key
    np.testing.assert_array_equal(own.plant.linearization(QuarterCarParameters())["a"][1, :2],
                                  [-5000.0 / 324.0, -1000.0 / 324.0])


# --- Brent --------------------------------------------------------------------------------------

def test_brent_against_scipy(rng):
    from scipy import optimize
    for _ in range(200):
        c, p = rng.uniform(-5, 5), int(rng.choice([1, 3, 5]))

        def f(x, c=c, p=p):
            return (x - c) ** p * (1 + 0.1 * math.sin(x))
        a, b = c - rng.uniform(0.1, 20), c + rng.uniform(0.1, 20)
        ours = brent.root(f, a, b, xtol=1e-300)
        theirs = optimize.brentq(f, a, b, xtol=1e-300, rtol=4 * np.finfo(float).eps,
                                 maxiter=500)
        assert ours == pytest.approx(theirs, rel=8 * np.finfo(float).eps, abs=1e-300)
        _, fx = brent.minimum(lambda v, c=c: math.cosh(v - c) + 0.01 * v, a, b)
        best = optimize.minimize_scalar(lambda v, c=c: math.cosh(v - c) + 0.01 * v,
                                        bounds=(a, b), method="bounded",
                                        options={"xatol": 1e-12})
        assert fx <= best.fun * (1 + 1e-15)
    with pytest.raises(ValueError, match="differ in sign"):
        brent.root(lambda x: x * x + 1, -1.0, 1.0)


# --- the review of the cache keys: only the workbench's own code is keyed by name -----------

def _skyhook_on_the_wheel(plant, params, settings):
    from workbench.controllers.law import Law
    c = sp.Symbol("c_sky", real=True)
    return Law(command=-c * plant.states[3], parameters=(c,))  # ż_u, not ż_s


def test_a_built_in_with_replaced_functions_is_not_served_the_built_in_s_forms():
    import dataclasses

    from workbench.controllers.registry import get_controller
    skyhook = get_controller("skyhook")
    built_in = ClosedLoop.build(skyhook)
    warm = built_in.structure  # the built-in's entry, in memory and on disk
    replaced = dataclasses.replace(skyhook, name="wheelhook", structure=_skyhook_on_the_wheel)
    assert skyhook.own_source_key is not None and replaced.own_source_key is None
    loop = ClosedLoop.build(replaced)
    values = dict(zip(loop.structure.parameters, loop.parameter_vector.tolist(), strict=False))
    row = loop.structure.law_at_rest(values, ())["command_row"]
    states = [str(s) for s in loop.plant.symbolic.states]
    # The law's own expression: −c ż_u, nothing on ż_s (the built-in's row is the reverse).
    expected = [float(sp.diff(loop.law.command, s).subs(loop.values)) for s in
                loop.plant.symbolic.states]
    assert list(row[:len(states)]) == pytest.approx(expected, abs=0)
    built_values = dict(zip(warm.parameters, built_in.parameter_vector.tolist(), strict=False))
    built_row = warm.law_at_rest(built_values, ())["command_row"]
    assert list(row[:len(states)]) != list(built_row[:len(states)])


def test_a_plant_with_a_replaced_model_is_not_keyed_as_the_built_in():
    import dataclasses
    quarter_car = PLANTS["quarter-car"]
    replaced = dataclasses.replace(quarter_car, model=lambda: quarter_car.symbolic)
    assert quarter_car.own_source_key is not None and replaced.own_source_key is None
    assert replaced.key != quarter_car.key  # keyed by its expressions, not by the name


PLUGIN = '''
from dataclasses import dataclass
from typing import ClassVar
from workbench.controllers.controller import Controller, LawNumbers
from workbench.core.params import Interval, Parameters

@dataclass(frozen=True)
class P(Parameters):
    c: float = 1000.0
    ranges: ClassVar[dict] = {"c": Interval(0.0, 1e6, "N s/m")}

def structure(plant, params, settings):
    import sympy as sp
    from workbench.controllers.law import Law
    c = sp.Symbol("c_my", real=True)
    return Law(command=-c * plant.states[STATE], parameters=(c,))

def numbers(plant, plant_params, params, settings):
    return LawNumbers(values={"c_my": params.c})

mine = Controller("mine", "Mine", parameters=P, structure=structure, numbers=numbers,
                  source_key=("mine",))
'''


@pytest.mark.slow
def test_an_edited_plug_in_that_claims_a_source_key_is_derived_again(tmp_path):
    # A plug-in may declare a source_key, but no digest covers its file: it must be keyed
    # by its expressions, or an edit of its law would be served the old compiled library.
    import subprocess
    import sys
    plugin = tmp_path / "mine.py"
    probe = ("import numpy as np\nfrom workbench.sim.simulation import simulate\n"
             "from workbench.core.params import SimulationSettings\n"
             "s = SimulationSettings(duration=1.5)\n"
             f"print(*[float(np.max(np.abs(simulate('{plugin}:mine', 'bump', settings=s, "
             "backend=b).series['u']))) for b in ('python', 'c')])\n")
    env = {**os.environ, "WORKBENCH_CACHE": str(tmp_path / "cache")}
    results = []
    for state in (1, 3):  # ż_s, then ż_u
        plugin.write_text(PLUGIN.replace("STATE", str(state)))
        done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                              env=env, timeout=300, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        python, c = map(float, done.stdout.split())
        assert c == pytest.approx(python, rel=1e-9)  # the c backend runs the file's law
        results.append(python)
    assert results[0] != pytest.approx(results[1], rel=1e-3)  # the edit changed the law


@pytest.mark.parametrize("foreign", ["writable by every user", "owned by another user"])
def test_an_entry_another_user_could_have_written_is_never_executed(store, tmp_path, foreign,
                                                                   monkeypatch):
    # The record guards against corruption only: whoever can write the cache can write a
    # matching record too. Generated code another user could have planted is not run.
    from workbench.core import numeric_code
    from workbench.core.numeric_code import load_functions
    monkeypatch.setattr(numeric_code, "_loaded", {})  # this process has loaded nothing
    marker = tmp_path / "ran"
    planted = f"open({str(marker)!r}, 'w').close()\ndef f():\n    return 1\n".encode()
    path = store.save("m.py", planted)  # a sound entry, record and all
    if foreign == "owned by another user":
        if os.geteuid() != 0:
            pytest.skip("only root can give a file to another user")
        os.chown(path, 65534, 65534)
        os.chown(path.with_name("m.py.record"), 65534, 65534)
    else:
        os.chmod(path, 0o666)
    functions = load_functions(store, "m.py", lambda: "def f():\n    return 2\n")
    assert not marker.exists()
    assert functions["f"]() == 2  # generated again by the workbench
    assert store.load("m.py") == b"def f():\n    return 2\n"  # and the entry healed


def test_a_cache_directory_every_user_can_write_is_not_used(tmp_path, monkeypatch, capsys):
    from workbench.core import cache
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    monkeypatch.setenv("WORKBENCH_CACHE", str(shared))
    monkeypatch.setattr(cache, "_warned", set())
    root = cache.cache_root()
    assert root != shared
    assert "writable by every user" in capsys.readouterr().err


def test_sources_changed_during_the_process_bypass_the_derived_caches(store, monkeypatch):
    # A source file modified after the package was imported: the code running may not be
    # the code the keys hash (the review edited a law file under a running process and a
    # fresh process was served the old law). Then nothing is read or written by key.
    import workbench
    from workbench.codegen import compiler
    from workbench.core.source_digest import sources_changed
    path = store.save("a", b"before")
    assert not sources_changed() and store.load("a") == b"before"
    from workbench.core import source_digest
    monkeypatch.setattr(source_digest, "_changed", False)  # restored after: no leak
    monkeypatch.setattr(workbench, "_IMPORTED_AT", 0)  # every file is newer than that
    assert sources_changed()
    assert store.load("a") is None and path.exists()  # not read, not removed either
    assert store.save("b", b"after") is None and not path.with_name("b").exists()
    calls = []
    monkeypatch.setattr(compiler, "load_shared", lambda source, stem, flags: calls.append(
        (source, stem)) or "library")
    assert compiler.load_derived("some identity", lambda: "int x;", "wb_x") == "library"
    assert calls == [("int x;", "wb_x")]  # keyed by the source it generated, not by name

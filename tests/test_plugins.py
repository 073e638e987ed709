"""Every (plant, controller) pair through every backend, and a user's own controller file.

* backend agreement: python, casadi and c on the same run, 1e-9 relative, every row;
* symbolic agreement: the lambdified and the casadi forms of the plant, its outputs and
  the law against the sympy expressions evaluated by mpmath at 30 digits, 1e-12;
* a plug-in written here into ``tmp_path`` (a controller with memory that reads the
  window integral and the arriving command) through the three backends, the command line
  and the C package;
* the paper's results unchanged (to 1e-12) since the controllers became plug-ins, against
  numbers recorded from the implementation before (``tests/data/before_plugins.json``).
"""

import json
import math
import shutil
import textwrap
from pathlib import Path

import mpmath
import numpy as np
import pytest
import sympy as sp

from workbench.cli import main
from workbench.closed_loop import ClosedLoop
from workbench.codegen import lowering
from workbench.codegen.casadi_loop import casadi_functions
from workbench.controllers.registry import CONTROLLERS, get_controller
from workbench.core.params import SimulationSettings
from workbench.explore.scenarios import scenarios
from workbench.models.registry import PLANTS
from workbench.sim.simulation import simulate

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "groundhook.py"
PAIRS = [(p, c) for p in PLANTS for c in (*CONTROLLERS, f"{EXAMPLE}:groundhook")]
SHORT = SimulationSettings(duration=1.6)  # the bump (from 1 s) is in


def pair_id(pair):
    plant, controller = pair
    return f"{plant}/{Path(controller).name if '.py:' in controller else controller}"


def assert_agree(a, b, rtol=1e-9):
    assert a.t.size == b.t.size and a.diverged == b.diverged
    assert a.loop.rows == b.loop.rows
    for name in a.loop.rows:
        x, y = a.series[name], b.series[name]
        scale = max(float(np.max(np.abs(x))) if x.size else 0.0, 1e-300)
        assert np.max(np.abs(x - y), initial=0.0) <= rtol * scale, name
    scale = np.array([max(np.max(np.abs(a.series[n])), 1e-300) for n in a.plant.state_names])
    assert np.all(np.abs(a.final_state - b.final_state) <= rtol * scale)


@pytest.mark.parametrize("pair", PAIRS, ids=pair_id)
def test_backends_agree_on_every_pair(pair):
    plant, controller = pair
    loop = ClosedLoop.build(controller, plant, settings=SHORT)
    reference = simulate(loop, "bump")
    assert reference.t.size > 1000
    for backend in ("casadi", "c"):
        assert_agree(reference, simulate(loop, "bump", backend=backend))


def _mp(expr, values, point):
    """``expr`` at ``point`` ({symbol: float}) with mpmath at 30 digits."""
    exact = {s: sp.Float(v, 30) for s, v in {**values, **point}.items()}
    return complex(sp.sympify(expr).xreplace(exact).evalf(30, chop=False))


@pytest.mark.parametrize("pair", PAIRS, ids=pair_id)
def test_generated_forms_match_the_sympy_expressions(pair, rng):
    plant_name, controller = pair
    loop = ClosedLoop.build(controller, plant_name)
    plant, law = loop.plant, loop.law
    values = loop.values
    rhs, outputs, control = (lowering.plant_function(loop), lowering.output_function(loop),
                             lowering.control_function(loop))
    functions = casadi_functions(loop)
    nx, nm = len(plant.states), len(law.memory)
    scales = {"z_s": 0.05, "zdot_s": 0.5, "z_u": 0.02, "zdot_u": 1.0, "f_a": 500.0}
    with mpmath.workdps(30):
        for _ in range(20):
            x = [rng.normal(0, scales.get(n, 1.0)) for n in plant.state_names]
            u_d, q, qd = rng.normal(0, [500, 0.05, 1.0])
            ref = list(rng.normal(0, [0.01, 0.1, 1.0]))
            integral = float(rng.normal(0, 5.0))
            memory = [v * (1 + 0.1 * rng.normal()) + 0.01 * rng.normal()
                      for v in law.initial]
            point = dict(zip(lowering.plant_arguments(loop), [*x, u_d, q, qd], strict=True))
            expected = [_mp(e, values, point).real for e in plant.rhs]
            y_expected = [_mp(e, values, point).real for e in plant.outputs.values()]
            for got in (rhs(*x, u_d, q, qd),
                        np.asarray(functions["wb_plant"](x, u_d, q, qd)).ravel()):
                np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
            for got in (outputs(*x, u_d, q, qd),
                        np.asarray(functions["wb_outputs"](x, u_d, q, qd)).ravel()):
                np.testing.assert_allclose(got, y_expected, rtol=1e-12, atol=1e-9)
            args = [*x, *ref, integral, u_d, *memory]
            point = dict(zip(lowering.law_arguments(loop), args, strict=True))
            expected = [_mp(e, values, point).real for e in lowering.law_expressions(loop)]
            u, m_next, signals = functions["wb_control"](x, ref, integral, u_d, memory or [])
            casadi_out = [float(u), *np.asarray(m_next).ravel(), *np.asarray(signals).ravel()]
            assert len(casadi_out) == 1 + nm + len(law.signals)
            for got in (control(*args), casadi_out):
                np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12 * max(
                    1.0, max(abs(e) for e in expected)))
    assert nx == len(x)


# --- a controller of the user's own -------------------------------------------------------

PLUGIN = textwrap.dedent('''
    """A test plug-in: a PD-like law on the body with a leaky memory of the window integral
    and of the arriving command (reads every kind of input the interface offers)."""
    from dataclasses import dataclass
    from typing import ClassVar

    import sympy as sp

    from workbench.controllers.controller import I, T_c, Controller, Law, u, x1r
    from workbench.core.params import Interval, Parameters


    @dataclass(frozen=True)
    class Gains(Parameters):
        kp: float = 8000.0
        kd: float = 1500.0
        leak: float = 5.0
        ranges: ClassVar[dict] = {"kp": Interval(0.0, 1e6, "N/m"),
                                  "kd": Interval(0.0, 1e6, "N·s/m"),
                                  "leak": Interval(0.0, 1e3, "1/s")}


    def build(plant, plant_params, p, settings):
        states = {str(s): s for s in plant.states}
        z, v = states["z_s"], states["zdot_s"]
        m = sp.Symbol("mem", real=True)
        command = -p.kp * (z - x1r) - p.kd * v - 0.1 * m - 10.0 * I
        update = m + T_c * (-p.leak * m + 0.01 * (u - plant.actuator))
        return Law(command=command, memory=(m,), initial=(0.0,), update=(update,),
                   signals={"mem": m, "sum": u + plant.actuator})


    mine = Controller("mine", "My controller", build, Gains, "a test plug-in")
    not_a_controller = 3
    ''')


@pytest.fixture
def plugin(tmp_path):
    path = tmp_path / "my_controller.py"
    path.write_text(PLUGIN)
    return path


def test_plugin_through_every_backend_and_the_cli(plugin, capsys):
    spec = f"{plugin}:mine"
    loop = ClosedLoop.build(spec, settings=SHORT, controller_params=get_controller(spec).parameters(
        kp=9000.0))
    results = {b: simulate(loop, "bump", backend=b) for b in ("python", "casadi", "c")}
    assert not results["python"].diverged
    assert np.max(np.abs(results["python"].series["mem"])) > 1e-9  # the memory is used
    for backend in ("casadi", "c"):
        assert_agree(results["python"], results[backend])
    # The command line: its parameters are flags, its results the library's.
    for backend in ("python", "c"):
        assert main(["simulate", "--controller", spec, "--kp", "9000", "--duration", "1.6",
                     "--backend", backend, "--json"]) == 0
        data = json.loads(capsys.readouterr().out)
        assert data["parameters"]["kp"] == 9000.0 and data["controller"] == spec
        assert data["metrics"]["rms_sprung_acc"] == pytest.approx(
            results["python"].metrics()["rms_sprung_acc"], rel=1e-9)


def test_plugin_codegen_demo_matches_python(plugin, tmp_path, capsys):
    if shutil.which("make") is None:
        pytest.skip("make not installed")
    from workbench.codegen.package import build_demo, run_demo
    spec = f"{plugin}:mine"
    out = tmp_path / "package"
    assert main(["codegen", "--controller", spec, "--out", str(out), "--duration", "1.6"]) == 0
    demo = run_demo(build_demo(out, "demo"))
    loop = ClosedLoop.build(spec, settings=SHORT)
    expected = simulate(loop, "bump").metrics()["rms_sprung_acc"]
    assert demo["rms_sprung_acc"] == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("spec, words", [
    ("{path}:nothing", "no attribute 'nothing' (it defines mine)"),
    ("{path}:not_a_controller", "not_a_controller is a int, not a"),
    ("{dir}/missing.py:mine", "missing.py: no such file"),
    ("{path}", "controller must be one of"),
    ("{path}:1x", "PATH.py:NAME with NAME a Python identifier"),
])
def test_plugin_errors_name_the_file_and_what_is_missing(spec, words, plugin, capsys):
    text = spec.format(path=plugin, dir=plugin.parent)
    assert main(["simulate", "--controller", text, "--duration", "0.01"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and words in err and "\n" not in err, err


def test_plugin_that_fails_to_run_is_one_error_line(tmp_path, capsys):
    bad = tmp_path / "bad.py"
    bad.write_text("raise RuntimeError('my bug')\n")
    assert main(["simulate", "--controller", f"{bad}:x"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: controller plug-in {bad}: running it raised RuntimeError: my bug"


def test_plugin_reading_an_unknown_symbol_is_refused(tmp_path):
    path = tmp_path / "sneaky.py"
    path.write_text(PLUGIN.replace("- 10.0 * I", "- 10.0 * sp.Symbol('secret')"))
    with pytest.raises(ValueError, match="its command reads secret"):
        ClosedLoop.build(f"{path}:mine")


def test_parameter_of_another_controller_is_refused(capsys):
    assert main(["simulate", "--controller", "skyhook", "--k1", "3"]) == 2
    err = capsys.readouterr().err
    assert "--k1: not a parameter of controller 'skyhook'" in err


# --- the paper's numbers, unchanged ---------------------------------------------------------

RECORDED = json.loads((Path(__file__).parent / "data" / "before_plugins.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("road", ["bump", "iso-c"])
def test_table3_unchanged_since_controllers_became_plugins(road):
    road_obj, settings = scenarios()[road]
    for controller in ("passive", "adaptive", "adaptive-nocomp"):
        metrics = simulate(controller, road_obj, settings=settings).metrics()
        for key, value in RECORDED["table3"][f"{road}/{controller}"].items():
            if value is None:
                assert metrics[key] is None, key
            else:
                assert metrics[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key


def test_reference_runs_unchanged_since_controllers_became_plugins():
    from workbench.controllers.adaptive import AdaptiveParameters
    for key, recorded in RECORDED["runs"].items():
        controller, e2, _ = key.split("/")
        result = simulate(controller, "bump", controller_params=AdaptiveParameters(e2_theta=e2),
                          reference="0.01*sin(2*pi*t)")
        metrics = result.metrics()
        for name in ("rms_sprung_acc", "rms_tracking_error", "max_suspension_travel"):
            assert metrics[name] == pytest.approx(recorded[name], rel=1e-12), (key, name)
        np.testing.assert_allclose(result.final_state, recorded["final_state"], rtol=1e-9,
                                   atol=1e-15)
        assert math.isclose(float(result.theta_hat[-1]), recorded["theta_hat_end"],
                            rel_tol=1e-12)


# --- nothing downstream of the controllers asks which controller it runs ---------------------

MACHINERY = ["closed_loop.py", "models", "sim", "lti", "codegen"]


def _code_strings(path: Path) -> list[tuple[int, str]]:
    """String constants of a module that are not docstrings, with their line."""
    import ast
    tree = ast.parse(path.read_text())
    docstrings = {id(node.body[0].value) for node in ast.walk(tree)
                  if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef)
                  and node.body and isinstance(node.body[0], ast.Expr)
                  and isinstance(node.body[0].value, ast.Constant)}
    return [(node.lineno, node.value) for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, str)
            and id(node) not in docstrings]


def test_no_machinery_module_names_a_controller():
    root = Path(__file__).resolve().parents[1] / "workbench"
    names = set(CONTROLLERS)
    found = []
    for entry in MACHINERY:
        for path in ([root / entry] if entry.endswith(".py") else (root / entry).rglob("*.py")):
            found += [f"{path.relative_to(root)}:{line}: {text!r}"
                      for line, text in _code_strings(path) if text in names
                      # the margin's reason for a law with no feedback, not a name
                      and not (path.name == "margins.py" and text == "passive")]
    assert found == []


# --- the command line, for every controller -------------------------------------------------

def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("controller", ["skyhook", "lqr", "lqr-predictor"])
def test_simulate_json_agrees_across_backends_and_reports_parameters(controller, capsys):
    docs = {b: _json(capsys, ["simulate", "--controller", controller, "--duration", "1.6",
                              "--backend", b, "--json"]) for b in ("python", "casadi", "c")}
    reference = docs["python"]["metrics"]
    for doc in docs.values():
        assert doc["controller"] == controller and doc["plant"] == "quarter-car"
        for key, value in reference.items():
            if value is not None:
                assert doc["metrics"][key] == pytest.approx(value, rel=1e-9), key
    parameters = docs["python"]["parameters"]
    declared = get_controller(controller).parameter_names()
    assert set(declared) <= set(parameters) and "k1" not in parameters
    if controller.startswith("lqr"):
        assert len(parameters["gain"]) == 4 and all(isinstance(g, float)
                                                     for g in parameters["gain"])


def test_actuator_plant_from_the_command_line(capsys):
    docs = [_json(capsys, ["simulate", "--controller", "skyhook", "--plant",
                           "quarter-car-actuator", "--omega-a", "60", "--duration", "1.6",
                           "--backend", b, "--json"]) for b in ("python", "casadi", "c")]
    for doc in docs:
        assert doc["plant"] == "quarter-car-actuator" and doc["parameters"]["omega_a"] == 60
        assert doc["metrics"]["rms_sprung_acc"] == pytest.approx(
            docs[0]["metrics"]["rms_sprung_acc"], rel=1e-9)
    assert main(["simulate", "--controller", "skyhook", "--omega-a", "60"]) == 2
    assert "--omega-a: not a parameter" in capsys.readouterr().err


def test_margin_and_freq_for_any_supported_controller(capsys):
    from workbench.lti.margins import margin_summary
    for controller in ("skyhook", "lqr"):
        doc = _json(capsys, ["margin", "--controller", controller, "--json"])
        expected = margin_summary(ClosedLoop.build(controller))
        assert doc["margins"][controller]["delay_margin"] == expected["delay_margin"]
        assert 0.01 < expected["delay_margin"] < 1.0
    assert main(["margin", "--controller", "lqr-predictor"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: controller lqr-predictor") and "\n" not in err
    doc = _json(capsys, ["freq", "--controller", "lqr", "--points", "20", "--json"])
    assert set(doc["exact"]) == set(PLANTS["quarter-car"].outputs)
    assert len(doc["exact"]["sprung_acc"]) == 20 and doc["parameters"]["gain"]


@pytest.mark.slow
def test_compare_command(tmp_path, capsys):
    figure = tmp_path / "compare.png"
    doc = _json(capsys, ["compare", "--controller", f"passive,skyhook,{EXAMPLE}:groundhook",
                         "--out", str(figure), "--json"])
    assert [c["controller"] for c in doc["controllers"]] == [
        "passive", "skyhook", f"{EXAMPLE}:groundhook"]
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = {c["controller"]: c for c in doc["controllers"]}
    bump = simulate("skyhook", "bump").metrics()
    assert rows["skyhook"]["roads"]["bump"]["metrics"]["rms_sprung_acc"] == pytest.approx(
        bump["rms_sprung_acc"], rel=1e-9)
    assert rows["passive"]["delay_margin"]["reason"] == "passive"
    assert rows["skyhook"]["delay_margin"]["method"].startswith("exact")


# --- hostile plug-ins: every mistake is one error line, nothing silently wrong --------------

HEADER = '''
from dataclasses import dataclass
from typing import ClassVar
import sympy as sp
from workbench.controllers.controller import I, T_c, Controller, Law, u
from workbench.core.params import Interval, Parameters
'''


def _write(tmp_path, body: str, name: str = "hostile.py") -> Path:
    path = tmp_path / name
    path.write_text(HEADER + textwrap.dedent(body))
    return path


HOSTILE = {
    "build raises": ('''
        def build(plant, plant_params, params, settings):
            raise RuntimeError("my bug")
        c = Controller("c", "C", build)
        ''', "controller c: building its law raised RuntimeError: my bug"),
    "field without a range": ('''
        @dataclass(frozen=True)
        class P(Parameters):
            gain: float = 1.0
        c = Controller("c", "C", lambda *a: Law(command=0), P)
        ''', "P.gain declares no range"),
    "parameter named like an option": ('''
        @dataclass(frozen=True)
        class P(Parameters):
            road: float = 1.0
            ranges: ClassVar[dict] = {"road": Interval(0.0, 2.0, "")}
        c = Controller("c", "C", lambda *a: Law(command=0), P)
        ''', "parameter 'road' clashes with the command's option --road"),
    "parameter named like the plant's": ('''
        @dataclass(frozen=True)
        class P(Parameters):
            m_s: float = 1.0
            ranges: ClassVar[dict] = {"m_s": Interval(0.0, 2.0, "kg")}
        c = Controller("c", "C", lambda *a: Law(command=0), P)
        ''', "parameter 'm_s' of the controller clashes with the plant's"),
    "exit in the file": ('''
        raise SystemExit(3)
        ''', "running it raised SystemExit: 3"),
    "nan constant": ('''
        def build(plant, plant_params, params, settings):
            return Law(command=sp.nan * plant.states[1])
        c = Controller("c", "C", build)
        ''', "its command has a non-finite constant"),
    "nan value": ('''
        k = sp.Symbol("k", real=True)
        def build(plant, plant_params, params, settings):
            return Law(command=-k * plant.states[1], values={k: float("nan")})
        c = Controller("c", "C", build)
        ''', "numbers must be finite (got k = nan)"),
    "memory named like an input": ('''
        def build(plant, plant_params, params, settings):
            z = plant.states[0]
            return Law(command=-1000 * z, memory=(z,), initial=(0.0,), update=(z,))
        c = Controller("c", "C", build)
        ''', "memory symbols z_s are also inputs"),
    "text as the command": ('''
        def build(plant, plant_params, params, settings):
            return Law(command="__import__('os').system('touch pwned')")
        c = Controller("c", "C", build)
        ''', "command must be a sympy expression or a number (got the str"),
    "symbol without assumptions": ('''
        def build(plant, plant_params, params, settings):
            return Law(command=-1000 * sp.Symbol("zdot_s"))
        c = Controller("c", "C", build)
        ''', "a symbol of that name exists with other assumptions"),
}


@pytest.mark.parametrize("case", HOSTILE)
def test_hostile_plugin_is_one_error_line(case, tmp_path, capsys):
    body, words = HOSTILE[case]
    path = _write(tmp_path, body)
    status = main(["simulate", "--controller", f"{path}:c", "--duration", "0.01"])
    err = capsys.readouterr().err.strip()
    assert status == 2 and err.startswith("error: ") and "\n" not in err, err
    assert words in err, err


def test_a_filtered_law_is_not_linearised_as_if_its_memory_were_frozen(tmp_path, capsys):
    # u = −c·v_f with v_f a low-pass filter of ż_s: the memory moves, the loop is not
    # skyhook's; the linearisation refuses it instead of freezing v_f at 0 (u ≡ 0).
    path = _write(tmp_path, '''
        def build(plant, plant_params, params, settings):
            vf = sp.Symbol("vf", real=True)
            v = plant.states[1]
            return Law(command=-15000.0 * vf, memory=(vf,), initial=(0.0,),
                       update=(vf + T_c * 50.0 * (v - vf),))
        c = Controller("c", "C", build)
        ''')
    assert main(["margin", "--controller", f"{path}:c"]) == 2
    assert "is a dynamic state of the loop" in capsys.readouterr().err
    from workbench.explore.compare import compare
    comparison = compare([f"{path}:c"], short=True)
    assert comparison.margins[f"{path}:c"]["method"].startswith("simulated")


def test_plot_of_any_controller(tmp_path):
    import matplotlib.pyplot as plt

    from workbench.paper.figures import plot_result
    for controller in ("skyhook", "lqr-predictor"):
        fig = plot_result(simulate(controller, "bump", settings=SimulationSettings(
            duration=1.2)))
        assert len(fig.axes) == 4 and fig.axes[1].lines
        plt.close(fig)

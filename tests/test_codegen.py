"""Generated C against the symbolic loop; the embedded package builds, runs and is clean for
every controller and plant."""

import os
import re
import shutil
import subprocess

import numpy as np
import pytest
import sympy as sp
from conftest import needs_compiler

from workbench.closed_loop import ClosedLoop
from workbench.codegen.compiler import (
    STRICT_FLAGS,
    CompilerNotFoundError,
    build_library,
    compiler_command,
    find_compiler,
)
from workbench.codegen.lowering import control_function
from workbench.codegen.package import (
    MAX_PACKAGE_DELAY_STEPS,
    build_demo,
    c_identifier,
    package_files,
    packaged_delay_line,
    run_demo,
)
from workbench.codegen.package import write_package as package_of_prefix
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.controllers.controller import Controller, Law
from workbench.core.params import SimulationSettings
from workbench.models.actuator_lag import QuarterCarActuatorParameters
from workbench.sim.delay_line import DelayLine
from workbench.sim.package_verification import verify_generated_c
from workbench.sim.simulation import simulate

pytestmark = needs_compiler

#: (controller, plant) of the package tests: every active built-in law on the paper's car,
#: and laws without memory and with a 5-value memory on the 5-state car.
CASES = [("adaptive", "quarter-car"), ("adaptive-nocomp", "quarter-car"),
         ("skyhook", "quarter-car"), ("lqr", "quarter-car"), ("lqr-predictor", "quarter-car"),
         ("skyhook", "quarter-car-actuator"), ("lqr-predictor", "quarter-car-actuator")]
IDS = [f"{c}/{p}" for c, p in CASES]
#: The demo in double against the python backend (the same arithmetic in another order).
DOUBLE_RTOL = 1e-9
#: The demo with the controller in float (the plant in double) against the python backend:
#: float's 6e-8 per operation, amplified by the law (measured: 1e-8 for adaptive, whose
#: θ̂ is accumulated compensated; 2.4e-6 before).
FLOAT_RTOL = 1e-4
STRICT = list(STRICT_FLAGS)


def write_package(out, loop, precision="double", name="out", prefix="wb"):
    """The package under the templates' own prefix ``wb`` (these tests read its files by
    those names); the default prefix, the controller's name, has its own tests."""
    return package_of_prefix(out, loop, precision, name, prefix=prefix)



@pytest.mark.parametrize(("controller", "plant"), CASES, ids=IDS)
def test_generated_c_matches_sympy_at_random_points(controller, plant):
    # Compiled generated C against the loop's sympy expressions evaluated by mpmath (30
    # digits); the adaptive law with a visible adaptive rate.
    params = AdaptiveParameters(r=1e-3) if controller.startswith("adaptive") else None
    loop = ClosedLoop.build(controller, plant, controller_params=params)
    worst = verify_generated_c(points=300, loop=loop)
    assert set(worst) == {"wb_plant", "wb_outputs", "wb_control"}
    assert max(worst.values()) < 1e-12, worst


def test_verify_generated_c_can_fail(monkeypatch):
    loop = ClosedLoop.build("adaptive", controller_params=AdaptiveParameters(r=1e-3))
    worst = verify_generated_c(loop, points=50)
    assert max(worst.values()) < 1e-12, worst
    # A wrong reference shows: the law's command off by one part in a million.
    from workbench.codegen import lowering
    real = lowering.law_expressions
    monkeypatch.setattr(lowering, "law_expressions",
                        lambda loop: [real(loop)[0] * (1 + sp.Float(1e-6)), *real(loop)[1:]])
    assert verify_generated_c(loop, points=20)["wb_control"] > 1e-7


def test_compiled_library_is_cached(monkeypatch, tmp_path):
    loop = ClosedLoop.build("adaptive", settings=SimulationSettings(duration=0.1))
    from workbench.codegen import compiler
    build_library(loop)
    build_library.cache_clear()
    calls = []
    real_run = compiler._run

    def spy(cmd, *a, **k):
        calls.append(cmd)
        return real_run(cmd, *a, **k)

    monkeypatch.setattr(compiler, "_run", spy)
    # The spy sees a compilation: it would catch one (a control of the spy itself, in an
    # empty cache of its own, so that the probe is compiled).
    with monkeypatch.context() as scoped:
        scoped.setenv("WORKBENCH_CACHE", str(tmp_path / "probe-cache"))
        compiler.load_shared("int wb_spy_probe(void) { return 1; }\n", "wb_spy_probe")
    assert [c for c in calls if "-shared" in c], "the spy sees no compilation"
    calls.clear()
    build_library(loop)
    assert not [c for c in calls if "-shared" in c], "recompiled an unchanged source"


def test_no_compiler_is_a_clear_error(monkeypatch, capsys):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(CompilerNotFoundError, match="no C compiler found"):
        find_compiler()
    from workbench.cli import main
    build_library.cache_clear()
    code = main(["simulate", "--backend", "c", "--duration", "0.1", "--k1", "11"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: no C compiler found")


class _Packages:
    """Packages (and the python backend's reference run) built once per module, on demand."""

    def __init__(self, root):
        self.root, self.built, self.references = root, {}, {}

    def __call__(self, controller: str, plant: str, precision: str = "double"):
        key = (controller, plant, precision)
        if key not in self.built:
            self.built[key] = write_package(self.root / f"{controller}-{plant}-{precision}",
                                            ClosedLoop.build(controller, plant), precision)
        return self.built[key]

    def reference(self, controller: str, plant: str):
        key = (controller, plant)
        if key not in self.references:
            self.references[key] = simulate(ClosedLoop.build(controller, plant), "bump")
        return self.references[key]


@pytest.fixture(scope="module")
def packages(tmp_path_factory):
    return _Packages(tmp_path_factory.mktemp("packages"))



@pytest.mark.parametrize(("controller", "plant"), CASES, ids=IDS)
def test_package_is_complete_and_demo_matches_python(packages, controller, plant):
    from workbench.codegen.compiler import template
    package = packages(controller, plant)
    # (a hidden file next to them is the output directory's bookkeeping, not the package's)
    assert sorted(p.name for p in package.iterdir() if not p.name.startswith(".")) \
        == sorted(package_files("wb", vectors=False))
    # The one C delay line, as the c backend's loop uses it: the same code, the real type
    # fixed to the package's (no double default an earlier #include could pick), without
    # the batched-lane functions of simulate_lanes.c.
    packaged = (package / "wb_delay_line.h").read_text()
    assert packaged == packaged_delay_line()
    shared = template("wb_delay_line.h")
    lanes = shared.index("/* (Not in a controller package's copy")
    assert packaged[packaged.index("typedef struct"):] \
        == shared[shared.index("typedef struct"):lanes] + "#endif\n"
    assert "wb_delay_lines_" in shared[lanes:] and "wb_delay_lines_" not in packaged
    assert "#define WB_DELAY_LINE_REAL wb_ctrl_real" in packaged
    demo = run_demo(build_demo(package, "demo"))
    reference = packages.reference(controller, plant)
    metrics = reference.metrics()
    assert demo["diverged"] == 0 and demo["samples"] == reference.t.size
    assert demo["rms_sprung_acc"] == pytest.approx(metrics["rms_sprung_acc"], rel=DOUBLE_RTOL)
    assert demo["max_suspension_travel"] == pytest.approx(metrics["max_suspension_travel"],
                                                          rel=DOUBLE_RTOL)
    assert demo["rms_command"] == pytest.approx(float(np.sqrt(np.mean(reference.u ** 2))),
                                                rel=DOUBLE_RTOL)
    assert demo["rms_command"] > 1  # an active law: it commands a force
    assert demo["sizeof_wb_ctrl_real"] == 8


@pytest.mark.parametrize(("controller", "plant"), CASES, ids=IDS)
def test_float_build(packages, controller, plant):
    single = run_demo(build_demo(packages(controller, plant, "float"), "demo"))
    reference = packages.reference(controller, plant).metrics()["rms_sprung_acc"]
    assert single["sizeof_wb_ctrl_real"] == 4
    error = abs(single["rms_sprung_acc"] / reference - 1)
    assert 0 < error < FLOAT_RTOL  # single precision differs, but only slightly


#: Writable static state of the application files of a package (the controller has none).
APPLICATION_STATICS = {"demo.c": {"demo_ring", "demo_road"},
                       # (and the vector table: const, but in a section of its own,
                       # which nm of a host object shows as data)
                       "firmware_main.c": {"firmware_ring", "firmware_controller",
                                           "firmware_state", "firmware_command",
                                           "firmware_status", "firmware_vectors"}}


@pytest.mark.parametrize(("controller", "plant"), CASES, ids=IDS)
@pytest.mark.parametrize("precision", ["double", "float"])
def test_package_sources_are_clean(packages, controller, plant, precision, tmp_path):
    package = packages(controller, plant, precision)
    files = package_files("wb", vectors=False)
    sources = [package / n for n in files if n.endswith(".c")]
    text = "\n".join(p.read_text() for p in sources + [package / n for n in files
                                                       if n.endswith(".h")])
    for word in ("malloc", "calloc", "realloc", "free("):
        assert word not in text
    cc = compiler_command()
    for real in (precision,):
        for source in sources:
            obj = tmp_path / f"{source.stem}-{real}.o"
            done = subprocess.run([*cc, *STRICT, "-c", str(source),
                                   "-o", str(obj)], capture_output=True, text=True)
            assert done.returncode == 0, done.stderr
            if shutil.which("nm"):
                symbols = subprocess.run(["nm", str(obj)], capture_output=True,
                                         text=True).stdout.split("\n")
                writable = {s.split()[2] for s in symbols if len(s.split()) == 3
                            and s.split()[1] in "bBdDcCgGsS"}
                # The demo and the firmware are application code: the controller's ring
                # storage, the road, the drivers' variables; nothing else may be writable.
                allowed = APPLICATION_STATICS.get(source.name, set())
                assert writable == allowed, f"writable static state in {source.name}: " \
                                            f"{writable}"
                undefined = {s.split()[-1] for s in symbols if " U " in s}
                assert not undefined & {"malloc", "calloc", "realloc", "free"}


@pytest.mark.parametrize(("controller", "plant"), CASES[:1] + CASES[-1:],
                         ids=IDS[:1] + IDS[-1:])
def test_the_precision_cannot_be_redefined(packages, controller, plant, tmp_path):
    # The old interface (-Dwb_ctrl_real=float on a double package) is an error naming the
    # remedy, not a package computing in a type its generated law was not written for.
    package = packages(controller, plant)
    for name in ("wb_control_gen.c", "wb_controller.c"):
        done = subprocess.run([*compiler_command(), *STRICT, "-Dwb_ctrl_real=float", "-c",
                               str(package / name), "-o", str(tmp_path / "c.o")],
                              capture_output=True, text=True)
        assert done.returncode != 0
        assert "this package is double precision: regenerate it" in done.stderr


@pytest.mark.parametrize(("controller", "plant"), [CASES[0], CASES[2], CASES[-1]],
                         ids=[IDS[0], IDS[2], IDS[-1]])
def test_header_and_readme_describe_the_loop(packages, controller, plant):
    package = packages(controller, plant)
    loop = ClosedLoop.build(controller, plant)
    header = (package / "wb_controller.h").read_text()
    readme = (package / "README.md").read_text()
    assert f"#define WB_NX {len(loop.plant.states)}\n" in header
    assert f"#define WB_NM {len(loop.law.memory)}\n" in header
    assert f"#define WB_NS {len(loop.law.signals)}\n" in header
    for i, name in enumerate(loop.plant.state_names):
        assert f"#define WB_STATE_{c_identifier(name)} {i} " in header
        assert f"| {i} | `{name}` |" in readme
    for i, name in enumerate(loop.law.signals):
        assert f"#define WB_SIGNAL_{c_identifier(name)} {i} " in header
        assert f"`{name}`" in readme
    for i, symbol in enumerate(loop.law.memory):
        assert f"#define WB_MEMORY_{c_identifier(str(symbol))} {i} " in header
    initial = ", ".join(repr(v) for v in loop.law.initial) or "0"
    assert f"#define WB_INITIAL_MEMORY {{{initial}}}\n" in header
    for text in (loop.controller.name, loop.controller.label, loop.plant.name,
                 loop.plant.label):
        assert text in readme and text in header
    for name, value in loop.parameters().items():
        shown = ("[" + ", ".join(map(repr, value)) + "]" if isinstance(value, list)
                 else repr(value))
        assert f"| `{name}` | {shown} |" in readme, name


def test_lqr_readme_reports_the_gain(packages):
    readme = (packages("lqr", "quarter-car") / "README.md").read_text()
    gain = ClosedLoop.build("lqr").law.reported["gain"]
    assert f"| law (computed) | `gain` | [{', '.join(map(repr, gain))}] |" in readme


@pytest.mark.slow
@pytest.mark.parametrize(("controller", "plant"), [CASES[0], CASES[2], CASES[-1]],
                         ids=[IDS[0], IDS[2], IDS[-1]])
def test_demo_under_sanitizers(packages, controller, plant, tmp_path):
    copy = tmp_path / "asan"
    shutil.copytree(packages(controller, plant), copy)
    subprocess.run(["make", "-s", "-C", str(copy), "clean"], check=True)
    flags = "-O1 -g -fsanitize=address,undefined -fno-omit-frame-pointer " \
            "-fno-sanitize-recover=all"
    try:
        demo = build_demo(copy, "demo", extra_cflags=flags)
    except RuntimeError as exc:  # toolchain without the sanitizer runtimes
        pytest.skip(f"sanitizers unavailable: {exc}")
    env = {**os.environ, "ASAN_OPTIONS": "detect_leaks=1"}
    done = subprocess.run([str(demo)], capture_output=True, text=True, env=env)
    assert done.returncode == 0 and "runtime error" not in done.stderr, done.stderr
    assert "rms_sprung_acc=" in done.stdout


def test_write_package_refuses_passive_and_leaves_nothing(tmp_path):
    with pytest.raises(ValueError) as caught:
        write_package(tmp_path / "p", ClosedLoop.build("passive"))
    assert str(caught.value) == "controller passive commands no force: nothing to generate"
    assert list(tmp_path.iterdir()) == []


def test_write_package_takes_a_loop(tmp_path):
    with pytest.raises(TypeError, match="loop must be a ClosedLoop"):
        write_package(tmp_path / "p", "adaptive")
    assert list(tmp_path.iterdir()) == []


def _odd_law(plant, plant_params, params, settings) -> Law:
    zdot_s = plant.states[1]
    m = sp.Symbol("m-1", real=True)
    return Law(command=-1500 * zdot_s + m, memory=(m,), initial=(0.5,),
               update=(sp.Float(0.9) * m,),
               signals={"a-b": zdot_s, "a_b": 2 * zdot_s, "ż */": m})


def test_names_are_sanitised_for_c_and_markdown(tmp_path):
    # A plug-in's names need not be C identifiers; two may even sanitise alike.
    odd = Controller("odd", "Odd | label */", _odd_law)
    package = write_package(tmp_path / "p", ClosedLoop.build(odd))
    header = (package / "wb_controller.h").read_text()
    assert "#define WB_SIGNAL_A_B 0 " in header and "#define WB_SIGNAL_A_B_1 1 " in header
    assert "#define WB_SIGNAL_X 2 " in header and "#define WB_MEMORY_M_1 0 " in header
    assert "Odd | label * /" in header
    assert "Odd \\| label */" in (package / "README.md").read_text()
    demo = run_demo(build_demo(package, "demo"))
    reference = simulate(ClosedLoop.build(odd), "bump").metrics()["rms_sprung_acc"]
    assert demo["rms_sprung_acc"] == pytest.approx(reference, rel=DOUBLE_RTOL)


def test_codegen_command(tmp_path, capsys):
    from workbench.cli import main
    assert main(["codegen", "--out", str(tmp_path / "pkg"), "--tau", "0.005"]) == 0
    header = (tmp_path / "pkg" / "adaptive_controller.h").read_text()
    assert "#define ADAPTIVE_DELAY_STEPS 50 " in header
    assert "typedef double adaptive_ctrl_real;" in \
        (tmp_path / "pkg" / "adaptive_precision.h").read_text()
    assert main(["codegen", "--out", str(tmp_path / "f"), "--precision", "float"]) == 0
    # the default prefix: the controller's name, on every name and file
    assert "typedef float adaptive_ctrl_real;" in \
        (tmp_path / "f" / "adaptive_precision.h").read_text()
    assert "#define adaptive_controller_step adaptive_controller_step_f32" in \
        (tmp_path / "f" / "adaptive_controller.h").read_text()
    assert main(["codegen", "--out", str(tmp_path / "x"), "--controller", "passive"]) == 2


def test_codegen_refuses_an_empty_out(tmp_path, monkeypatch, capsys):
    from workbench.cli import main
    monkeypatch.chdir(tmp_path)  # Path("") is the working directory: nothing may go there
    for out in ("", "  "):
        assert main(["codegen", "--out", out]) == 2
        assert capsys.readouterr().err.startswith("error: out: ")
    assert list(tmp_path.iterdir()) == []


def test_package_documents_timing_stack_and_reset(packages):
    package = packages("adaptive", "quarter-car", "float")
    readme = (package / "README.md").read_text()
    # the control period as a number, not a C literal
    assert "`WB_CONTROL_PERIOD` = 0.0001 s |" in readme and "0.0001f" not in readme
    assert "| 0 | `theta_hat` | `WB_MEMORY_THETA_HAT` | 0.0025 | [0.0022222222222222222, " \
        "0.004] |" in readme
    header = (package / "wb_controller.h").read_text()
    for text in (header, readme):
        flat = " ".join(text.split())
        assert "104 bytes with the FP context" in flat  # exception frame from an ISR
        assert "O(WB_RING_SIZE)" in flat.replace("`", "")  # reset: not in the ISR
        assert "twice in one period" in flat
        assert "missed or faulty periods in a row" in flat


def _check_source() -> str:
    """A C program exercising wb_controller_init's storage checks and stepping the law
    on a fixed sequence of states and references (prints key=value)."""
    return r"""
#include <float.h>
#include <stdio.h>
#include "wb_controller.h"

#if WB_PRECISION_BYTES == 4
#define WB_TEST_BIG FLT_MAX
#else
#define WB_TEST_BIG DBL_MAX
#endif
#define STEPS (3L * WB_RING_SIZE + 7)
static wb_ctrl_real guarded[WB_RING_SIZE + 2]; /* the ring with a guard on each side */
static wb_ctrl_real exact[WB_RING_SIZE];       /* exactly WB_RING_SIZE (for sanitizers) */
static wb_ctrl_real sent[STEPS];

static void inputs(long k, wb_ctrl_real* x, wb_ctrl_real* ref) {
  int i;
  for (i = 0; i < WB_NX; ++i) x[i] = (wb_ctrl_real)(1e-3 * (double)((k * 7 + 3 * i) % 17));
  ref[0] = (wb_ctrl_real)(1e-4 * (double)(k % 5));
  ref[1] = (wb_ctrl_real)(1e-3 * (double)(k % 3));
  ref[2] = 0;
}

int main(void) {
  /* limits that never bind: the commands are the law's own (the rated defaults would
   * rate-limit the first ones) */
  wb_controller_limits wide = wb_controller_default_limits();
  wb_controller c;
  wb_ctrl_real x[WB_NX], ref[3] = {0, 0, 0}, arriving = 1, u;
  long k, late = 0;
  int i;
  wide.u_min = -WB_TEST_BIG; wide.u_max = WB_TEST_BIG; wide.rate_max = WB_TEST_BIG;
  for (i = 0; i < WB_NX; ++i) x[i] = (wb_ctrl_real)(1e-3 * (i + 1));
  printf("ring_size=%d\n", WB_RING_SIZE);
  printf("ring_bytes=%d\n", (int)WB_RING_BYTES);
  printf("err_storage=%d\nerr_controller=%d\nok=%d\n", WB_ERR_STORAGE,
         WB_ERR_CONTROLLER, WB_OK);
  printf("null_storage=%d\n", wb_controller_init(&c, NULL, WB_RING_SIZE, &wide));
  u = 1;
  printf("not_ready_status=%d\n", wb_controller_step(&c, x, ref, &u, &arriving));
  printf("not_ready_u=%g\nnot_ready_arriving=%g\n", (double)u, (double)arriving);
  printf("short_storage=%d\n", wb_controller_init(&c, exact, WB_RING_SIZE - 1, &wide));
  printf("zero_length=%d\n", wb_controller_init(&c, exact, 0, &wide));
  printf("null_controller=%d\n", wb_controller_init(NULL, exact, WB_RING_SIZE, &wide));
  printf("longer=%d\n", wb_controller_init(&c, guarded, WB_RING_SIZE + 2, &wide));
  printf("exact=%d\n", wb_controller_init(&c, exact, WB_RING_SIZE, &wide));
  for (i = 0; i < WB_NM; ++i) printf("memory0_%d=%.17g\n", i, (double)c.memory[i]);
  for (k = 0; k < STEPS; ++k) { /* every arriving command is the one sent d periods ago */
    inputs(k, x, ref);
    if (wb_controller_step(&c, x, ref, &sent[k], &arriving) != WB_OK) ++late;
    printf("u_%ld=%.17g\n", k, (double)sent[k]);
    if (arriving != (k >= WB_DELAY_STEPS ? sent[k - WB_DELAY_STEPS] : 0)) ++late;
  }
  for (i = 0; i < WB_NM; ++i) printf("memory_%d=%.17g\n", i, (double)c.memory[i]);
  for (i = 0; i < WB_NS; ++i) printf("signal_%d=%.17g\n", i, (double)c.signals[i]);
  printf("wrong_arrivals=%ld\nnonzero_command=%d\n", late, sent[STEPS - 1] != 0);
  guarded[0] = 12345; guarded[WB_RING_SIZE + 1] = 54321;
  printf("guarded=%d\n", wb_controller_init(&c, guarded + 1, WB_RING_SIZE, &wide));
  for (k = 0; k < STEPS; ++k) wb_controller_step(&c, x, ref, &u, NULL);
  printf("guards_intact=%d\n", guarded[0] == 12345 && guarded[WB_RING_SIZE + 1] == 54321);
  return 0;
}
"""


def _python_steps(loop, steps: int) -> dict[str, list[float]]:
    """The law of the loop stepped in Python on the check program's inputs."""
    control = control_function(loop)
    nm = len(loop.law.memory)
    line, memory = DelayLine(loop.delay_steps), list(loop.law.initial)
    commands, signals = [], []
    for k in range(steps):
        x = [1e-3 * float((k * 7 + 3 * i) % 17) for i in range(len(loop.plant.states))]
        ref = [1e-4 * float(k % 5), 1e-3 * float(k % 3), 0.0]
        out = control(*x, *ref, loop.settings.control_period * line.in_flight,
                      line.oldest(), *memory)
        commands.append(out[0])
        memory, signals = list(out[1:1 + nm]), list(out[1 + nm:])
        line.exchange(out[0])
    return {"u": commands, "memory": memory, "signals": signals}


def _compile(sources, include, executable) -> None:
    """Strict C99 build, under ASan and UBSan if the toolchain has their runtimes."""
    strict = [*compiler_command(), *STRICT, "-I", str(include)]
    sanitizers = ["-O1", "-g", "-fsanitize=address,undefined", "-fno-omit-frame-pointer",
                  "-fno-sanitize-recover=all"]
    for flags in (sanitizers, ["-O2"]):  # a real error fails both; then the second is shown
        done = subprocess.run([*strict, *flags, "-o", str(executable), *map(str, sources),
                               "-lm"], capture_output=True, text=True)
        if done.returncode == 0:
            return
    raise AssertionError(f"building {executable.name} failed:\n{done.stderr}")


#: Laws of the storage checks: memory and signals, neither, a 5-value memory on 5 states.
STORAGE_CASES = [pytest.param("adaptive", "quarter-car", id="adaptive"),
                 pytest.param("skyhook", "quarter-car", id="skyhook", marks=pytest.mark.slow),
                 pytest.param("lqr-predictor", "quarter-car-actuator",
                              id="lqr-predictor/actuator")]


@pytest.mark.parametrize(("controller", "plant"), STORAGE_CASES)
@pytest.mark.parametrize("tau", [0.0, 0.005])
@pytest.mark.parametrize("real", ["double", "float"])
def test_init_checks_the_ring_storage_and_steps_the_law(controller, plant, tau, real,
                                                        tmp_path):
    loop = ClosedLoop.build(controller, plant,
                            settings=SimulationSettings(tau=tau, duration=0.1))
    package = write_package(tmp_path / "p", loop, real)
    program = tmp_path / "check.c"
    program.write_text(_check_source())
    exe = tmp_path / f"check_{real}"
    _compile([program, package / "wb_controller.c", package / "wb_control_gen.c"], package,
             exe)
    out = run_demo(exe)
    size = max(round(tau / 1e-4), 1)
    assert out["ring_size"] == size
    assert out["ring_bytes"] == size * (8 if real == "double" else 4)
    assert (out["ok"], out["err_storage"], out["err_controller"]) == (0, -1, -2)
    for case in ("null_storage", "short_storage", "zero_length"):
        assert out[case] == out["err_storage"], case
    assert out["null_controller"] == out["err_controller"]
    assert out["not_ready_u"] == 0 and out["not_ready_arriving"] == 0
    assert out["not_ready_status"] == -4  # WB_ERR_NOT_READY
    assert out["longer"] == out["exact"] == out["guarded"] == 0
    assert out["wrong_arrivals"] == 0 and out["nonzero_command"] == 1
    assert out["guards_intact"] == 1
    # The law stepped in C is the law stepped in Python (the reference backend's order).
    steps = 3 * size + 7
    expected = _python_steps(loop, steps)
    rtol = 1e-12 if real == "double" else 1e-4
    scale = max(abs(v) for v in expected["u"])
    initial = [float(np.float32(v)) if real == "float" else v for v in loop.law.initial]
    assert [out[f"memory0_{i}"] for i in range(len(initial))] == initial
    got = np.array([out[f"u_{k}"] for k in range(steps)])
    np.testing.assert_allclose(got, expected["u"], rtol=rtol, atol=rtol * scale)
    for kind in ("memory", "signals"):
        values = [out[f"{kind.rstrip('s')}_{i}"] for i in range(len(expected[kind]))]
        np.testing.assert_allclose(values, expected[kind], rtol=rtol, atol=1e-15)


@pytest.mark.parametrize(("dt", "control_period", "limit"),
                         [(1e-4, None, "10 s"), (1e-4, 1e-3, "100 s")])
def test_package_refuses_a_delay_line_beyond_the_cap(tmp_path, dt, control_period, limit):
    period = control_period or dt
    settings = SimulationSettings(dt=dt, control_period=control_period,
                                  tau=(MAX_PACKAGE_DELAY_STEPS + 1) * period, duration=0.1)
    with pytest.raises(ValueError) as caught:
        write_package(tmp_path / "p", ClosedLoop.build("adaptive", settings=settings))
    message = str(caught.value)
    assert message.startswith(f"tau must be <= {limit} for the C package at control_period "
                              f"{period:g} s")
    assert f"at most {MAX_PACKAGE_DELAY_STEPS} periods" in message and "\n" not in message
    assert list(tmp_path.iterdir()) == []


def test_codegen_command_refuses_a_long_delay(tmp_path, capsys):
    from workbench.cli import main
    assert main(["codegen", "--out", str(tmp_path / "p"), "--tau", "110"]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: tau must be <= 10 s"), err
    assert "got 110)" in err[0]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_package_with_a_long_delay_line_runs_and_matches_python(tmp_path):
    # 50 000 periods in the ring (400 kB in double); the duration is long enough for the
    # commands sent during the bump (from 1 s) to reach the plant after tau = 5 s, and the
    # ring wraps once.
    settings = SimulationSettings(tau=5.0, duration=6.5)
    package = write_package(tmp_path / "p", ClosedLoop.build("adaptive", settings=settings))
    assert "#define WB_DELAY_STEPS 50000 " in (package / "wb_controller.h").read_text()
    demo = run_demo(build_demo(package, "demo"))
    reference = simulate("adaptive", "bump", settings=settings).metrics()
    assert demo["rms_sprung_acc"] == pytest.approx(reference["rms_sprung_acc"],
                                                   rel=DOUBLE_RTOL)
    assert demo["max_suspension_travel"] == pytest.approx(reference["max_suspension_travel"],
                                                          rel=DOUBLE_RTOL)
    # The delayed commands change the response (not a passive run in disguise).
    early = simulate("adaptive", "bump", settings=SimulationSettings(tau=5.0, duration=5.5))
    assert reference["rms_sprung_acc"] > 1.2 * early.metrics()["rms_sprung_acc"]
    single = run_demo(build_demo(write_package(tmp_path / "f", ClosedLoop.build(
        "adaptive", settings=settings), "float"), "demo"))
    assert 0 < abs(single["rms_sprung_acc"] / reference["rms_sprung_acc"] - 1) < FLOAT_RTOL


def test_package_at_the_cap_runs(tmp_path):
    settings = SimulationSettings(tau=MAX_PACKAGE_DELAY_STEPS * 1e-4, duration=0.01)
    package = write_package(tmp_path / "p", ClosedLoop.build("adaptive", settings=settings))
    header = (package / "wb_controller.h").read_text()
    assert f"#define WB_DELAY_STEPS {MAX_PACKAGE_DELAY_STEPS} " in header
    assert run_demo(build_demo(package, "demo"))["rms_sprung_acc"] == 0  # before the bump


def test_demo_reports_a_divergence_like_the_python_backend(tmp_path):
    # LQR designed without the actuator's lag diverges behind it (the python backend too).
    # (an actuator rated far above the diverging force: the demo's default limits do not
    # bind, and it runs the python backend's ideal actuator)
    loop = ClosedLoop.build("lqr", "quarter-car-actuator",
                            QuarterCarActuatorParameters(u_max=1e10, u_rate_max=1e14),
                            settings=SimulationSettings(duration=2.0))
    reference = simulate(loop, "bump")
    assert reference.diverged
    demo = run_demo(build_demo(write_package(tmp_path / "p", loop), "demo"))
    assert demo["diverged"] == 1 and demo["samples"] == reference.t.size


def test_c_identifier():
    assert c_identifier("zdot_s") == "ZDOT_S"
    assert c_identifier("ż") == "X" and c_identifier("__a--b__") == "A_B"
    assert re.fullmatch(r"[A-Z0-9_]+", c_identifier("θ̂ [1/kg]"))

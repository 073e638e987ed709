"""The embedded package as firmware: single precision only on a Cortex-M4F, robust state,
the API's statuses, C++ linkage, precisions that cannot be mixed, adaptation in float."""

import math
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest
from conftest import needs_compiler, needs_tools

from workbench.closed_loop import ClosedLoop
from workbench.codegen.compiler import STRICT_FLAGS, compiler_command, generate_c, template
from workbench.codegen.firmware_build import (
    DOUBLE_HELPER,
    DOUBLE_HELPER_ERE,
    build_firmware,
    cross_compiler,
    instructions_per_step,
    qemu,
)
from workbench.codegen.firmware_source import (
    CASADI_OPTIONS,
    FP_PRAGMAS,
    MATH_FUNCTIONS,
    firmware_source,
    single_precision_literals,
    unused_parameters_cast,
)
from workbench.codegen.package import (
    build_demo,
    package_control_function,
    run_demo,
)
from workbench.codegen.package import write_package as package_of_prefix
from workbench.controllers.adaptive import AdaptiveParameters
from workbench.core.params import SimulationSettings
from workbench.roads.profiles import make_road
from workbench.sim.simulation import simulate


def write_package(out, loop, precision="double", name="out", prefix="wb"):
    """The package under the templates' own prefix ``wb`` (these tests read its files by
    those names); the default prefix, the controller's name, has its own tests."""
    return package_of_prefix(out, loop, precision, name, prefix=prefix)



needs_arm = needs_tools(cross_compiler() is None,
                        "arm-none-eabi-gcc not installed (Debian: gcc-arm-none-eabi and "
                        "libnewlib-arm-none-eabi; .ci/run installs them)")
needs_qemu = needs_tools(cross_compiler() is None or qemu() is None,
                         "qemu-arm (Debian: qemu-user) or arm-none-eabi-gcc not installed")
STRICT = list(STRICT_FLAGS)
#: Every built-in controller that commands a force.
ACTIVE = ["adaptive", "adaptive-nocomp", "skyhook", "lqr", "lqr-predictor"]


class _Packages:
    def __init__(self, root):
        self.root, self.built = root, {}

    def __call__(self, controller: str, precision: str):
        key = (controller, precision)
        if key not in self.built:
            self.built[key] = write_package(self.root / f"{controller}-{precision}",
                                            ClosedLoop.build(controller), precision)
        return self.built[key]


@pytest.fixture(scope="module")
def packages(tmp_path_factory):
    return _Packages(tmp_path_factory.mktemp("firmware"))


# ---------------------------------------------------------------- the source transformation

def test_single_precision_literals_leave_identifiers_comments_and_integers():
    code = 'a1=2.; b=1.5e-03*a1; c=3; d=1e5; /* 2.5 */ s="0.5"; e=x12.5;'
    assert single_precision_literals(code) == \
        'a1=2.f; b=1.5e-03f*a1; c=3; d=1e5f; /* 2.5 */ s="0.5"; e=x12.5;'


def test_unused_parameters_are_cast_only_where_unused():
    code = "static int f(const double** arg, double* w, int mem) {\n  return arg[0][0] > 0;\n}\n"
    out = unused_parameters_cast(code)
    assert "(void)w; (void)mem;" in out and "(void)arg" not in out


def test_float_source_has_no_double_left():
    loop = ClosedLoop.build("adaptive")
    with tempfile.TemporaryDirectory() as tmp:
        generate_c([package_control_function(loop, "wb_control_f32")], "g", Path(tmp),
                   options={**CASADI_OPTIONS, "casadi_real": "wb_ctrl_real", "prefix": "g"})
        raw_c, raw_h = (Path(tmp) / "g.c").read_text(), (Path(tmp) / "g.h").read_text()
    assert "fmax(" in raw_c and "casadi_int int" in raw_h  # what casadi writes (its option)
    c, h = firmware_source(raw_c, raw_h, "g", "wb_ctrl_real", "float", "wb_precision.h")
    code = re.sub(r"/\*.*?\*/", "", c, flags=re.S)
    # no fmax/fmin call of either precision: compared inline, as newlib's fmaxf does
    assert not re.search(r"\bfm(ax|in)f?\(", code) and "(isnan(y) || (x > y)) ? x : y" in code
    literals = re.findall(r"(?<![\w.])\d+\.\d*(?:[eE][+-]?\d+)?f?", code)
    assert literals and all(v.endswith("f") for v in literals), literals
    assert not re.search(r"\bcasadi_(real|int)\b|\blong\b", c + h)
    assert h.startswith("#ifndef G_H\n#define G_H\n")
    assert c.startswith(FP_PRAGMAS + '#include "g.h"')  # contraction off, then its header
    assert "CASADI_PREFIX" not in c and "__casadi" not in c + h


# ---------------------------------------------------------------- the double-helper check

#: Symbols of double-precision arithmetic, and single-precision or integer ones that are not.
DOUBLE_NAMES = ["__aeabi_dadd", "__aeabi_dmul", "__aeabi_d2f", "__aeabi_d2iz", "__aeabi_f2d",
                "__aeabi_i2d", "__aeabi_ui2d", "__aeabi_l2d", "__aeabi_cdcmple",
                "__aeabi_cdrcmple", "__adddf3", "__muldf3", "__divdf3", "__eqdf2", "__unorddf2",
                "__extendsfdf2", "__truncdfsf2", "__fixdfsi", "__fixunsdfsi", "__floatsidf",
                "__floatunsidf", "__ieee754_log", "__math_invalid", "__kernel_sin",
                "__fpclassifyd", "fmax", "sqrt", "log", "pow"]
NOT_DOUBLE = ["__math_invalidf", "__math_oflowf", "__aeabi_lmul", "__aeabi_ldivmod",
              "__aeabi_uldivmod", "__aeabi_llsl", "__aeabi_idiv", "__aeabi_fadd", "__addsf3",
              "__ieee754_logf", "__kernel_sinf", "__fpclassifyf", "fmaxf", "sqrtf", "logf",
              "powf", "__aeabi_f2iz"]


def test_double_helper_pattern_is_anchored():
    # logf/powf/sqrtf pull in newlib's __math_invalidf, and 64-bit integer arithmetic
    # __aeabi_lmul/__aeabi_ldivmod: single precision and integers, not double.
    assert [n for n in DOUBLE_NAMES if not DOUBLE_HELPER.match(n)] == []
    assert [n for n in NOT_DOUBLE if DOUBLE_HELPER.match(n)] == []


@pytest.mark.skipif(shutil.which("grep") is None, reason="no grep")
def test_makefile_greps_the_same_pattern(packages, tmp_path):
    makefile = (packages("lqr", "float") / "Makefile").read_text()
    assert f"DOUBLE_HELPER = {DOUBLE_HELPER_ERE}\n" in makefile
    assert "grep -E ' ($(DOUBLE_HELPER))$$'" in makefile
    nm_output = "".join(f"00000000 T {n}\n" for n in DOUBLE_NAMES + NOT_DOUBLE)
    done = subprocess.run(["grep", "-E", f" ({DOUBLE_HELPER_ERE})$"], input=nm_output,
                          capture_output=True, text=True)
    assert sorted(line.split()[-1] for line in done.stdout.splitlines()) == sorted(DOUBLE_NAMES)


def test_missing_tools_fail_where_required():
    def probe():
        return "ran"
    assert needs_tools(False, "x", required=True)(probe)() == "ran"
    skip = needs_tools(True, "no tool", required=False)
    assert skip.name == "skip"
    with pytest.raises(pytest.fail.Exception, match="WB_REQUIRE_FIRMWARE=1, but no tool"):
        needs_tools(True, "no tool", required=True)(probe)()


def test_ci_requires_the_firmware_tests_where_it_has_the_toolchain():
    run = (Path(__file__).resolve().parents[1] / ".ci" / "run").read_text()
    assert 'export WB_REQUIRE_FIRMWARE="${WB_REQUIRE_FIRMWARE:-$require_firmware}"' in run
    # set where the tools are there, and where the script installs them (root, apt-get)
    assert run.count("require_firmware=1") == 2
    assert run.index("export WB_REQUIRE_FIRMWARE") < run.index("pytest")


# ---------------------------------------------------------------- Cortex-M4F

#: A plug-in law with log, sqrt, exp, tanh, cos, pow (newlib's float versions call
#: __math_invalidf) and a memory: the CLI's --target cortex-m4f must accept its float build.
_LIBM_PLUGIN = '''
from dataclasses import dataclass
from typing import ClassVar

import sympy as sp

from workbench.controllers.controller import Controller, Law
from workbench.core.params import Interval, Parameters


@dataclass(frozen=True)
class P(Parameters):
    k: float = 1000.0
    ranges: ClassVar[dict[str, Interval]] = {"k": Interval(0.0, 1e6, "")}


def build(plant, plant_params, params, settings):
    s = {str(x): x for x in plant.states}
    m = sp.Symbol("m")
    zs, vs, zu, vu = s["z_s"], s["zdot_s"], s["z_u"], s["zdot_u"]
    u = sp.Float(params.k) * (sp.tanh(vs) + sp.sqrt(zs**2 + sp.Float(1e-6))
                              + sp.exp(-sp.Abs(zu)) + sp.log(1 + zs**2) + m * sp.cos(zs)
                              + (zs + 1)**sp.Float(2.5))
    update = m + sp.Float(1e-4) * sp.sin(zs) * sp.tanh(vu * 10)
    return Law(command=u, memory=(m,), update=(update,), initial=(0.5,))


libm = Controller("libm", "libm law", build, P, "log, sqrt, pow, exp in the law")
'''


@needs_arm
def test_cli_target_cortex_m4f_with_a_libm_plugin(tmp_path, capsys):
    from workbench.cli import main
    plugin = tmp_path / "libm_law.py"
    plugin.write_text(_LIBM_PLUGIN)
    out = tmp_path / "pkg"
    assert main(["codegen", "--controller", f"{plugin}:libm", "--precision", "float",
                 "--out", str(out), "--target", "cortex-m4f"]) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert "double-precision helpers: none" in printed
    assert re.search(r"stack per step \d+ B \(libm_controller_step_f32_[0-9a-f]{8} > ", printed)
    assert not (out / "firmware").exists()  # built in a copy
    # the package's own Makefile agrees (its grep is the same pattern)
    done = subprocess.run(["make", "-s", "-C", str(out), "firmware"], capture_output=True,
                          text=True, env={**os.environ, "ARM_CC": cross_compiler()})
    assert done.returncode == 0, done.stderr
    # and the double build is refused by neither, only reported
    assert main(["codegen", "--controller", "lqr", "--precision", "double", "--out",
                 str(tmp_path / "d"), "--target", "cortex-m4f"]) == 0
    printed = capsys.readouterr().out
    assert "double-precision helpers: " in printed and "__aeabi_dmul" in printed


@needs_arm
@pytest.mark.parametrize("controller", ACTIVE)
def test_float_firmware_links_no_double_helper(packages, controller, capsys):
    built = build_firmware(packages(controller, "float"))
    assert built["make_returncode"] == 0
    assert built["double_symbols"] == [], built["double_symbols"]
    controller_size = built["controller"]
    assert controller_size["data"] == 0 and controller_size["bss"] == 0  # no static state
    assert 0 < controller_size["text"] < 16_000
    assert re.fullmatch(r"wb_controller_step_f32_[0-9a-f]{8}", built["stack_path"][0])
    assert 0 < built["stack_per_step_bytes"] < 1024
    with capsys.disabled():
        print(f"\n{controller} float Cortex-M4F: text {controller_size['text']} B, RAM "
              f"{built['ram_bytes']} B, stack/step {built['stack_per_step_bytes']} B")


@needs_arm
def test_double_firmware_shows_its_helpers(packages):
    # The check can fail: the same controller in double calls the EABI double helpers.
    built = build_firmware(packages("adaptive", "double"))
    assert "__aeabi_dmul" in built["double_symbols"]
    assert built["make_returncode"] == 0  # double is allowed, only reported
    assert all(DOUBLE_HELPER.match(s) for s in built["double_symbols"])


@needs_arm
def test_ram_is_the_struct_and_the_ring(packages):
    built = build_firmware(packages("adaptive", "float"))
    # struct: the line (ring pointer, size, head: 3 words; 4 floats), limits (4 words and
    # 2 x 4 plausibility bounds), the last plausible state (4) and its age, memory, memory
    # error, 3 signals, last command, 2 counters = 32 words
    assert built["ram_bytes"] == 4 * 32 + 4 * 100


@needs_qemu
def test_instructions_per_step_under_qemu(packages):
    counts = instructions_per_step(packages("adaptive", "float"), steps=100)
    assert 50 < counts["total"] < 1000, counts
    assert not [n for n in counts if DOUBLE_HELPER.match(n)], counts


# ---------------------------------------------------------------- host: C++, mixing, guards

@needs_compiler
@pytest.mark.skipif(shutil.which("g++") is None, reason="no C++ compiler")
@pytest.mark.parametrize("controller", ["adaptive", "lqr"])
def test_links_from_cpp(packages, controller, tmp_path):
    package = packages(controller, "float")
    objects = []
    for name in ("wb_controller.c", "wb_control_gen.c", "wb_model.c"):
        obj = tmp_path / f"{name}.o"
        subprocess.run([*compiler_command(), *STRICT, "-O2", "-c", str(package / name), "-o",
                        str(obj)], check=True)
        objects.append(obj)
    main = tmp_path / "main.cpp"
    main.write_text(r"""
#include <cstdio>
#include "wb_delay_line.h"
#include "wb_controller.h"
#include "wb_control_gen.h"
#include "wb_model.h"
#include "wb_controller.h"
static wb_ctrl_real ring[WB_RING_SIZE];
int main() {
  wb_controller c;
  const wb_ctrl_real low[WB_MEMORY_SIZE] = WB_MEMORY_MIN, high[WB_MEMORY_SIZE] = WB_MEMORY_MAX;
  wb_ctrl_real x[WB_NX] = {0.01f}, ref[3] = {0, 0, 0}, u = 0;
  const wb_controller_limits limits = wb_controller_default_limits();
  if (wb_controller_init(&c, ring, WB_RING_SIZE, &limits) != WB_OK) return 1;
  int status = wb_controller_step(&c, x, ref, &u, nullptr);
  std::printf("status=%d\nu=%.9g\n", status, static_cast<double>(u));
  std::printf("ring_bytes=%zu\noldest=%g\nbounds_ordered=%d\n", WB_RING_BYTES,
              static_cast<double>(wb_delay_line_oldest(&c.line)), low[0] <= high[0]);
  return 0;
}
""")
    exe = tmp_path / "main"
    # -Wold-style-cast: the headers' inline functions and macros compile in C++ as written
    done = subprocess.run(["g++", "-std=c++11", "-Wall", "-Wextra", "-Wold-style-cast",
                           "-Wdouble-promotion", "-Wfloat-conversion", "-Werror", "-I",
                           str(package), "-o", str(exe), str(main), *map(str, objects), "-lm"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    out = run_demo(exe)
    # (the first command from rest is rate-limited to the rating's 50 N a period: 16)
    assert out["status"] in (0, 16) and out["u"] != 0 and math.isfinite(out["u"])
    assert out["ring_bytes"] == 4 * 100 and out["bounds_ordered"] == 1


def _symbol_suffix(package) -> str:
    return re.search(r'#define WB_SYMBOL_SUFFIX "(\w+)"',
                     (package / "wb_precision.h").read_text()).group(1)


@needs_compiler
def test_a_header_links_only_with_its_own_package(packages, tmp_path):
    # The header of adaptive (a memory, 3 signals) with the objects of lqr (none): the
    # struct layouts differ, so it must not link (it used to, and overflowed the stack).
    app = tmp_path / "app.c"
    app.write_text('#include "wb_controller.h"\nstatic wb_ctrl_real ring[WB_RING_SIZE];\n'
                   "int main(void) { wb_controller c; wb_ctrl_real x[WB_NX] = {0}, r[3] = {0},"
                   " u;\n  wb_controller_limits l = wb_controller_default_limits();\n"
                   "  if (wb_controller_init(&c, ring, WB_RING_SIZE, &l)) return 1;\n"
                   "  return wb_controller_step(&c, x, r, &u, 0) < 0; }\n")
    adaptive, lqr = packages("adaptive", "float"), packages("lqr", "float")
    other_tau = write_package(tmp_path / "tau5", ClosedLoop.build(
        "adaptive", settings=SimulationSettings(tau=0.005)),
                              "float")
    suffixes = {_symbol_suffix(p) for p in (adaptive, lqr, other_tau)}
    assert len(suffixes) == 3 and all(re.fullmatch(r"f32_[0-9a-f]{8}", x) for x in suffixes)
    cc = compiler_command()
    for objects, name in ((adaptive, "ok"), (lqr, "other_law"), (other_tau, "other_delay")):
        done = subprocess.run([*cc, "-std=c99", "-I", str(adaptive), "-o", str(tmp_path / name),
                               str(app), str(objects / "wb_controller.c"),
                               str(objects / "wb_control_gen.c"), "-lm"],
                              capture_output=True, text=True)
        if name == "ok":
            assert done.returncode == 0, done.stderr
            assert subprocess.run([str(tmp_path / name)]).returncode == 0
        else:
            assert done.returncode != 0, name
            assert f"wb_controller_init_{_symbol_suffix(adaptive)}" in done.stderr
    # The same loop generated twice: the same id (the package is reproducible).
    again = write_package(tmp_path / "again", ClosedLoop.build("adaptive"), "float")
    assert _symbol_suffix(again) == _symbol_suffix(adaptive)


@needs_compiler
@pytest.mark.parametrize("precision", ["float", "double"])
def test_delay_line_header_first_keeps_the_layout(packages, precision, tmp_path):
    package = packages("adaptive", precision)
    sizes = []
    for order in (("wb_delay_line.h", "wb_controller.h"), ("wb_controller.h",
                                                           "wb_delay_line.h")):
        source = tmp_path / "order.c"
        source.write_text("".join(f'#include "{h}"\n' for h in order)
                          + "#include <stdio.h>\nint main(void) { printf(\"size=%u\\n\", "
                          "(unsigned)sizeof(wb_controller)); return 0; }\n")
        exe = tmp_path / "order"
        subprocess.run([*compiler_command(), *STRICT, "-I", str(package), "-o", str(exe),
                        str(source)], check=True)
        sizes.append(run_demo(exe)["size"])
    assert sizes[0] == sizes[1]
    # Another real type for the package's delay line, or another copy of the header
    # included first: an error, not another struct.
    source = tmp_path / "bad.c"
    for prelude in ("#define WB_DELAY_LINE_REAL double\n#include \"wb_delay_line.h\"\n",
                    "#define WB_DELAY_LINE_REAL double\n#include \"shared/wb_delay_line.h\"\n"):
        (tmp_path / "shared").mkdir(exist_ok=True)
        (tmp_path / "shared" / "wb_delay_line.h").write_text(template("wb_delay_line.h"))
        source.write_text(prelude + '#include "wb_controller.h"\nint f(void);\n'
                          "int f(void) { return (int)sizeof(wb_controller); }\n")
        done = subprocess.run([*compiler_command(), *STRICT, "-I", str(package), "-I",
                               str(tmp_path), "-c", str(source), "-o", str(tmp_path / "b.o")],
                              capture_output=True, text=True)
        assert done.returncode != 0 and "#error" in done.stderr, prelude


@needs_compiler
def test_precisions_cannot_be_mixed(packages, tmp_path):
    # An application built against the double header, linked to float objects: no link.
    double, single = packages("adaptive", "double"), packages("adaptive", "float")
    app = tmp_path / "app.c"
    app.write_text('#include "wb_controller.h"\nstatic wb_ctrl_real ring[WB_RING_SIZE];\n'
                   "int main(void) { wb_controller c;\n"
                   "  return wb_controller_init(&c, ring, WB_RING_SIZE, 0); }\n")
    cc = compiler_command()
    for package, name in ((double, "ok"), (single, "mixed")):
        done = subprocess.run([*cc, "-std=c99", "-I", str(double), "-o", str(tmp_path / name),
                               str(app), str(package / "wb_controller.c"),
                               str(package / "wb_control_gen.c"), "-lm"],
                              capture_output=True, text=True)
        if name == "ok":
            assert done.returncode == 0, done.stderr
        else:
            assert done.returncode != 0
            assert "wb_controller_init_f64" in done.stderr


@needs_compiler
@pytest.mark.parametrize("precision", ["float", "double"])
def test_headers_guarded_and_only_the_api_exported(packages, precision, tmp_path):
    package = packages("adaptive", precision)
    both = tmp_path / "both.c"
    both.write_text("".join(f'#include "{h}"\n' for h in (
        "wb_model.h", "wb_control_gen.h", "wb_controller.h", "wb_model.h",
        "wb_control_gen.h", "wb_controller.h", "wb_delay_line.h", "wb_precision.h"))
        + "int both(void);\nint both(void) { return (int)sizeof(wb_controller); }\n")
    done = subprocess.run([*compiler_command(), *STRICT, "-I", str(package), "-c", str(both),
                           "-o", str(tmp_path / "both.o")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    if shutil.which("nm") is None:
        pytest.skip("no nm")
    suffix = _symbol_suffix(package)
    assert suffix.startswith("f32_" if precision == "float" else "f64_")
    for name, allowed in (
            ("wb_controller.c", {f"wb_controller_{f}_{suffix}" for f in
                                 ("init", "reset", "step", "missed", "default_limits",
                                  "set_limits")}),
            ("wb_control_gen.c", None)):
        obj = tmp_path / f"{name}.o"
        subprocess.run([*compiler_command(), *STRICT, "-c", str(package / name), "-o", str(obj)],
                       check=True)
        exported = {line.split()[-1] for line in subprocess.run(
            ["nm", "-g", "--defined-only", str(obj)], capture_output=True,
            text=True).stdout.splitlines()}
        if allowed is not None:
            assert exported == allowed
        else:  # the one function: casadi's introspection functions are not shipped, its
            # helpers are static
            assert exported == {f"wb_control_{suffix}"}, exported


# ---------------------------------------------------------------- robust state and the API

_ROBUSTNESS = r"""
#include <float.h>
#include <math.h>
#include <stdio.h>
#include "wb_controller.h"
#include "wb_control_gen.h"

#if WB_PRECISION_BYTES == 4
#define NO_BOUND FLT_MAX
#else
#define NO_BOUND DBL_MAX
#endif
#define STEPS (4L * WB_RING_SIZE + 20)
static wb_ctrl_real ring_a[WB_RING_SIZE], ring_b[WB_RING_SIZE];
static wb_ctrl_real u_a[STEPS], u_b[STEPS];

static void inputs(long k, wb_ctrl_real* x, wb_ctrl_real* ref) {
  int i;
  for (i = 0; i < WB_NX; ++i) x[i] = (wb_ctrl_real)(1e-3 * (double)((k * 7 + 3 * i) % 17));
  ref[0] = (wb_ctrl_real)(1e-4 * (double)(k % 5)); ref[1] = 0; ref[2] = 0;
}

int main(void) {
  wb_controller a, b;
  const wb_controller_limits rated = wb_controller_default_limits();
  wb_controller_limits limits = wb_controller_default_limits();
  wb_ctrl_real x[WB_NX], ref[3], u, arriving, before[WB_MEMORY_SIZE], mem[WB_MEMORY_SIZE];
  long k, k0 = WB_RING_SIZE / 2 + 3, bad = 0, nonfinite = 0, late = 0;
  int i, status, flags_or = 0;
  double max_u = 0, max_du = 0, previous = 0;
  /* A: a NaN measurement at k0; B: the same, the period reported as missed instead. */
  wb_controller_init(&a, ring_a, WB_RING_SIZE, &rated);
  wb_controller_init(&b, ring_b, WB_RING_SIZE, &rated);
  for (k = 0; k < STEPS; ++k) {
    inputs(k, x, ref);
    if (k == k0) {
      for (i = 0; i < WB_MEMORY_SIZE; ++i) before[i] = a.memory[i];
      x[0] = (wb_ctrl_real)NAN;
      status = wb_controller_step(&a, x, ref, &u_a[k], NULL);
      printf("nan_status=%d\nnan_command_held=%d\n", status, u_a[k] == u_a[k - 1]);
      for (i = 0; i < WB_NM; ++i) bad += a.memory[i] != before[i];
      printf("nan_memory_changed=%ld\n", bad);
      wb_controller_missed(&b);
      u_b[k] = u_a[k];
    } else {
      wb_controller_step(&a, x, ref, &u_a[k], NULL);
      wb_controller_step(&b, x, ref, &u_b[k], NULL);
    }
  }
  for (k = k0 + 1; k < STEPS; ++k) {
    nonfinite += !isfinite(u_a[k]);
    if (u_a[k] != u_b[k]) ++late;
  }
  printf("after_nan_nonfinite=%ld\nafter_nan_differs=%ld\n", nonfinite, late);
  printf("in_flight_finite=%d\n", (int)isfinite(a.line.in_flight));
  /* hold, then the safe command, then recovery */
  inputs(0, x, ref);
  x[1] = (wb_ctrl_real)INFINITY;
  for (k = 0; k < (long)WB_DEFAULT_HOLD_PERIODS + 3; ++k) {
    status = wb_controller_step(&a, x, ref, &u, NULL);
    if (k == 0) printf("hold_first_status=%d\nhold_first_u_is_last=%d\nhold_first_u=%.9g\n",
                       status, u == u_a[STEPS - 1], (double)u);
  }
  printf("hold_last_status=%d\nhold_last_u=%.9g\n", status, (double)u);
  inputs(1, x, ref);
  printf("recovered_status=%d\n", wb_controller_step(&a, x, ref, &u, NULL));
  /* limits */
  limits.u_min = -50; limits.u_max = 50; limits.rate_max = 10;
  printf("limits_init=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  for (k = 0; k < STEPS; ++k) {
    inputs(k, x, ref);
    for (i = 0; i < WB_NX; ++i) x[i] = (wb_ctrl_real)(x[i] * 10);
    flags_or |= wb_controller_step(&a, x, ref, &u, &arriving);
    if (fabs((double)u) > max_u) max_u = fabs((double)u);
    if (fabs((double)u - previous) > max_du) max_du = fabs((double)u - previous);
    previous = (double)u;
  }
  printf("limited_max_u=%.9g\nlimited_max_du=%.9g\nlimited_flags=%d\n", max_u, max_du,
         flags_or);
  limits.u_min = 60;
  printf("bad_limits_order=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  limits.u_min = -50; limits.rate_max = 0;
  printf("bad_limits_rate=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  limits.rate_max = (wb_ctrl_real)NAN;
  printf("bad_limits_nan=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  printf("step_after_bad_init=%d\n", wb_controller_step(&a, x, ref, &u, NULL));
  /* limits that leave no finite command */
  limits.rate_max = 10; limits.u_min = limits.u_max = (wb_ctrl_real)INFINITY;
  printf("limits_plus_inf=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  limits.u_min = limits.u_max = -(wb_ctrl_real)INFINITY;
  printf("limits_minus_inf=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  /* limits corrupted in the struct after init: still no non-finite command */
  wb_controller_init(&a, ring_a, WB_RING_SIZE, &rated);
  a.limits.u_min = a.limits.u_max = (wb_ctrl_real)INFINITY;
  inputs(3, x, ref);
  status = wb_controller_step(&a, x, ref, &u, NULL);
  printf("corrupt_limits_status=%d\ncorrupt_limits_u_finite=%d\n", status, (int)isfinite(u));
  /* 0 outside the limits: init starts from (and the safe command is) the nearest limit */
  limits = wb_controller_default_limits();
  limits.u_min = 10; limits.u_max = 20; limits.hold_periods = 2;
  printf("positive_limits_init=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  printf("positive_limits_start=%g\n", (double)a.last_command);
  /* missed periods count towards hold_periods */
  inputs(2, x, ref);
  wb_controller_step(&a, x, ref, &u, NULL);
  printf("missed_1=%d\n", wb_controller_missed(&a));
  printf("missed_2=%d\n", wb_controller_missed(&a));
  printf("missed_3=%d\n", wb_controller_missed(&a));
  x[0] = (wb_ctrl_real)NAN;
  status = wb_controller_step(&a, x, ref, &u, NULL);
  printf("after_missed_fault_status=%d\nafter_missed_fault_u=%g\n", status, (double)u);
  inputs(2, x, ref);
  printf("after_missed_good_status=%d\n", wb_controller_step(&a, x, ref, &u, NULL) & 7);
  /* reset: a warm start outside the limits, one whose ring sum overflows */
  limits = wb_controller_default_limits();
  limits.u_min = -50; limits.u_max = 50;
  wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits);
  printf("reset_outside_limits=%d\n", wb_controller_reset(&a, NULL, 100));
  printf("reset_at_limit=%d\n", wb_controller_reset(&a, NULL, 50));
  wb_controller_init(&a, ring_a, WB_RING_SIZE, &rated);
  printf("reset_overflow=%d\n", wb_controller_reset(&a, NULL, NO_BOUND / 2));
  printf("reset_overflow_in_flight_finite=%d\n", (int)isfinite(a.line.in_flight));
  /* reset: memory outside the law's bounds (theta_hat 0, -1, above theta_max) */
  {
    const wb_ctrl_real low[WB_MEMORY_SIZE] = WB_MEMORY_MIN, high[WB_MEMORY_SIZE] = WB_MEMORY_MAX;
    const wb_ctrl_real initial[WB_MEMORY_SIZE] = WB_INITIAL_MEMORY;
    int refused = 0, accepted = 0, bounded = 0;
    for (i = 0; i < WB_NM; ++i) {
      wb_ctrl_real m2[WB_MEMORY_SIZE];
      int j;
      if (low[i] == -NO_BOUND) continue;
      ++bounded;
      for (j = 0; j < WB_MEMORY_SIZE; ++j) m2[j] = initial[j];
      m2[i] = 0; refused += wb_controller_reset(&a, m2, 0) == WB_ERR_ARGUMENT;
      m2[i] = -1; refused += wb_controller_reset(&a, m2, 0) == WB_ERR_ARGUMENT;
      m2[i] = high[i] * 2; refused += wb_controller_reset(&a, m2, 0) == WB_ERR_ARGUMENT;
      m2[i] = low[i]; accepted += wb_controller_reset(&a, m2, 0) == WB_OK;
      m2[i] = high[i]; accepted += wb_controller_reset(&a, m2, 0) == WB_OK;
    }
    printf("bounded_memories=%d\nbad_memory_refused=%d\nbound_memory_accepted=%d\n",
           bounded, refused, accepted);
  }
  /* reset with a memory and a warm start of the delay line */
  wb_controller_init(&a, ring_a, WB_RING_SIZE, &rated);
  for (i = 0; i < WB_MEMORY_SIZE; ++i) mem[i] = (wb_ctrl_real)(0.003 + 0.001 * i);
  printf("reset=%d\n", wb_controller_reset(&a, mem, 100));
  for (i = 0, bad = 0; i < WB_NM; ++i) bad += a.memory[i] != mem[i];
  printf("reset_memory_wrong=%ld\n", bad);
  printf("reset_in_flight=%.9g\n", (double)a.line.in_flight);
  for (k = 0, late = 0; k < WB_DELAY_STEPS; ++k) {
    inputs(k, x, ref);
    wb_controller_step(&a, x, ref, &u, &arriving);
    late += arriving != 100;
  }
  printf("warm_arrivals_wrong=%ld\n", late);
  mem[0] = (wb_ctrl_real)NAN;
  for (i = 0; i < WB_MEMORY_SIZE; ++i) before[i] = a.memory[i];
  printf("reset_nan=%d\n", wb_controller_reset(&a, WB_NM ? mem : NULL, (wb_ctrl_real)NAN));
  for (i = 0, bad = 0; i < WB_NM; ++i) bad += a.memory[i] != before[i];
  printf("reset_nan_changed=%ld\n", bad);
  /* a corrupt ring index is refused, not followed */
  a.line.head = (size_t)WB_RING_SIZE + 5;
  u = 1;
  status = wb_controller_step(&a, x, ref, &u, NULL);
  printf("corrupt_status=%d\ncorrupt_u=%g\n", status, (double)u);
  printf("null_x=%d\n", wb_controller_step(&b, NULL, ref, &u, NULL));
  /* limits are required and finite; hold_periods has a ceiling */
  printf("null_limits=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, NULL));
  limits = rated; limits.hold_periods = WB_MAX_HOLD_PERIODS + 1u;
  printf("hold_above_max=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  limits = rated; limits.hold_periods = WB_MAX_HOLD_PERIODS;
  printf("hold_at_max=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  limits = rated; limits.u_max = (wb_ctrl_real)INFINITY;
  printf("infinite_u_max=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  limits = rated; limits.x_abs_max[0] = (wb_ctrl_real)INFINITY;
  printf("infinite_x_abs_max=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  limits = rated; limits.x_step_max[0] = 0;
  printf("zero_x_step_max=%d\n", wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits));
  printf("rated_u_max=%.9g\nrated_rate_max=%.9g\n", (double)rated.u_max,
         (double)rated.rate_max);
  /* plausibility: a measurement outside its range, then one too far from the last */
  limits = rated;
  for (i = 0; i < WB_NX; ++i) {
    limits.x_abs_max[i] = 1;
    limits.x_step_max[i] = (wb_ctrl_real)0.01;
  }
  wb_controller_init(&a, ring_a, WB_RING_SIZE, &limits);
  inputs(1, x, ref);
  printf("plausible_status=%d\n", wb_controller_step(&a, x, ref, &u, NULL));
  for (i = 0; i < WB_MEMORY_SIZE; ++i) before[i] = a.memory[i];
  previous = (double)u;
  x[0] = 2;
  status = wb_controller_step(&a, x, ref, &u, NULL);
  printf("range_status=%d\nrange_held=%d\n", status, (double)u == previous);
  inputs(1, x, ref);
  /* 0.05 from the last plausible, 2 periods ago */
  x[0] = (wb_ctrl_real)(x[0] + (wb_ctrl_real)0.05);
  printf("rate_status=%d\n", wb_controller_step(&a, x, ref, &u, NULL));
  for (i = 0, bad = 0; i < WB_NM; ++i) bad += a.memory[i] != before[i];
  printf("implausible_memory_changed=%ld\n", bad);
  inputs(1, x, ref);
  x[0] = (wb_ctrl_real)(x[0] + (wb_ctrl_real)0.015);  /* within 0.01 per period over 3 periods */
  printf("rate_recovered_status=%d\n", wb_controller_step(&a, x, ref, &u, NULL));
  /* set_limits: checked like init; the next command obeys the new ones */
  limits = rated; limits.u_max = 1; limits.u_min = -1;
  printf("set_limits=%d\n", wb_controller_set_limits(&a, &limits));
  limits.rate_max = (wb_ctrl_real)NAN;
  printf("set_bad_limits=%d\nset_bad_kept=%d\n", wb_controller_set_limits(&a, &limits),
         a.limits.rate_max == rated.rate_max);
  printf("set_null=%d\n", wb_controller_set_limits(&a, NULL));
  inputs(5, x, ref);
  for (i = 0; i < WB_NX; ++i) x[i] = (wb_ctrl_real)(x[i] * 10);
  wb_controller_step(&a, x, ref, &u, NULL);
  printf("after_set_u_abs=%.9g\n", fabs((double)u));
  return 0;
}
"""


def _build(package, source_text, tmp_path, name):
    source = tmp_path / f"{name}.c"
    source.write_text(source_text)
    exe = tmp_path / name
    base = [*compiler_command(), *STRICT, "-I", str(package), "-o", str(exe), str(source),
            str(package / "wb_controller.c"), str(package / "wb_control_gen.c"), "-lm"]
    sanitizers = ["-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
    for flags in (sanitizers, ["-O2"]):  # the sanitizers where the toolchain has them
        done = subprocess.run([*base, *flags], capture_output=True, text=True)
        if done.returncode == 0:
            return exe
    raise AssertionError(done.stderr)


@needs_compiler
@pytest.mark.parametrize(("controller", "precision"),
                         [("adaptive", "float"), ("adaptive", "double"), ("lqr", "float")])
def test_robust_state_and_statuses(packages, controller, precision, tmp_path):
    out = run_demo(_build(packages(controller, precision), _ROBUSTNESS, tmp_path, "robust"))
    # A NaN measurement: flagged, the last command held, the memory kept; the state is not
    # poisoned: every later command is the one of a run that skipped that period.
    assert out["nan_status"] == 1 and out["nan_command_held"] == 1
    assert out["nan_memory_changed"] == 0
    assert out["after_nan_nonfinite"] == 0 and out["after_nan_differs"] == 0
    assert out["in_flight_finite"] == 1
    # Hold for hold_periods, then the safe command 0 (flag 4); the next good sample resumes.
    assert out["hold_first_status"] == 1 and out["hold_first_u_is_last"] == 1
    # (towards 0 through the default rate limit, 50 N a period, for 3 periods)
    assert int(out["hold_last_status"]) & (1 | 4) == 1 | 4
    assert abs(out["hold_last_u"]) <= max(abs(out["hold_first_u"]) - 3 * 50 * (1 - 1e-6), 0)
    assert int(out["recovered_status"]) & (1 | 2 | 4 | 32) == 0  # (maybe rate-limited)
    # Saturation and rate limit.
    assert out["limits_init"] == 0
    assert out["limited_max_u"] <= 50 and out["limited_max_du"] <= 10 * (1 + 1e-6)
    assert int(out["limited_flags"]) & 8 and int(out["limited_flags"]) & 16
    for case in ("bad_limits_order", "bad_limits_rate", "bad_limits_nan"):
        assert out[case] == -3, case
    assert out["step_after_bad_init"] == -4
    # No finite command in [u_min, u_max]: refused; limits corrupted later: no inf sent.
    assert out["limits_plus_inf"] == -3 and out["limits_minus_inf"] == -3
    assert out["corrupt_limits_u_finite"] == 1 and int(out["corrupt_limits_status"]) & 2
    # Missed periods count as faulty ones: the (hold_periods + 1)-th reports the safe
    # command; a faulty step then commands it (0, or the nearest limit), a good one resumes.
    assert out["positive_limits_init"] == 0 and out["positive_limits_start"] == 10
    assert (out["missed_1"], out["missed_2"], out["missed_3"]) == (0, 0, 4)
    assert out["after_missed_fault_status"] == 1 | 4
    assert out["after_missed_fault_u"] == 10
    assert out["after_missed_good_status"] == 0
    # Reset refuses a warm start outside the limits or one whose ring sum overflows.
    assert out["reset_outside_limits"] == -5 and out["reset_at_limit"] == 0
    assert out["reset_overflow"] == -5 and out["reset_overflow_in_flight_finite"] == 1
    # ... and a memory outside the law's bounds (adaptive: theta_min <= theta_hat <= theta_max)
    assert out["bounded_memories"] == (1 if controller == "adaptive" else 0)
    assert out["bad_memory_refused"] == 3 * out["bounded_memories"]
    assert out["bound_memory_accepted"] == 2 * out["bounded_memories"]
    # Reset: memory and warm start; a non-finite value is refused and changes nothing.
    assert out["reset"] == 0 and out["reset_memory_wrong"] == 0
    assert out["reset_in_flight"] == pytest.approx(100 * 100, rel=1e-6)
    assert out["warm_arrivals_wrong"] == 0
    assert out["reset_nan"] == -5 and out["reset_nan_changed"] == 0
    assert out["corrupt_status"] == -4 and out["corrupt_u"] == 0
    assert out["null_x"] == -5
    # Limits are required, finite, with a ceiling on the hold; the defaults are the
    # plant's actuator rating (3 kN, 500 kN/s over a period of 1e-4 s: 50 N).
    assert out["null_limits"] == -3 and out["hold_above_max"] == -3
    assert out["hold_at_max"] == 0
    assert out["infinite_u_max"] == -3 and out["infinite_x_abs_max"] == -3
    assert out["zero_x_step_max"] == -3
    assert out["rated_u_max"] == 3000 and out["rated_rate_max"] == pytest.approx(50, rel=1e-6)
    # Implausible measurements: out of range or too fast, flagged 32, the command held and
    # the memory kept; the rate allows x_step_max per period since the last plausible one.
    inputs = 1 | 2 | 32  # the flags of the input and the law (not of the limits)
    assert int(out["plausible_status"]) & inputs == 0
    assert int(out["range_status"]) & inputs == 32 and out["range_held"] == 1
    assert int(out["rate_status"]) & inputs == 32 and out["implausible_memory_changed"] == 0
    assert int(out["rate_recovered_status"]) & inputs == 0
    assert out["set_limits"] == 0 and out["set_bad_limits"] == -3 and out["set_null"] == -3
    assert out["set_bad_kept"] == 1 and out["after_set_u_abs"] <= 1


_DELAY_LINE = r"""
#include <math.h>
#include <stdio.h>
#define WB_DELAY_LINE_REAL float
#include "wb_delay_line.h"
#define D 100
static float ring_n[D], ring_c[D];
int main(void) {
  wb_delay_line naive, compensated;
  unsigned long state = 12345;
  long k, i;
  double exact_n = 0, exact_c = 0;
  wb_delay_line_init(&naive, ring_n, D);
  wb_delay_line_init(&compensated, ring_c, D);
  for (k = 0; k < 1000000; ++k) { /* commands of ~1 kN with a slow mean */
    float u;
    state = state * 6364136223846793005UL + 1442695040888963407UL;
    u = (float)(1000.0 * ((double)(state >> 11) / 9007199254740992.0 - 0.3));
    wb_delay_line_exchange(&naive, u);
    wb_delay_line_exchange_compensated(&compensated, u);
    if (k == 500000L + 37) { /* stop half-way through a revolution */
      for (i = 0; i < D; ++i) { exact_n += (double)ring_n[i]; exact_c += (double)ring_c[i]; }
      printf("naive_error=%.9g\ncompensated_error=%.9g\nulp=%.9g\n",
             fabs((double)naive.in_flight - exact_n),
             fabs((double)compensated.in_flight - exact_c),
             (double)(nextafterf(fabsf(compensated.in_flight), INFINITY)
                      - fabsf(compensated.in_flight)));
    }
  }
  /* a NaN command: the naive sum latches it, the compensated one recovers */
  wb_delay_line_exchange(&naive, NAN);
  wb_delay_line_exchange_compensated(&compensated, NAN);
  for (k = 0; k < 2 * D; ++k) {
    wb_delay_line_exchange(&naive, 1.0f);
    wb_delay_line_exchange_compensated(&compensated, 1.0f);
  }
  printf("naive_after_nan=%g\ncompensated_after_nan=%.9g\n", (double)naive.in_flight,
         (double)compensated.in_flight);
  printf("valid=%d\n", wb_delay_line_valid(&compensated));
  compensated.head = D;
  printf("invalid=%d\n", wb_delay_line_valid(&compensated));
  return 0;
}
"""


@needs_compiler
def test_window_sum_cannot_drift_or_latch(tmp_path):
    (tmp_path / "wb_delay_line.h").write_text(template("wb_delay_line.h"))
    source = tmp_path / "line.c"
    source.write_text(_DELAY_LINE)
    exe = tmp_path / "line"
    subprocess.run([*compiler_command(), *STRICT, "-O2", "-I", str(tmp_path), "-o", str(exe),
                    str(source), "-lm"], check=True)
    out = run_demo(exe)
    # Within one ulp of the sum (~2e-3 N at 20 kN); the plain running sum drifts (its
    # rounding errors add up over half a million exchanges).
    assert out["compensated_error"] <= out["ulp"]
    assert out["naive_error"] > 20 * out["ulp"]
    assert math.isnan(out["naive_after_nan"]) and out["compensated_after_nan"] == 100
    assert out["valid"] == 1 and out["invalid"] == 0


# ---------------------------------------------------------------- adaptation in float

def _road_file(path, loop):
    """The C road of Table 3 at dt/2, as ``workbench road`` writes it (17 digits)."""
    s = loop.settings
    count = 2 * s.steps + 1
    q, qdot = make_road("iso-c", duration=s.duration).sample(s.dt / 2, count)
    t = np.arange(count) * (s.dt / 2)
    with open(path, "w") as handle:
        handle.write("t,q,qdot\n")
        for row in zip(t, q, qdot, strict=True):
            handle.write(",".join(f"{v:.17g}" for v in row) + "\n")


def _net_change(demo) -> float:
    return demo["memory_exact_0"] - demo["memory_initial_0"]


@needs_compiler
def test_float_adaptation_matches_double(packages, tmp_path):
    loop = ClosedLoop.build("adaptive")
    road = tmp_path / "iso-c.csv"
    _road_file(road, loop)
    single_package = packages("adaptive", "float")
    double, single = (build_demo(packages("adaptive", p), "demo") for p in ("double", "float"))
    # The check can fail: the same float package with θ̂ += increment in plain float.
    plain = tmp_path / "plain"
    shutil.copytree(single_package, plain)
    source = (plain / "wb_controller.c").read_text()
    kahan = "wb_delay_line_add(&c->memory[i], &c->memory_error[i], increment[i]);"
    assert kahan in source
    (plain / "wb_controller.c").write_text(source.replace(kahan, "c->memory[i] += increment[i];"))
    plain_demo = build_demo(plain, "demo")
    gaps = {}
    for name, argument in (("bump", None), ("iso-c", road)):
        reference, got, lost = (_net_change(_run(exe, argument))
                                for exe in (double, single, plain_demo))
        gaps[name] = (abs(got / reference - 1), abs(lost / reference - 1))
        assert reference < 0  # θ̂ moves (towards the true 1/m_s)
    print(f"\nnet change of theta_hat, float vs double: {gaps}")
    for name, (gap, plain_gap) in gaps.items():
        assert gap < 0.01, (name, gap)
        assert plain_gap > 0.01, (name, plain_gap)  # plain float addition loses > 1 %


def _run(executable, road=None):
    done = subprocess.run([str(executable), *([str(road)] if road else [])],
                          capture_output=True, text=True, check=True)
    return {k: float(v) for k, v in (line.split("=", 1) for line in done.stdout.split())}


# ---------------------------------------------------------------- side by side, limits, flags

_SIDE_BY_SIDE = r"""
#include <stdio.h>
@HEADERS@
#define STEPS 300L
static void inputs(long k, double* x) {
  int i;
  for (i = 0; i < 8; ++i) x[i] = 1e-3 * (double)((k * 7 + 3 * i) % 17);
}
@BODY@
int main(void) {
  double x[8];
  long k;
  @INIT@
  for (k = 0; k < STEPS; ++k) {
    inputs(k, x);
    @STEP@
  }
  return 0;
}
"""


def _side_by_side_source(prefixes) -> str:
    """A C program stepping the packages of ``prefixes`` on the same inputs, printing
    every command as ``<prefix>_u_<k>``."""
    headers = "".join(f'#include "{p}_controller.h"\n' for p in prefixes)
    body = "".join(f"static {p}_ctrl_real {p}_ring[{p.upper()}_RING_SIZE];\n"
                   f"static {p}_controller {p}_c;\n" for p in prefixes)
    init = "".join(f"  {p}_controller_limits {p}_l = {p}_controller_default_limits();\n"
                   for p in prefixes) + "".join(
        f"  if ({p}_controller_init(&{p}_c, {p}_ring, {p.upper()}_RING_SIZE, &{p}_l)) "
        "return 1;\n" for p in prefixes)
    step = "".join(
        f"    {{ {p}_ctrl_real xc[{p.upper()}_NX], r[3] = {{0, 0, 0}}, u; int i;\n"
        f"      for (i = 0; i < {p.upper()}_NX; ++i) xc[i] = ({p}_ctrl_real)x[i];\n"
        f"      if ({p}_controller_step(&{p}_c, xc, r, &u, NULL) < 0) return 2;\n"
        f'      printf("{p}_u_%ld=%.17g\\n", k, (double)u); }}\n' for p in prefixes)
    return (_SIDE_BY_SIDE.replace("@HEADERS@", headers).replace("@BODY@", body)
            .replace("@INIT@", init).replace("@STEP@", step))


@needs_compiler
def test_two_controllers_and_both_precisions_in_one_program(tmp_path):
    # adaptive and lqr under their default prefixes (the controllers' names) and adaptive
    # in float beside its double: one source includes the three headers, one program
    # links the three packages, and each computes what it computes alone.
    packages = {"adaptive": package_of_prefix(tmp_path / "a", ClosedLoop.build("adaptive")),
                "lqr": package_of_prefix(tmp_path / "l", ClosedLoop.build("lqr")),
                "adaptive_f": package_of_prefix(tmp_path / "af", ClosedLoop.build("adaptive"),
                                                "float", prefix="adaptive_f")}
    assert (packages["adaptive"] / "adaptive_controller.h").is_file()
    assert (packages["lqr"] / "lqr_controller.h").is_file()

    def build(prefixes, name):
        source = tmp_path / f"{name}.c"
        source.write_text(_side_by_side_source(prefixes))
        sources = [source]
        for p in prefixes:
            sources += [packages[p] / f"{p}_controller.c", packages[p] / f"{p}_control_gen.c"]
        exe = tmp_path / name
        includes = [a for p in prefixes for a in ("-I", str(packages[p]))]
        done = subprocess.run([*compiler_command(), *STRICT, "-O2", *includes, "-o", str(exe),
                               *map(str, sources), "-lm"], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        return run_demo(exe)
    together = build(list(packages), "together")
    for prefix in packages:
        alone = build([prefix], f"alone_{prefix}")
        mine = {k: v for k, v in together.items() if k.startswith(f"{prefix}_u_")}
        assert mine == alone and len(alone) == 300
    # the laws differ, and float is not double: nothing was routed to another package
    assert together["adaptive_u_299"] != together["lqr_u_299"]
    assert together["adaptive_u_299"] != together["adaptive_f_u_299"]
    assert together["adaptive_f_u_299"] == pytest.approx(together["adaptive_u_299"], rel=1e-4)


def test_prefix_is_checked():
    from workbench.codegen.package_prefix import check_prefix
    for bad in ("", "Adaptive", "9x", "a__b", "a_", "x" * 17, "int", "sig_a", "e2", "lc",
                "strut", "memo", "tov", "isx", "cnd", "thrd_x"):
        with pytest.raises(ValueError, match="prefix"):
            check_prefix(bad)
    assert check_prefix("adaptive_f") == "adaptive_f" and check_prefix("e") == "e"


#: The demo with the command limited to +-300 N (the bump asks for 1.8 kN).
_LIMITED = ("  const wb_controller_limits limits = wb_controller_default_limits();\n",
            "  wb_controller_limits limits = wb_controller_default_limits();\n"
            "  limits.u_min = -300; limits.u_max = 300;\n")
#: The wrapper's memory update as it was without anti-windup: also while clipped.
_NO_FREEZE = ("  if (status == 0) {\n    /* m += increment",
              "  if (!(status & ~(WB_STATUS_SATURATED | WB_STATUS_RATE_LIMITED))) {\n"
              "    /* m += increment")


@needs_compiler
def test_adaptation_frozen_while_the_command_is_clipped(packages, tmp_path):
    package = packages("adaptive", "double")
    theta_min = ClosedLoop.build("adaptive").controller_params.theta_min
    free = run_demo(build_demo(package, "demo"))
    variants = {}
    for name, edits in (("frozen", [_LIMITED]), ("winding", [_LIMITED, _NO_FREEZE])):
        copy = tmp_path / name
        shutil.copytree(package, copy)
        for old, new in edits:
            path = copy / ("demo.c" if old is _LIMITED[0] else "wb_controller.c")
            text = path.read_text()
            assert text.count(old) == 1, old
            path.write_text(text.replace(old, new))
        variants[name] = run_demo(build_demo(copy, "demo"))
    theta = {k: v["memory_final_0"] for k, v in {"free": free, **variants}.items()}
    assert variants["frozen"]["flagged_steps"] > 100  # the limit binds
    # Without the freeze the adaptation winds up to its bound theta_min (the law adapts to
    # forces the actuator never delivered); with it theta_hat stays well inside.
    assert theta["winding"] - theta_min < 0.01 * (theta["free"] - theta_min)
    assert theta["frozen"] - theta_min > 0.5 * (theta["free"] - theta_min)


_ABSURD = r"""
#include <stdio.h>
#include "wb_controller.h"
static wb_ctrl_real ring[WB_RING_SIZE];
int main(void) {
  wb_controller c;
  const wb_controller_limits limits = wb_controller_default_limits();
  wb_ctrl_real x[WB_NX], ref[3] = {0, 0, 0}, u, m0 = 0;
  long k, above = 0, k0 = 200;
  int i, status, flagged_or = 0;
  if (wb_controller_init(&c, ring, WB_RING_SIZE, &limits)) return 1;
  for (k = 0; k < 3000; ++k) {
    for (i = 0; i < WB_NX; ++i) x[i] = (wb_ctrl_real)(1e-3 * (double)((k * 7 + 3 * i) % 17));
    if (k == k0) { x[WB_STATE_Z_S] = (wb_ctrl_real)5e11; m0 = c.memory[0]; }
    status = wb_controller_step(&c, x, ref, &u, NULL);
    if (k == k0) {
      printf("absurd_status=%d\nabsurd_memory_kept=%d\n", status, c.memory[0] == m0);
    }
    if (k >= k0) flagged_or |= status;
    above += u > limits.u_max || u < limits.u_min;
  }
  printf("above_rating=%ld\nflags=%d\n", above, flagged_or);
  return 0;
}
"""


@needs_compiler
def test_an_absurd_sample_is_bounded_and_flagged(packages, tmp_path):
    # One finite but absurd sample (z_s = 5e11 m) used to give u = 2e36 N, status OK.
    out = run_demo(_build(packages("adaptive", "float"), _ABSURD, tmp_path, "absurd"))
    assert out["above_rating"] == 0
    assert int(out["absurd_status"]) & (8 | 16)  # clipped, and said so
    assert out["absurd_memory_kept"] == 1  # no adaptation to a force never delivered


#: Flag sets under which the numbers must not change: GCC's defaults (gnu17, which
#: contracts a*b+c into fused multiply-adds where the target has them), the host's own
#: instruction set, and contraction asked for outright.
_FLAG_SETS = ["-O2", "-O2 -march=native", "-O3 -ffp-contract=fast -march=native"]


@needs_compiler
@pytest.mark.parametrize("precision", ["float", "double"])
def test_numbers_do_not_depend_on_compiler_flags(packages, precision, tmp_path):
    package = packages("adaptive", precision)
    strict = run_demo(build_demo(package, "demo"))
    for flags in _FLAG_SETS:
        copy = tmp_path / re.sub(r"\W+", "_", flags)
        shutil.copytree(package, copy)
        exe = copy / "demo"
        done = subprocess.run([*compiler_command(), *flags.split(), "-o", str(exe),
                               *(str(copy / f) for f in ("demo.c", "wb_model.c",
                                                         "wb_controller.c",
                                                         "wb_control_gen.c")), "-lm"],
                              capture_output=True, text=True)
        if done.returncode != 0 and "march" in flags:
            continue  # a compiler without -march=native
        assert done.returncode == 0, done.stderr
        assert run_demo(exe) == strict, flags  # every digit


@needs_arm
def test_no_fused_multiply_add_on_the_target_with_default_flags(packages, tmp_path):
    # GCC's default for the M4F (-O2, no -std: gnu17) contracts; the sources pin it off.
    package = packages("adaptive", "float")
    compiler = cross_compiler()
    objdump = re.sub(r"gcc(-[\d.]+)?$", "objdump", compiler)
    fused = {}
    for pragmas in (True, False):
        source = package / "wb_control_gen.c"
        text = source.read_text()
        if not pragmas:
            assert text.startswith(FP_PRAGMAS)
            source = tmp_path / "wb_control_gen.c"
            source.write_text(text[len(FP_PRAGMAS):])
        obj = tmp_path / f"law_{pragmas}.o"
        subprocess.run([compiler, "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16",
                        "-mfloat-abi=hard", "-O2", "-I", str(package), "-c", str(source),
                        "-o", str(obj)], check=True)
        listing = subprocess.run([objdump, "-d", str(obj)], capture_output=True,
                                 text=True, check=True).stdout
        fused[pragmas] = len(re.findall(r"\bvf?n?m[la]s\.f32|\bvfn?m[as]\.f32", listing))
    assert fused[True] == 0
    assert fused[False] > 0  # the test can fail: without the pragmas GCC fuses here


# ---------------------------------------------------------------- test vectors

@pytest.fixture(scope="module")
def adaptive_vectors():
    from workbench.sim.sil_reference import sil_vectors
    return sil_vectors(ClosedLoop.build("adaptive"), "float")


def test_vectors_are_the_reference_run(adaptive_vectors):
    # The python backend's own run on the vectors' road: the same commands, sampled at
    # every control period; the actuator rating is not reached (default limits apply).
    from workbench.codegen.vector_files import VECTOR_BUMP_START, VECTOR_DURATION
    from workbench.roads.profiles import Bump
    loop = ClosedLoop.build("adaptive", settings=SimulationSettings(duration=VECTOR_DURATION))
    run = simulate(loop, Bump(start=VECTOR_BUMP_START), backend="python")
    assert np.array_equal(adaptive_vectors["u"], run.series["u"])
    assert np.array_equal(adaptive_vectors["x"][:, 0], run.series["z_s"])
    assert adaptive_vectors["rated"] and np.max(np.abs(adaptive_vectors["u"])) > 100


@needs_compiler
def test_vectors_pass_and_can_fail(adaptive_vectors, tmp_path):
    from workbench.codegen.package import run_vectors
    loop = ClosedLoop.build("adaptive")
    ok = run_vectors(package_of_prefix(tmp_path / "ok", loop, "float",
                                       vectors=adaptive_vectors))
    assert ok["failed"] == 0 and ok["first_failure"] == -1 and 0 <= ok["worst"] < 1
    # One expected command moved by three tolerances: that step, and only it, fails.
    moved = {**adaptive_vectors, "u": adaptive_vectors["u"].copy()}
    moved["u"][2000] += 3 * moved["tolerance"][2000]
    out = run_vectors(package_of_prefix(tmp_path / "moved", loop, "float", vectors=moved))
    assert out["failed"] == 1 and out["first_failure"] == 2000
    # The adaptation switched off (theta_hat never changes): the commands stay within
    # their tolerances, the law's signals (theta_hat among them) do not.
    frozen = package_of_prefix(tmp_path / "frozen", loop, "float", vectors=adaptive_vectors,
                               prefix="wb")
    wrapper = frozen / "wb_controller.c"
    text = wrapper.read_text()
    update = "wb_delay_line_add(&c->memory[i], &c->memory_error[i], increment[i])"
    assert text.count(update) == 1
    wrapper.write_text(text.replace(update, update.replace("increment[i]",
                                                           "(wb_ctrl_real)0")))
    assert run_vectors(frozen)["failed"] > 100
    # The vectors of these gains against a package of other gains: it fails.
    other = ClosedLoop.build("adaptive", controller_params=AdaptiveParameters(k1=12.0))
    out = run_vectors(package_of_prefix(tmp_path / "other", other, "float",
                                        vectors=adaptive_vectors))
    assert out["failed"] > 100


@needs_qemu
def test_vectors_pass_on_the_cortex_m4f(adaptive_vectors, tmp_path):
    from workbench.codegen.package import run_vectors
    loop = ClosedLoop.build("adaptive")
    package = package_of_prefix(tmp_path / "ok", loop, "float", vectors=adaptive_vectors)
    assert run_vectors(package, "qemu") == {"failed": 0}
    moved = {**adaptive_vectors, "u": adaptive_vectors["u"].copy()}
    moved["u"][10] += 3 * moved["tolerance"][10]
    package = package_of_prefix(tmp_path / "moved", loop, "float", vectors=moved)
    assert run_vectors(package, "qemu") == {"failed": 1}  # the exit status counts it


@needs_arm
def test_the_firmware_is_a_flashable_stm32f4_image(packages):
    # The image at 0x08000000: the vector table first (initial stack at the top of the
    # 128 kB RAM, the reset and SysTick handlers as Thumb addresses of the image's own
    # functions), the controller linked in; the binary is the flash content.
    package = packages("adaptive", "float")
    built = build_firmware(package)
    image = built["image"]
    elf = package / "firmware" / "firmware.elf"
    nm = re.sub(r"gcc(-[\d.]+)?$", "nm", cross_compiler())
    symbols = {parts[2]: int(parts[0], 16) for parts in
               (line.split() for line in subprocess.run([nm, str(elf)], capture_output=True,
                                                        text=True, check=True).stdout
                .splitlines()) if len(parts) == 3}
    data = (package / "firmware" / "firmware.bin").read_bytes()
    words = [int.from_bytes(data[4 * i:4 * i + 4], "little") for i in range(16)]
    assert words[0] == 0x2002_0000 == image["initial_stack"]
    assert words[1] == symbols["wb_reset_handler"] | 1 == image["reset_handler"]
    assert words[15] == symbols["wb_systick_handler"] | 1
    assert symbols["firmware_vectors"] == 0x0800_0000
    assert image["flash_bytes"] == len(data) >= built["controller"]["text"] // 2
    assert any(name.startswith("wb_controller_step_") for name in symbols)


@needs_arm
@pytest.mark.parametrize(("controller", "precision"),
                         [("adaptive", "float"), ("lqr", "float"), ("adaptive", "double")])
def test_the_controller_calls_no_c_library_function(packages, controller, precision):
    # GCC turns zeroing loops into memset calls (-ftree-loop-distribute-patterns) unless
    # the sources say otherwise; fmaxf/fminf are inline. What the controller's objects
    # leave undefined is the law (between the two objects) and math.h at most.
    package = packages(controller, precision)
    built = build_firmware(package)
    nm = re.sub(r"gcc(-[\d.]+)?$", "nm", cross_compiler())
    undefined = set()
    for name in ("wb_controller.o", "wb_control_gen.o"):
        out = subprocess.run([nm, "-u", str(package / "firmware" / name)],
                             capture_output=True, text=True, check=True).stdout
        undefined |= {line.split()[-1] for line in out.splitlines() if line.strip()}
    libm = {f"{f}f" for f in MATH_FUNCTIONS} | set(MATH_FUNCTIONS)
    # in double: the soft-double helpers, and the memcpy GCC uses to return the 100-byte
    # limits of default_limits (not called by a step)
    allowed = libm | set(built["double_symbols"]) | ({"memcpy"} if precision == "double"
                                                      else set())
    assert {s for s in undefined if not s.startswith("wb_control_f")} <= allowed, undefined
    assert "memset" not in undefined and "fmaxf" not in undefined


_RELOAD = r"""
#include <stdio.h>
#define main firmware_main
#include "firmware_main.c"
#undef main
uint32_t wb_data_load, wb_data_start, wb_data_end, wb_bss_start, wb_bss_end, wb_stack_top;
int main(void) {
  printf("reload=%lu\n", (unsigned long)FIRMWARE_SYSTICK_RELOAD);
  return 0;
}
"""


@needs_compiler
@pytest.mark.parametrize("period", [1e-4, 1e-3, 0.25])
def test_systick_counts_one_control_period(period, tmp_path):
    # 16 MHz core clock: period * 16e6 cycles (1e-3 s used to wrap in 32 bits: 3114).
    settings = SimulationSettings(control_period=period, dt=min(period, 1e-3), tau=period,
                                  duration=2 * period)
    package = write_package(tmp_path / "p", ClosedLoop.build("lqr", settings=settings),
                            "float")
    (package / "reload.c").write_text(_RELOAD)
    exe = tmp_path / "reload"
    subprocess.run([*compiler_command(), "-std=c99", "-I", str(package), "-o", str(exe),
                    str(package / "reload.c"), str(package / "wb_controller.c"),
                    str(package / "wb_control_gen.c"), "-lm"], check=True)
    assert run_demo(exe)["reload"] == round(period * 16e6) - 1


@needs_compiler
def test_a_long_control_period_keeps_valid_default_limits(tmp_path):
    # One second of periods is 5 at 0.2 s: the ceiling of the hold stays at the default
    # hold (10), else the default limits would be refused.
    settings = SimulationSettings(control_period=0.2, tau=0.4, dt=1e-3, duration=1.0)
    package = write_package(tmp_path / "p", ClosedLoop.build("lqr", settings=settings))
    assert run_demo(build_demo(package, "demo"))["samples"] == 1000


@needs_compiler
def test_both_precisions_of_one_prefix_link_together(tmp_path):
    # Compiled separately (their headers share the prefix's type names), the objects of
    # the float and the double package of one controller link into one program: every
    # external symbol carries the precision and the configuration id.
    from workbench.sim.sil_reference import sil_vectors
    loop = ClosedLoop.build("lqr")
    objects = []
    for precision in ("float", "double"):
        package = package_of_prefix(tmp_path / precision, loop, precision,
                                    vectors=sil_vectors(loop, precision))
        for name in ("lqr_controller.c", "lqr_control_gen.c", "lqr_vectors.c"):
            obj = tmp_path / f"{precision}-{name}.o"
            subprocess.run([*compiler_command(), *STRICT, "-O2", "-c", str(package / name),
                            "-o", str(obj)], check=True)
            objects.append(obj)
    main = tmp_path / "main.c"
    main.write_text("int main(void) { return 0; }\n")
    done = subprocess.run([*compiler_command(), "-o", str(tmp_path / "both"), str(main),
                           *map(str, objects), "-lm"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


_MISSED_AGE = r"""
#include <stdio.h>
#include "wb_controller.h"
static wb_ctrl_real ring[WB_RING_SIZE];
int main(void) {
  wb_controller c;
  wb_controller_limits limits = wb_controller_default_limits();
  wb_ctrl_real x[WB_NX] = {0}, ref[3] = {0, 0, 0}, u;
  int i;
  for (i = 0; i < WB_NX; ++i) limits.x_step_max[i] = (wb_ctrl_real)0.01;
  if (wb_controller_init(&c, ring, WB_RING_SIZE, &limits) != WB_OK) return 1;
  printf("rates_marked=%d\n", c.ready == WB_READY_RATES);
  (void)wb_controller_step(&c, x, ref, &u, NULL);
  for (i = 0; i < 5; ++i) (void)wb_controller_missed(&c);
  x[0] = (wb_ctrl_real)0.05; /* 6 periods after the last plausible one: within 0.06 */
  printf("after_missed=%d\n", wb_controller_step(&c, x, ref, &u, NULL));
  x[0] = (wb_ctrl_real)0.1; /* 0.05 in one period */
  printf("too_fast=%d\n", wb_controller_step(&c, x, ref, &u, NULL));
  limits = wb_controller_default_limits();
  (void)wb_controller_set_limits(&c, &limits);
  printf("default_marked=%d\n", c.ready == WB_READY);
  x[0] = (wb_ctrl_real)0.9; /* no rate limit any more */
  printf("no_rate=%d\n", wb_controller_step(&c, x, ref, &u, NULL));
  return 0;
}
"""


@needs_compiler
def test_missed_periods_count_for_the_rate_check(packages, tmp_path):
    out = run_demo(_build(packages("lqr", "float"), _MISSED_AGE, tmp_path, "age"))
    inputs = 1 | 2 | 32
    assert out["rates_marked"] == 1 and out["default_marked"] == 1
    assert int(out["after_missed"]) & inputs == 0  # missed periods widen the allowed step
    assert int(out["too_fast"]) & inputs == 32
    assert int(out["no_rate"]) & inputs == 0
